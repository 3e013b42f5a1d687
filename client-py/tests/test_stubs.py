"""The committed stubs must match what grpcio-tools generates from ../proto now."""

import importlib.util
import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parents[1]


def test_committed_stubs_match_the_proto(tmp_path):
    pytest.importorskip("grpc_tools", reason="grpcio-tools (the dev extra) generates the stubs")
    spec = importlib.util.spec_from_file_location("gen_stubs", HERE / "gen_stubs.py")
    gen = importlib.util.module_from_spec(spec)
    sys.modules["gen_stubs"] = gen
    spec.loader.exec_module(gen)
    gen.generate(tmp_path)
    for name in ("plant_pb2.py", "plant_pb2_grpc.py"):
        fresh = (tmp_path / "battery" / "v1" / name).read_text()
        committed = (HERE / "battery_sim" / "_proto" / "battery" / "v1" / name).read_text()
        assert fresh == committed, f"{name} drifted from proto/: run `python client-py/gen_stubs.py`"
