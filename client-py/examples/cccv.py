"""CC-CV in a few lines against a running server, and a plot of its trajectory.

    battery-sim serve &   python client-py/examples/cccv.py [--address 127.0.0.1:50051]
"""

import argparse

import numpy as np

from battery_sim import ChargingEnv

ap = argparse.ArgumentParser()
ap.add_argument("--address", default="127.0.0.1:50051")
ap.add_argument("--plot", default="cccv.png")
args = ap.parse_args()

env = ChargingEnv(args.address, observation="outputs", control_step_s=30, soc=0.3, temp_k=298.15)
obs, info = env.reset()
i_max, v_max = float(env.action_space.high[0]), 4.2
current, rows = i_max, [(0.0, 0.0, info["voltage_v"], info["temp_k"], info["soc"])]
while True:
    obs, reward, terminated, truncated, info = env.step(np.array([current], dtype=np.float32))
    rows.append((info["episode_time_s"], info["current_a"], info["voltage_v"], info["temp_k"], info["soc"]))
    if terminated or truncated:
        break
    if info["voltage_v"] >= v_max or current < i_max:  # CV: take back ~1 A per 3 mV of excess
        current = float(np.clip(current + (v_max - info["voltage_v"]) / 3e-3, 0.0, i_max))
env.close()
print(f"charged to SOC {rows[-1][4]:.3f} in {rows[-1][0] / 60:.1f} min, max V {max(r[2] for r in rows):.4f} V")

import matplotlib.pyplot as plt  # noqa: E402  (optional dependency, only for the plot)

t = np.array([r[0] for r in rows]) / 60
fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
for ax, k, label in zip(axes, (1, 2, 3, 4), ("current (A)", "voltage (V)", "temperature (K)", "SOC")):
    values = [r[k] for r in rows]
    # The current holds over each step (drawn as steps); the others are samples.
    ax.step(t, values, where="pre") if k == 1 else ax.plot(t, values, marker=".")
    ax.set_ylabel(label)
axes[1].axhline(v_max, ls="--", c="k", lw=0.8)
axes[-1].set_xlabel("time (min)")
fig.tight_layout()
fig.savefig(args.plot)
print(f"plot: {args.plot}")
