"""Generates the gRPC stubs in battery_sim/_proto from ../proto with grpcio-tools.

The stubs are committed; tests/test_stubs.py regenerates them into a temporary folder and
fails when they drift from the .proto. Run `python gen_stubs.py` after changing the proto.
"""

import pathlib
import sys

from grpc_tools import protoc

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent / "proto"
PROTO = "battery/v1/plant.proto"


def generate(out: pathlib.Path) -> None:
    """Writes plant_pb2.py and plant_pb2_grpc.py (imports made package-relative) under out."""
    target = out / "battery" / "v1"
    target.mkdir(parents=True, exist_ok=True)
    import grpc_tools

    include = pathlib.Path(grpc_tools.__file__).parent / "_proto"
    rc = protoc.main(
        ["protoc", f"-I{PROTO_ROOT}", f"-I{include}", f"--python_out={out}", f"--grpc_python_out={out}", PROTO]
    )
    if rc != 0:
        raise SystemExit(f"protoc failed with {rc}")
    grpc_file = target / "plant_pb2_grpc.py"
    text = grpc_file.read_text()
    grpc_file.write_text(text.replace("from battery.v1 import", "from battery_sim._proto.battery.v1 import"))
    for pkg in (out, out / "battery", target):
        (pkg / "__init__.py").touch()


if __name__ == "__main__":
    generate(pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "battery_sim" / "_proto")
