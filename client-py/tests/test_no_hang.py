"""The Python client never hangs a user's process (issue 30): scripts as a user writes them,
each in a subprocess against a real server of its own, must end within 5 s of the event
(the script's end, a Ctrl-C, an exception, the server killed, a `del env`), beyond what the
interpreter takes to exit with the same imports (torch's teardown: up to seconds on a loaded
machine), with the right exit code and no traceback but the main thread's; where the server
lives on, the packs are gone after. Every environment: ChargingEnv (one cell, and 256 in
Gymnasium's SyncVectorEnv), VectorChargingEnv and PackVecEnv (1 and 256 cells), the RLlib
env (`node_cell_env`: one cell, and 256 in a SyncVectorEnv as RLlib's env runners make
them); SB3's and RLlib's where their extras are installed.

Gymnasium < 1.4 closes a vector env left open from `VectorEnv.__del__`, during the
interpreter's finalization: a client that then waited on grpcio's threads (gone by then)
hung the process for ever."""

import importlib.util
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

import pytest

LIMIT_S = 5.0  # from the event to the process's end, beyond the interpreter's own exit (below)

PRELUDE = """
import faulthandler, gc, signal, sys, time, urllib.request
faulthandler.register(signal.SIGUSR1, all_threads=True)  # the test's view of a hang
import gymnasium as gym
import numpy as np
ADDR, METRICS = sys.argv[1], sys.argv[2]

def packs():
    text = urllib.request.urlopen(f"http://{METRICS}/metrics", timeout=5).read().decode()
    return next(int(line.split()[1]) for line in text.splitlines() if line.startswith("battery_sim_packs "))
"""

# Each kind of environment: the module it needs (or None) and the code that makes `env` of
# N cells, `step()` and `reset(i)` (a seed: a new pack).
KINDS = {
    "ChargingEnv": (None, """
from battery_sim import ChargingEnv
if N == 1:
    env = ChargingEnv(ADDR)
else:  # a user's N cells of it: Gymnasium's own vector env over N of them
    env = gym.make_vec("battery_sim/FastCharge-v0", num_envs=N, vectorization_mode="sync", address=ADDR)
CURRENT = 30.0
"""),
    "VectorChargingEnv": (None, """
from battery_sim import VectorChargingEnv
env = VectorChargingEnv(N, address=ADDR)
CURRENT = 30.0
"""),
    "PackVecEnv": ("stable_baselines3", """
from battery_sim.sb3 import PackVecEnv
env = PackVecEnv(N, ADDR)
CURRENT = 0.2
def reset(i):  # SB3's seeding
    env.seed(i)
    env.reset()
"""),
    "rllib": ("ray", """
from battery_sim.ray.rllib import node_cell_env
if N == 1:
    env = node_cell_env({"address": ADDR})
else:  # as RLlib's env runners vectorise it
    env = gym.vector.SyncVectorEnv([lambda: node_cell_env({"address": ADDR})] * N)
CURRENT = 0.2
"""),
}

# What every kind shares: a step at CURRENT (a one-cell env resets itself at an episode's end),
# and a reset with a seed unless the kind has its own.
STEPPING = """
ACTIONS = np.full((N, 1) if N > 1 or not isinstance(env, gym.Env) else (1,), CURRENT, dtype=np.float32)
def step():
    *_, terminated, truncated, _ = env.step(ACTIONS)
    if isinstance(env, gym.Env) and (terminated or truncated):
        env.reset()
if "reset" not in globals():
    def reset(i):
        env.reset(seed=i)
"""

_STEP_FOREVER = """
reset(0)
print("EVENT", flush=True)
while True:
    step()
"""

