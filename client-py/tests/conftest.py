"""Starts the real `battery-sim serve` for the tests: on an ephemeral loopback port, and on a
Unix socket in a temporary directory."""

import os
import pathlib
import subprocess
import tempfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def _binary(name: str) -> pathlib.Path:
    path = pathlib.Path(os.environ.get("BATTERY_SIM_BIN_DIR", REPO / "target" / "release")) / name
    if not path.exists():
        pytest.fail(f"{path} is missing: build it with `cargo build --release -p battery-sim`")
    return path


@pytest.fixture(scope="session")
def battery_sim_bin() -> pathlib.Path:
    return _binary("battery-sim")


@pytest.fixture(scope="session")
def server(battery_sim_bin):
    """Address (host:port) of a server that lives for the whole test session."""
    proc = subprocess.Popen(
        [str(battery_sim_bin), "serve", "--addr", "127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    line = proc.stdout.readline().strip()
    assert line.startswith("listening on "), line
    yield line.removeprefix("listening on ")
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture(scope="session")
def unix_server(battery_sim_bin):
    """Address (unix:PATH) of a server on a Unix socket that lives for the whole session."""
    with tempfile.TemporaryDirectory(prefix="battery-sim-py-") as d:
        address = f"unix:{d}/plant.sock"
        proc = subprocess.Popen(
            [str(battery_sim_bin), "serve", "--addr", address],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "RUST_LOG": "warn"},
        )
        line = proc.stdout.readline().strip()
        assert line == f"listening on {address}", line
        yield address
        proc.terminate()
        proc.wait(timeout=10)
        assert not pathlib.Path(d, "plant.sock").exists(), "the server removes its socket"
