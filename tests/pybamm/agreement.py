"""battery-sim's runs of the reference protocols, and how two trajectories are compared.

Shared by test_agreement.py and fidelity.py. battery-sim is the release binary in
$BATTERY_SIM_BIN_DIR (default target/release under the repository).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

from reference import PROTOCOLS, T25_K, read_csv

REPO = Path(__file__).resolve().parents[2]
FORMS = ("pybamm-spme", "paper")  # battery-sim's presets of --model-form


def binary() -> Path:
    bin_dir = Path(os.environ.get("BATTERY_SIM_BIN_DIR", REPO / "target" / "release"))
    return (bin_dir if bin_dir.is_absolute() else REPO / bin_dir) / "battery-sim"


def cutoffs(cell_path: Path) -> tuple[float, float]:
    c = json.loads(Path(cell_path).read_text())["Parameterisation"]["Cell"]
    return c["Lower voltage cut-off [V]"], c["Upper voltage cut-off [V]"]


def simulate(cell_path: Path, form: str, protocol: str, out_csv: Path,
             grid: tuple[int, str] | None = None) -> dict:
    """battery-sim simulate on the protocol (1 s steps), its trajectory as arrays. grid:
    (radial intervals, "A,S,C" electrolyte intervals) instead of the form's default."""
    prot = PROTOCOLS[protocol]
    v_min, v_max = cutoffs(cell_path)
    cmd = [str(binary()), "simulate",
           "--protocol", "cc" if prot.charge else "discharge",
           "--c-rate", str(prot.c_rate), "--soc0", str(prot.soc0),
           "--t0-k", str(T25_K), "--ambient-k", str(T25_K),
           "--v-max", str(v_max), "--v-min", str(v_min),
           "--t-max-k", "390",  # the references know no temperature limit
           "--soc-target", str(prot.soc_end if prot.soc_end is not None else 1.0),
           "--dt", "1", "--max-time-s", str(3600.0 * prot.max_hours_c / prot.c_rate),
           "--params", str(cell_path), "--model-form", form, "--out", str(out_csv)]
    if grid is not None:
        cmd += ["--particle-intervals", str(grid[0]), "--electrolyte-intervals", grid[1]]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return read_csv(out_csv)


def _crossing(t, y, level, rising: bool) -> float | None:
    """The time y first reaches level, interpolated linearly between the two samples
    around it; None if it never does."""
    hit = np.nonzero(y >= level if rising else y <= level)[0]
    if len(hit) == 0:
        return None
    i = hit[0]
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]))


def end_of_run(run: dict, protocol: str, cell_path: Path) -> tuple[float, str]:
    """When the protocol ended, interpolated within the last step (battery-sim stops at the
    first 1 s step that ends past a limit), and which limit ended it."""
    prot = PROTOCOLS[protocol]
    v_min, v_max = cutoffs(cell_path)
    t, v = run["t_s"], run["voltage_v"]
    if prot.charge:
        at_v = _crossing(t, v, v_max - 1e-9, rising=True)
        at_soc = _crossing(t, run["soc"], prot.soc_end - 1e-9, rising=True)
        ends = [(x, why) for x, why in ((at_v, "V max"), (at_soc, f"SOC {prot.soc_end}"))
                if x is not None]
    else:
        at_v = _crossing(t, v, v_min + 1e-9, rising=False)
        ends = [(at_v, "V min")] if at_v is not None else []
    return min(ends) if ends else (float(t[-1]), "time")


def compare(run: dict, ref: dict, protocol: str, cell_path: Path) -> dict:
    """run against ref: voltage RMS and max on the common 1 s grid (up to the earlier end),
    end times (interpolated) and their relative difference, temperatures at each run's own
    end, the largest temperature difference on the common grid."""
    end_run, why_run = end_of_run(run, protocol, cell_path)
    end_ref, why_ref = end_of_run(ref, protocol, cell_path)
    grid = np.arange(0.0, np.floor(min(end_run, end_ref)) + 0.5, 1.0)
    dv = np.interp(grid, run["t_s"], run["voltage_v"]) - np.interp(grid, ref["t_s"], ref["voltage_v"])
    dt = np.interp(grid, run["t_s"], run["temp_k"]) - np.interp(grid, ref["t_s"], ref["temp_k"])
    T_run = float(np.interp(end_run, run["t_s"], run["temp_k"]))
    T_ref = float(np.interp(end_ref, ref["t_s"], ref["temp_k"]))
    return {
        "rms_mv": float(np.sqrt(np.mean(dv**2))) * 1e3,
        "max_mv": float(np.max(np.abs(dv))) * 1e3,
        "t_max_s": float(grid[np.argmax(np.abs(dv))]),
        "end_s": end_run, "end_ref_s": end_ref, "why": why_run, "why_ref": why_ref,
        "end_rel": end_run / end_ref - 1.0,
        "end_T_k": T_run, "end_T_ref_k": T_ref, "end_dT_k": T_run - T_ref,
        "max_dT_k": float(np.max(np.abs(dt))),
    }


def describe(c: dict) -> str:
    return (f"V RMS {c['rms_mv']:.2f} mV, max {c['max_mv']:.2f} mV (at {c['t_max_s']:.0f} s); "
            f"end {c['end_s']:.1f} s ({c['why']}) vs {c['end_ref_s']:.1f} s ({c['why_ref']}), "
            f"{100 * c['end_rel']:+.2f} %; end T {c['end_T_k']:.2f} vs {c['end_T_ref_k']:.2f} K "
            f"({c['end_dT_k']:+.2f} K), max |dT| {c['max_dT_k']:.2f} K")