# name -> (the script's body after its env; what the test does once the script prints EVENT,
# the exit code expected, the exception its one traceback ends on, or None for no traceback)
CASES = {
    # The script ends without close(): the reported hang (Gymnasium 1.2's VectorEnv.__del__).
    "exit-without-close": ("""
reset(0)
start = time.monotonic()
while time.monotonic() - start < 1.0:
    step()
print("EVENT", flush=True)
""", "wait", 0, None),
    # Ctrl-C in a training loop.
    "sigint-in-step": (_STEP_FOREVER, "sigint", -signal.SIGINT, "KeyboardInterrupt"),
    # Ctrl-C while a step waits on a server that does not answer (stopped).
    "sigint-in-step-server-stopped": (_STEP_FOREVER, "stop-server-sigint", -signal.SIGINT, "KeyboardInterrupt"),
    # Ctrl-C while a reset (a new pack: the stream ends, the pack is deleted and created)
    # waits on a server that does not answer.
    "sigint-in-reset-server-stopped": ("""
reset(0)
print("EVENT", flush=True)
i = 0
while True:
    i += 1
    reset(i)
""", "stop-server-sigint", -signal.SIGINT, "KeyboardInterrupt"),
    # An exception in the user's training loop.
    "exception-in-loop": ("""
reset(0)
for _ in range(5):
    step()
print("EVENT", flush=True)
raise RuntimeError("the policy diverged")
""", "wait", 1, "RuntimeError: the policy diverged"),
    # The server is killed mid-run: the step raises UNAVAILABLE.
    "server-killed": (_STEP_FOREVER, "kill-server", 1, "UNAVAILABLE"),
    # A notebook: `del env` and a collection free the pack at once; the process goes on.
    "del-and-gc": ("""
reset(0)
for _ in range(5):
    step()
del env
gc.collect()
print("PACKS", packs(), flush=True)
print("EVENT", flush=True)
""", "wait", 0, None),
}

# Every case for each kind at one size; the script's end (the reported hang) at both.
SIZES = {"ChargingEnv": 1, "VectorChargingEnv": 256, "PackVecEnv": 256, "rllib": 1}
RUNS = [(case, kind, n) for case in CASES for kind, n in SIZES.items()]
RUNS += [("exit-without-close", kind, 257 - n) for kind, n in SIZES.items()]


class Server:
    """A server of the test's own, with its metrics: it is stopped, or killed, by some cases."""

    def __init__(self, binary):
        self.proc = subprocess.Popen(
            [str(binary), "serve", "--addr", "127.0.0.1:0", "--metrics-addr", "127.0.0.1:0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "RUST_LOG": "warn"},
        )
        lines = [self.proc.stdout.readline().strip() for _ in range(2)]
        self.address = next(x.removeprefix("listening on ") for x in lines if x.startswith("listening on "))
        self.metrics = next(x.removeprefix("metrics on ") for x in lines if x.startswith("metrics on "))

    def packs(self) -> int:
        text = urllib.request.urlopen(f"http://{self.metrics}/metrics", timeout=5).read().decode()
        return next(int(x.split()[1]) for x in text.splitlines() if x.startswith("battery_sim_packs "))

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)


@pytest.fixture
def own_server(battery_sim_bin):
    server = Server(battery_sim_bin)
    yield server
    if server.proc.poll() is None:
        os.kill(server.proc.pid, signal.SIGCONT)
        server.stop()


def _default_sigint() -> None:
    """In the child, before exec: SIGINT back to its default action."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run(script: str, server: Server, action: str, limit_s: float) -> tuple:
    """Runs the script; at its EVENT line does `action`; returns (exit code, seconds from
    the event to the end, its stdout, its stderr). A script still running `limit_s` after
    the event has its threads' stacks dumped into stderr, and is killed."""
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(
            [sys.executable, "-c", script, server.address, server.metrics],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"},
            # The script is a user's interpreter, whose Ctrl-C raises KeyboardInterrupt: a
            # test run started in the background (nohup, `cmd &` in a script) ignores SIGINT,
            # children inherit that, and Python then installs no handler of its own.
            preexec_fn=_default_sigint,
        )
        try:
            before = []
            for line in proc.stdout:
                if line.strip() == "EVENT":
                    break
                before.append(line)
            else:
                proc.wait(timeout=60)
                err.seek(0)
                before.append(err.read())
                pytest.fail(f"the script ended (exit {proc.returncode}) before its event:\n{''.join(before)}")
            if action == "sigint":
                time.sleep(0.3)
                proc.send_signal(signal.SIGINT)
            elif action == "stop-server-sigint":
                time.sleep(0.2)
                os.kill(server.proc.pid, signal.SIGSTOP)
                time.sleep(0.3)  # the script's next request now waits for ever
                proc.send_signal(signal.SIGINT)
            elif action == "kill-server":
                time.sleep(0.3)
                server.stop()
            event = time.monotonic()
            try:
                proc.wait(timeout=limit_s)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                proc.kill()
                proc.wait()
                err.seek(0)
                # (No stacks below: it was past faulthandler, late in the interpreter's finalization.)
                hung = f"still running {limit_s:.1f} s after the event ({action})"
                pytest.fail(f"the script hung: {hung}; its threads:\n{err.read()}")
            took = time.monotonic() - event
            out = "".join(before) + proc.stdout.read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err.seek(0)
        return proc.returncode, took, out, err.read()


