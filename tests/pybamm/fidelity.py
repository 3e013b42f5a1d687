"""The figure of docs/fidelity.md: Chen2020 (make_bpx.py) at 1C and 2C charge from SOC 0.3,
PyBaMM's SPMe and DFN against battery-sim's two forms, voltage and temperature.

    BATTERY_SIM_BIN_DIR=target/release ~/.cache/battery-sim-pybamm/venv/bin/python \\
        tests/pybamm/fidelity.py [--out docs/fidelity/chen2020-charge.png] [--work DIR]

Uses the venv scripts/pybamm-check.sh builds (PyBaMM, bpx, matplotlib). Takes about a
minute: four PyBaMM solves (two of them DFN) and four battery-sim runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agreement import REPO, compare  # noqa: E402
from lab import Lab  # noqa: E402

CELL = "chen2020"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "fidelity" / "chen2020-charge.png")
    ap.add_argument("--work", type=Path, default=None, help="scratch directory (default: a temporary one)")
    args = ap.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="fidelity-"))
    lab = Lab(work)
    path = lab.cell(CELL)

    fig, axes = plt.subplots(3, 2, figsize=(10, 9), sharex="col",
                             gridspec_kw={"height_ratios": [2, 1.2, 1.2]})
    for col, protocol in enumerate(("charge_1C", "charge_2C")):
        spme, _ = lab.ref(CELL, protocol)
        dfn, _ = lab.ref(CELL, protocol, model="dfn")
        ours = lab.run(CELL, "pybamm-spme", protocol)
        paper = lab.run(CELL, "paper", protocol)
        curves = [("PyBaMM SPMe (n160)", spme, "k", "-"), ("PyBaMM DFN (n80)", dfn, "0.55", "-"),
                  ("battery-sim pybamm-spme (default grid)", ours, "C0", "--"),
                  ("battery-sim paper", paper, "C3", ":")]
        v_ax, dv_ax, t_ax = axes[:, col]
        for label, d, colour, style in curves:
            v_ax.plot(d["t_s"] / 60, d["voltage_v"], color=colour, ls=style, label=label)
            t_ax.plot(d["t_s"] / 60, d["temp_k"] - 273.15, color=colour, ls=style)
        for label, d, colour, style in curves[1:]:
            grid = np.arange(0.0, min(d["t_s"][-1], spme["t_s"][-1]), 1.0)
            dv = np.interp(grid, d["t_s"], d["voltage_v"]) - np.interp(grid, spme["t_s"], spme["voltage_v"])
            dv_ax.plot(grid / 60, 1e3 * dv, color=colour, ls=style)
        c = compare(ours, spme, protocol, path)
        v_ax.set_title(f"{protocol.replace('_', ' ')}: pybamm-spme {c['rms_mv']:.2f} mV RMS, "
                       f"end {100 * c['end_rel']:+.2f} %, T {c['end_dT_k']:+.2f} K", fontsize=9)
        v_ax.set_ylabel("voltage [V]")
        dv_ax.set_ylabel("V - PyBaMM SPMe [mV]")
        dv_ax.set_ylim(*{"charge_1C": (-20, 35), "charge_2C": (-80, 150)}[protocol])
        dv_ax.axhline(0, color="k", lw=0.5)
        t_ax.set_ylabel("temperature [°C]")
        t_ax.set_xlabel("time [min]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Chen2020 as BPX, CC charge from SOC 0.3 at 25 °C, lumped thermal "
                 "(PyBaMM 26.10, IDAKLU)", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"{args.out} ({', '.join(f'{k} {v:.1f} s' for k, v in lab.walls.items() if 'pybamm' in k)})")


if __name__ == "__main__":
    sys.exit(main())
