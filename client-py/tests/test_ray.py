"""The study on a real local Ray cluster: `ray start --head` plus a second node process on
this machine (one CPU each, token authentication on, a token made here), two short trials
against the two nodes' servers, gathered on the driver. Needs the `ray` extra: `pip install
"./client-py[ray]"` (.ci/run installs it; under CI=true a missing Ray fails, not skips)."""

import csv
import importlib
import json
import math
import os
import pathlib
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from conftest import REPO

if os.environ.get("CI"):
    importlib.import_module("ray")
else:
    pytest.importorskip("ray")

# The binaries conftest.py takes: $BATTERY_SIM_BIN_DIR, else the release build.
BIN_DIR = pathlib.Path(os.environ.get("BATTERY_SIM_BIN_DIR", REPO / "target" / "release"))
# The `ray` command of the interpreter running the tests, whatever is first on PATH.
RAY = [sys.executable, "-m", "ray.scripts.scripts"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive_nodes(address: str, env: dict) -> int:
    r = subprocess.run([*RAY, "status", "--address", address], env=env, capture_output=True, text=True)
    return sum(line.strip().startswith("1 node_") for line in r.stdout.split("Pending:")[0].splitlines())


def _session_pids(sid: int) -> list:
    """Processes still in the session `sid` (each Ray node process runs in its own)."""
    pids = []
    for p in pathlib.Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if os.getsid(int(p.name)) == sid:
                    pids.append(int(p.name))
            except (ProcessLookupError, PermissionError):
                pass
    return pids


def _processes_mentioning(text: str) -> list:
    found = []
    for p in pathlib.Path("/proc").iterdir():
        try:
            if p.name.isdigit() and text in (p / "cmdline").read_bytes().decode(errors="replace"):
                found.append(int(p.name))
        except OSError:
            pass
    return found


def _stop_node(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + 30
    while _session_pids(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.5)
    for pid in _session_pids(proc.pid):
        os.kill(pid, signal.SIGKILL)
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster():
    """(address, environment, scratch directory) of a head and a second node on loopback."""
    with tempfile.TemporaryDirectory(prefix="bsray-") as d:
        env = {
            **os.environ,
            "RAY_AUTH_TOKEN": secrets.token_hex(32),
            "RAY_USAGE_STATS_ENABLED": "0",
            "PYTHONPATH": str(REPO / "client-py"),
            "OPENBLAS_NUM_THREADS": "1",
        }
        address = f"127.0.0.1:{_free_port()}"
        small = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--object-store-memory=100000000",
                 "--disable-usage-stats", f"--temp-dir={d}/ray", "--block"]
        logs = open(pathlib.Path(d, "ray.log"), "w")
        nodes = []
        try:
            nodes.append(subprocess.Popen(
                [*RAY, "start", "--head", f"--port={address.split(':')[1]}", "--include-dashboard=false", *small],
                env=env, stdout=logs, stderr=logs, start_new_session=True))
            deadline = time.monotonic() + 120
            while _alive_nodes(address, env) < 1:
                assert time.monotonic() < deadline, "the head did not start"
                time.sleep(1)
            nodes.append(subprocess.Popen([*RAY, "start", f"--address={address}", *small],
                                          env=env, stdout=logs, stderr=logs, start_new_session=True))
            while _alive_nodes(address, env) < 2:
                assert time.monotonic() < deadline, "the second node did not join"
                time.sleep(1)
            yield address, env, pathlib.Path(d)
        finally:
            for proc in reversed(nodes):
                _stop_node(proc)
            logs.close()


def _study(address, env, *args, timeout_s=420):
    return subprocess.run(
        [sys.executable, "-m", "battery_sim.ray", "study", "--address", address, *args],
        env=env, capture_output=True, text=True, timeout=timeout_s,
    )


def _metrics_without_wall_time(path: pathlib.Path) -> list:
    with open(path) as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def test_two_trials_spread_over_two_nodes_and_come_back_with_their_servers_stopped(cluster, unix_server):
    address, env, scratch = cluster
    out = scratch / "study"
    r = _study(address, env, "--seeds", "1", "--episodes", "20", "--aged-episodes", "10",
               "--scenarios", "plating", "--scenario-seeds", "1",
               "--bin-dir", str(BIN_DIR), "--socket-dir", str(scratch), "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    with open(out / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    # A paper trial per observation mode, each a fresh run and its adaptation on the aged
    # cell, then the scenario's run.
    assert sorted(row["run"] for row in rows) == [
        "full-seed0", "full-seed0-aged", "plating-reduced-seed0", "reduced-seed0", "reduced-seed0-aged"]
    assert {(row["obs"], row["cell"], row["scenario"]) for row in rows} == {
        ("reduced", "fresh", ""), ("reduced", "aged", ""), ("full", "fresh", ""), ("full", "aged", ""),
        ("reduced", "fresh", "plating")}
    # One CPU a node, one CPU a trial: the two paper trials started on the two nodes at once.
    paper = [row for row in rows if not row["scenario"]]
    assert len({row["node"] for row in paper}) == 2
    for row in rows:
        for col in ("governor_charge_time_min", "test_return", "max_voltage_violation_v",
                    "max_temp_violation_k", "max_plating_violation_v", "run_wall_s", "trial_wall_s"):
            assert math.isfinite(float(row[col])), (col, row)
        # A charge time only for a validation charge that reached the target.
        assert row["reached_target"] in ("True", "False")
        if row["reached_target"] == "True":
            assert 0 < float(row["charge_time_min"]) <= 240, row
        else:
            assert row["charge_time_min"] == "", row
        run = out / row["run"]
        assert (run / "metrics.csv").exists() and (run / "actor.ot").exists()
        assert len((run / "metrics.csv").read_text().splitlines()) == 1 + (20 if row["cell"] == "fresh" else 10)
    assert (out / "reduced-seed0" / "fresh_policy_on_aged.json").exists()
    timing = json.loads((out / "timing.json").read_text())
    assert timing["cluster_nodes"] == 2 and timing["jobs"] == 2
    report = (out / "report.md").read_text()
    assert "on a Ray cluster of 2 nodes, one `battery-sim serve` per node" in report
    assert "plating" in report.lower()
    assert (out / "fresh_curves.png").exists()
    # The same trial run here against one local server gives the same runs, to the digit.
    local = scratch / "local"
    subprocess.run([str(BIN_DIR / "ddpg-agent"), "trial", "--endpoint", unix_server, "--obs", "reduced", "--seed", "0",
                    "--episodes", "20", "--aged-episodes", "10", "--out", str(local)],
                   env=env, check=True, capture_output=True, timeout=300)
    for run in ("reduced-seed0", "reduced-seed0-aged"):
        assert _metrics_without_wall_time(out / run / "metrics.csv") == _metrics_without_wall_time(local / run / "metrics.csv")
    # Each node's server was stopped and its socket directory removed.
    assert _processes_mentioning(str(scratch / "battery-sim-ray-")) == []
    assert list(scratch.glob("battery-sim-ray-*")) == []


def test_a_missing_binary_is_named_and_leaves_nothing_running(cluster):
    address, env, scratch = cluster
    r = _study(address, env, "--seeds", "1", "--episodes", "10", "--bin-dir", str(scratch / "nowhere"),
               "--socket-dir", str(scratch), "--out", str(scratch / "bad"), timeout_s=120)
    assert r.returncode != 0
    assert f"battery-sim not found in {scratch / 'nowhere'}" in r.stderr
    assert _processes_mentioning(str(scratch / "battery-sim-ray-")) == []


def test_rllib_sac_trains_with_an_env_runner_on_each_node_against_its_server(cluster):
    address, env, scratch = cluster
    r = subprocess.run(
        [sys.executable, str(REPO / "client-py" / "examples" / "train_sac_rllib.py"), "--address", address,
         "--env-runners", "2", "--iterations", "3", "--bin-dir", str(BIN_DIR), "--socket-dir", str(scratch)],
        env=env, capture_output=True, text=True, timeout=420,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    runners = next(line for line in r.stdout.splitlines() if line.startswith("env runners on nodes: "))
    assert len(set(eval(runners.removeprefix("env runners on nodes: ")))) == 2, runners
    assert "iteration 3: " in r.stdout
    assert "validation charge: " in r.stdout
    assert _processes_mentioning(str(scratch / "battery-sim-ray-")) == []


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--seeds", "0"], "--seeds must be positive, got 0"),
        (["--seeds", "1", "--episodes", "-5"], "--episodes must be positive, got -5"),
        (["--seeds", "1", "--cpus-per-trial", "nan"], "--cpus-per-trial must be positive, got nan"),
        (["--seeds", "1", "--grid", "episodes"], "--grid expects FIELD=V1,V2,..., got 'episodes'"),
        (["--seeds", "1", "--obs", "everything"], "invalid choice: 'everything'"),
    ],
)
def test_bad_flags_are_refused_by_name_before_joining_a_cluster(flags, message, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "battery_sim.ray", "study", "--address", "127.0.0.1:1", "--out", str(tmp_path), *flags],
        env={**os.environ, "PYTHONPATH": str(REPO / "client-py")}, capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 2 and message in r.stderr, r.stderr