_EXIT_S: dict = {}


def _interpreter_exit_s(kind: str, server: Server) -> float:
    """How long a script that only imports what `kind` needs takes to end, s, the slower of
    two runs: torch's teardown alone takes 1-6 s on two loaded cores, which is not the
    client's to shorten (the tests allow LIMIT_S beyond it)."""
    if kind not in _EXIT_S:
        imports = PRELUDE + KINDS[kind][1].strip().splitlines()[0] + '\nprint("EVENT", flush=True)\n'
        _EXIT_S[kind] = max(_run(imports, server, "wait", 60.0)[1] for _ in range(2))
    return _EXIT_S[kind]


@pytest.mark.parametrize("case, kind, n", RUNS, ids=[f"{c}-{k}-{n}" for c, k, n in RUNS])
def test_the_process_ends_in_time(case, kind, n, own_server):
    module, make_env = KINDS[kind]
    if module is not None and importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed (its extra)")
    body, action, code, exception = CASES[case]
    if kind == "rllib" and code == -signal.SIGINT:
        code = 1  # Ray's sys.excepthook ends the process so on any uncaught exception
    script = PRELUDE + f"N = {n}\n" + make_env + STEPPING + body
    exit_s = _interpreter_exit_s(kind, own_server)
    rc, took, out, err = _run(script, own_server, action, LIMIT_S + exit_s)
    # Shown by pytest -rP:
    print(f"{case}, {kind} of {n}: exit {rc} {took:.2f} s after the event (an import-only script: {exit_s:.2f} s)")
    assert rc == code, f"exit code {rc}, expected {code}; stderr:\n{err}"
    # No traceback but the main thread's own (none from grpcio's threads, from __del__ or
    # from atexit), and that one ends on the exception expected.
    for noise in ("Exception ignored", "Exception in thread", "Error in atexit", "atexit callback"):
        assert noise not in err, err
    if exception is None:
        assert "Traceback" not in err, err
    else:
        assert err.count("Traceback (most recent call last)") == 1, err
        assert exception in err.strip().splitlines()[-1], err
    if case == "del-and-gc":
        assert "PACKS 0" in out, out  # deleted at the `del`, not at exit
    if action in ("wait", "sigint"):
        assert own_server.packs() == 0  # the process deleted its packs on its way out


def test_closing_is_idempotent_and_leaves_nothing_on_the_server(own_server):
    from battery_sim import ChargingEnv, PlantClient, VectorChargingEnv

    envs = [ChargingEnv(own_server.address), VectorChargingEnv(4, address=own_server.address)]
    if importlib.util.find_spec("stable_baselines3") is not None:
        from battery_sim.sb3 import PackVecEnv

        envs.append(PackVecEnv(4, own_server.address))
    with PlantClient(own_server.address) as client:
        stream = client.create_pack(2).stream()
        stream.send([1.0, 1.0])
        stream.close()
        stream.close()
        with pytest.raises(ValueError, match="closed"):
            stream.send([1.0, 1.0])
    assert client.closed
    client.close()
    assert own_server.packs() == len(envs) + 1  # a bare client's pack stays: it may be reused
    for env in envs:
        for _ in range(2):
            start = time.monotonic()
            env.close()
            assert time.monotonic() - start < 1.0
    assert own_server.packs() == 1
