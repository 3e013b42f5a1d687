"""Shape of a governor charge from a `battery-sim simulate` trajectory CSV.

Each control step is labelled by what bound its current: CC (the current limit), CV (the
voltage within 1 mV of its limit), CT (the temperature within 0.01 K of its limit), CV+CT
(both). Runs of one label become phases; a phase shorter than 1.5 control steps (the
one-step hand-over between two limits) is counted into the phase before it.

    python3 shape.py TRAJ.csv --i-max-a 111.52 [--v-max-v 4.2] [--t-max-k 320.15]

prints one Markdown table fragment: time | shape | peak V | peak T.
"""
import argparse
import numpy as np


def phases(t_s, current_a, voltage_v, temp_k, i_max_a, v_max_v, t_max_k):
    """[(label, duration_s)] of a charge, with one-step hand-overs merged."""
    raw = []
    for k in range(1, len(t_s)):
        if current_a[k] >= i_max_a * (1 - 1e-9):
            label = "CC"
        else:
            v_bound = voltage_v[k] >= v_max_v - 1e-3
            t_bound = temp_k[k] >= t_max_k - 1e-2
            label = {(True, True): "CV+CT", (True, False): "CV",
                     (False, True): "CT", (False, False): "free"}[(v_bound, t_bound)]
        dt = t_s[k] - t_s[k - 1]
        if raw and raw[-1][0] == label:
            raw[-1][1] += dt
        else:
            raw.append([label, dt])
    step_s = t_s[1] - t_s[0]
    merged = []
    for label, dur in raw:
        if merged and (dur < 1.5 * step_s or merged[-1][0] == label):
            merged[-1][1] += dur
        else:
            merged.append([label, dur])
    return merged


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("--i-max-a", type=float, required=True)
    ap.add_argument("--v-max-v", type=float, default=4.2)
    ap.add_argument("--t-max-k", type=float, default=320.15)
    a = ap.parse_args()
    d = np.genfromtxt(a.csv, delimiter=",", names=True)
    ph = phases(d["t_s"], d["current_a"], d["voltage_v"], d["temp_k"],
                a.i_max_a, a.v_max_v, a.t_max_k)
    shape = " → ".join(f"{label} {dur / 60:.1f}" for label, dur in ph)
    print(f"{d['t_s'][-1] / 60:.1f} min | {shape} | {d['voltage_v'].max():.3f} V | "
          f"{d['temp_k'].max() - 273.15:.1f} °C")


if __name__ == "__main__":
    main()
