"""Cell-steps per second of VectorChargingEnv from Python against a local server.

    python client-py/bench/vector_env_bench.py [--address HOST:PORT or unix:PATH] [--cells 256] [--seconds 5] [--dt 60]

Without --address it starts target/release/battery-sim serve on a free loopback port.
It first times the server-side work alone (the same pack stepped by `battery-sim bench`,
in Rust, in this run) so the Python figure reads as a ratio of it.
"""

import argparse
import json
import pathlib
import subprocess
import time

import numpy as np

from battery_sim import VectorChargingEnv

REPO = pathlib.Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address")
    ap.add_argument("--cells", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--dt", type=float, default=60.0)
    a = ap.parse_args()
    server = None
    address = a.address
    binary = REPO / "target" / "release" / "battery-sim"
    if address is None:
        server = subprocess.Popen([str(binary), "serve", "--addr", "127.0.0.1:0"], stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True)
        address = server.stdout.readline().strip().removeprefix("listening on ")
    try:
        env = VectorChargingEnv(a.cells, address=address, control_step_s=a.dt)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        lo, hi = env.single_action_space.low[0], env.single_action_space.high[0]
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < a.seconds and steps < 1_000_000:
            env.step(rng.uniform(lo, hi, size=(a.cells, 1)).astype(np.float32))
            steps += 1
        wall = time.perf_counter() - start
        env.close()
        python_rate = steps * a.cells / wall
        rust = subprocess.run(
            [str(binary), "bench", "--endpoint", address, "--cells", str(a.cells), "--dt", str(a.dt),
             "--stream", "--seconds", str(min(a.seconds, 3.0)), "--no-baseline"],
            capture_output=True, text=True, check=True,
        )
        rust_rate = json.loads(rust.stdout.strip().splitlines()[-1])["cell_steps_per_s"]
        print(f"{a.cells} cells, dt {a.dt} s: Python VectorChargingEnv {python_rate:.0f} cell-steps/s; "
              f"Rust client on the same server {rust_rate:.0f}; ratio {python_rate / rust_rate:.2f}")
        print(json.dumps({"cell_steps_per_s": round(python_rate, 1), "rust_client_cell_steps_per_s": rust_rate,
                          "ratio_to_rust_client": round(python_rate / rust_rate, 3)}))
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)


if __name__ == "__main__":
    main()
