"""What runs on the nodes: a plant server per node, and one study trial against it."""

from __future__ import annotations

import ctypes
import io
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from typing import Optional

import ray
from ray import tune
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

#: The namespace of the launcher's named actors.
NAMESPACE = "battery_sim"

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the process that started it dies, so a
    crashed actor or trial leaves no server or agent behind."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def binary(name: str, bin_dir: Optional[str]) -> str:
    """The path of `battery-sim` or `ddpg-agent` on this node: in `bin_dir`, else on PATH."""
    path = str(pathlib.Path(bin_dir, name)) if bin_dir else shutil.which(name)
    if not path or not os.access(path, os.X_OK):
        where = f"in {bin_dir}" if bin_dir else "on PATH (or give --bin-dir)"
        raise FileNotFoundError(f"{name} not found {where} on node {ray.util.get_node_ip_address()}")
    return path


def server_name(run_id: str, node_id: str) -> str:
    """The name of the plant-server actor of one launcher run on one node."""
    return f"plant-server-{run_id}-{node_id}"


def node_label(node_id: str) -> str:
    """A node as trials.csv names it: its IP and the start of its Ray node id."""
    return f"{ray.util.get_node_ip_address()}/{node_id[:8]}"


@ray.remote(num_cpus=0)
class PlantServer:
    """`battery-sim serve` on a Unix socket of this node, for the trials placed here."""

    def __init__(self, bin_dir: Optional[str], socket_dir: Optional[str]):
        self._dir = tempfile.mkdtemp(prefix="battery-sim-ray-", dir=socket_dir)
        self._address = f"unix:{self._dir}/plant.sock"
        self._log = open(pathlib.Path(self._dir, "serve.log"), "w")
        self._proc = subprocess.Popen(
            [binary("battery-sim", bin_dir), "serve", "--addr", self._address],
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
            env={**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")},
            preexec_fn=_die_with_parent,
        )
        line = self._proc.stdout.readline().strip()
        if line != f"listening on {self._address}":
            self.stop()
            raise RuntimeError(f"battery-sim serve did not start: {line!r}")

    def endpoint(self) -> str:
        """The server's address for `ddpg-agent --endpoint`."""
        return self._address

    def pid(self) -> int:
        """The server's process id."""
        return self._proc.pid

    def stop(self) -> Optional[int]:
        """Stops the server (SIGTERM, then SIGKILL after 10 s); returns its exit code."""
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._log.close()
        shutil.rmtree(self._dir, ignore_errors=True)
        return self._proc.returncode


def start_servers(run_id: str, alive: list, bin_dir: Optional[str], socket_dir: Optional[str]) -> list:
    """A `PlantServer` pinned to each node of `alive` (entries of `ray.nodes()`), named for
    `run_id` so that the trials and env runners there find it; waits until all listen."""
    servers = [
        PlantServer.options(
            name=server_name(run_id, n["NodeID"]),
            namespace=NAMESPACE,
            scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False),
        ).remote(bin_dir, socket_dir)
        for n in alive
    ]
    ray.get([s.endpoint.remote() for s in servers])  # raises if one failed to start
    return servers


def stop_servers(servers: list) -> None:
    """Stops every server and its actor; a lost node's server dies with its actor."""
    for s in servers:
        try:
            ray.get(s.stop.remote(), timeout=30)
        except Exception as e:
            print(f"warning: could not stop a plant server: {e}", file=sys.stderr)
        ray.kill(s)


def node_server(run_id: str) -> str:
    """The endpoint of the plant server on the node this process runs on."""
    node_id = ray.get_runtime_context().get_node_id()
    try:
        server = ray.get_actor(server_name(run_id, node_id), namespace=NAMESPACE)
    except ValueError:
        raise RuntimeError(f"no plant server on node {node_label(node_id)}: it joined after the launch") from None
    return ray.get(server.endpoint.remote())


@ray.remote(num_cpus=0)
class Collector:
    """On the driver's node: unpacks each trial's run directories into the study directory."""

    def __init__(self, out: str):
        self._out = pathlib.Path(out)

    def store(self, subdir: str, archive: bytes) -> None:
        """Unpacks one trial's tar archive into `out/subdir`."""
        dest = self._out / subdir
        dest.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(dest, filter="data")


def _archive(root: pathlib.Path, names: list) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in names:
            tar.add(root / name, arcname=name)
    return buf.getvalue()


def run_trial(config: dict) -> None:
    """A Ray Tune trainable: one `ddpg-agent trial` against this node's server.

    `config["trial"]` holds the trial's `ddpg-agent trial` flags and the study
    subdirectory it belongs to; `config["launch"]` what the launcher shares with every trial.
    """
    trial, launch = config["trial"], config["launch"]
    node_id = ray.get_runtime_context().get_node_id()
    endpoint = node_server(launch["run_id"])
    with tempfile.TemporaryDirectory(prefix="battery-sim-trial-") as d:
        root = pathlib.Path(d)
        args = list(trial["args"])
        if trial.get("config_toml"):
            (root / "grid.toml").write_text(trial["config_toml"])
            args += ["--config", str(root / "grid.toml")]
        study = root / "study"
        log = root / "trial.log"
        agent = binary("ddpg-agent", launch["bin_dir"])
        with open(log, "w") as err:
            proc = subprocess.run(
                [agent, "trial", "--endpoint", endpoint, *args, "--out", str(study)],
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
                # The agent records the commit of the checkout it is run in: the binary's.
                cwd=os.path.dirname(agent),
                preexec_fn=_die_with_parent,
            )
        if proc.returncode != 0:
            tail = log.read_text()[-2000:]
            raise RuntimeError(f"ddpg-agent trial {' '.join(args)} failed ({proc.returncode}):\n{tail}")
        done = json.loads(proc.stdout.strip().splitlines()[-1])
        collector = ray.get_actor(launch["collector"], namespace=NAMESPACE)
        ray.get(collector.store.remote(trial["subdir"], _archive(study, ["config.toml", *done["runs"]])))
    tune.report(
        {
            "trial": done["trial"],
            "runs": ",".join(done["runs"]),
            "node": node_label(node_id),
            "wall_s": done["wall_s"],
            "finished_unix_s": time.time(),
            "commit": done["commit"],
        }
    )
