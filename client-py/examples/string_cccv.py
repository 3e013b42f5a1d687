"""CC-CV on a 96-cell series string, on its worst cell, and a plot of the cells' spread.

    battery-sim serve &   python client-py/examples/string_cccv.py [--address 127.0.0.1:50051]

One current drives all 96 cells (spread: +-5 % solid diffusivity and heat generation,
+-0.005 Ohm m^2 film resistance). CC at the full current until the highest cell voltage
reaches 4.2 V, then the current is corrected each step by that cell's voltage error; the
charge ends when the lowest-SOC cell reaches 0.8.
"""

import argparse

import numpy as np

from battery_sim import ChargingEnv

ap = argparse.ArgumentParser()
ap.add_argument("--address", default="127.0.0.1:50051")
ap.add_argument("--cells", type=int, default=96)
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--plot", default="string_cccv.png")
args = ap.parse_args()

spread = dict(diffusivity_scale_spread=0.05, heat_generation_spread=0.05, film_resistance_spread_ohm_m2=0.005)
env = ChargingEnv(args.address, observation="outputs", control_step_s=30, soc=0.3, temp_k=298.15,
                  cells_per_string=args.cells, variation=spread, seed=args.seed)
obs, info = env.reset(seed=args.seed)
i_max, v_max = float(env.action_space.high[0]), 4.2
current, rows = i_max, [(0.0, 0.0, info)]
while True:
    # The BMS view: [min_soc, mean_soc, max_voltage_v, max_temp_k].
    obs, reward, terminated, truncated, info = env.step(np.array([current], dtype=np.float32))
    rows.append((info["episode_time_s"][0], current, info))
    if terminated or truncated:
        break
    worst_v = obs[2]
    if worst_v >= v_max or current < i_max:  # CV on the worst cell: ~1 A per 3 mV of error
        current = float(np.clip(current + (v_max - worst_v) / 3e-3, 0.0, i_max))
env.close()
last = rows[-1][2]
print(f"{args.cells} cells charged to lowest SOC {last['soc'].min():.3f} in {rows[-1][0] / 60:.1f} min; "
      f"highest cell {max(r[2]['voltage_v'].max() for r in rows):.4f} V, {max(r[2]['temp_k'].max() for r in rows):.2f} K; "
      f"spread at the end {1e3 * np.ptp(last['voltage_v']):.1f} mV, {np.ptp(last['temp_k']):.2f} K")

import matplotlib  # noqa: E402  (optional dependency, only for the plot)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

t = np.array([r[0] for r in rows]) / 60
fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
axes[0].step(t, [r[1] for r in rows], where="pre")
axes[0].set_ylabel("string current (A)")
for ax, key, label, limit in zip(axes[1:], ("voltage_v", "temp_k", "soc"), ("cell voltage (V)", "cell temperature (K)", "cell SOC"),
                                 (v_max, 320.15, 0.8)):
    values = np.array([r[2][key] for r in rows])  # (steps, cells)
    ax.fill_between(t, values.min(axis=1), values.max(axis=1), alpha=0.3, label="all cells (min-max)")
    worst = values.max(axis=1) if key != "soc" else values.min(axis=1)
    ax.plot(t, worst, c="C3", lw=1.2, label="worst cell")
    ax.axhline(limit, ls="--", c="k", lw=0.8)
    ax.set_ylabel(label)
axes[1].legend(loc="lower right")
axes[-1].set_xlabel("time (min)")
fig.suptitle(f"CC-CV on the worst cell of a {args.cells}-cell string (seed {args.seed})")
fig.tight_layout()
fig.savefig(args.plot)
print(f"plot: {args.plot}")
