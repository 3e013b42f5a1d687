"""Cell-steps per second of VectorChargingEnv from Python, beside the Rust client, on one server.

    python client-py/bench/vector_env_bench.py [--address HOST:PORT or unix:PATH] [--cells 256] [--dt 60]
        [--seconds 2] [--rounds 5]

Without --address it starts target/release/battery-sim serve on a free loopback port. Each
round runs the Python environment for --seconds, then `battery-sim bench --stream` (the
Rust client) for as long, against the same server; alternating keeps a busy machine's
load from favouring either side. Both drive the same pack (the bench's: SOC 0.3 at
298.15 K, auto-reset) at 1C on every cell, so the ratio is the Python client's own cost.
The last line is JSON: both rates, their ratio, and the Rust client's p50 split of the
server's time per step (physics, the rest) from battery-sim bench.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import time

import numpy as np

from battery_sim import VectorChargingEnv

REPO = pathlib.Path(__file__).resolve().parents[2]
BINARY = REPO / "target" / "release" / "battery-sim"
SPLIT = ("server_p50_us", "physics_p50_us", "rest_p50_us", "outside_p50_us")


def python_steps(address: str, cells: int, dt: float, seconds: float) -> tuple:
    """Steps and wall seconds of VectorChargingEnv at 1C for about `seconds`."""
    env = VectorChargingEnv(cells, address=address, control_step_s=dt, soc=0.3, temp_k=298.15)
    try:
        env.reset(seed=0)
        one_c = np.full((cells, 1), env.pack.info.one_c_current_a, dtype=np.float32)
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            env.step(one_c)
            steps += 1
        return steps, time.perf_counter() - start
    finally:
        env.close()


def rust_bench(address: str, cells: int, dt: float, seconds: float) -> dict:
    """The JSON line of one `battery-sim bench --stream` run."""
    run = subprocess.run(
        [str(BINARY), "bench", "--endpoint", address, "--cells", str(cells), "--dt", str(dt),
         "--stream", "--seconds", str(seconds), "--no-baseline"],
        capture_output=True, text=True, check=True,
    )
    return json.loads(run.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address")
    ap.add_argument("--cells", type=int, default=256)
    ap.add_argument("--dt", type=float, default=60.0)
    ap.add_argument("--seconds", type=float, default=2.0, help="per side and round")
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    server = None
    address = a.address
    if address is None:
        server = subprocess.Popen([str(BINARY), "serve", "--addr", "127.0.0.1:0"], stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True)
        address = server.stdout.readline().strip().removeprefix("listening on ")
    try:
        py_steps, py_wall, rust_rates, rust = 0, 0.0, [], []
        for _ in range(a.rounds):
            steps, wall = python_steps(address, a.cells, a.dt, a.seconds)
            py_steps, py_wall = py_steps + steps, py_wall + wall
            rust.append(rust_bench(address, a.cells, a.dt, a.seconds))
            rust_rates.append(rust[-1]["cell_steps_per_s"])
        python_rate = py_steps * a.cells / py_wall
        # Each round ran for the same time, so the mean of the rates is the overall rate.
        rust_rate = statistics.fmean(rust_rates)
        split = {k: round(statistics.median(r[k] for r in rust), 1) for k in SPLIT}
        ratio = python_rate / rust_rate
        print(f"{a.cells} cells, dt {a.dt} s, {a.rounds} rounds of {a.seconds} s each: "
              f"Python VectorChargingEnv {python_rate:.0f} cell-steps/s; Rust client {rust_rate:.0f}; "
              f"ratio {ratio:.2f}")
        print("server time per step p50 (Rust client, median over rounds): {server_p50_us} us = physics "
              "{physics_p50_us} us + the rest {rest_p50_us} us; latency beyond the server {outside_p50_us} us"
              .format(**split))
        print(json.dumps({"cell_steps_per_s": round(python_rate, 1), "rust_client_cell_steps_per_s": round(rust_rate, 1),
                          "ratio_to_rust_client": round(ratio, 3), **split}))
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)


if __name__ == "__main__":
    main()
