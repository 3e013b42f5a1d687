"""battery-sim's side reactions against PyBaMM's on the same cell and cycles (issue 27).

PyBaMM's OKane2022 set (LG M50 with O'Kane et al. 2022's SEI and plating values) goes to
PyBaMM 26's SPMe with lumped thermal and to `battery-sim cycle` as a BPX file made from it
(make_bpx.py) with `--model-form pybamm-spme` and the electrode-average plating site, the
laws PyBaMM names and OKane2022's values (battery-sim's defaults). The fresh SEI's film
(5 nm at 2e5 Ohm m) goes in as the anode's film resistance, so both start with the same
drop. The cycle: CC-CV at 1C to 4.2 V and C/20, 10 min rest, 1C discharge to 2.5 V, 10 min
rest, from SOC 0.3; per cycle the discharge capacity and the lithium lost to SEI and to
plating.

    python tests/pybamm/ageing.py --out DIR [--cycles 100] [--sei reaction-limited]
        [--plating partially-reversible] [--ambient-k 298.15] [--c-rate 1] [--pybamm-model dfn]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")

import numpy as np  # noqa: E402
import pybamm  # noqa: E402

import make_bpx  # noqa: E402
from agreement import binary  # noqa: E402

F = pybamm.constants.F.value
FRESH_FILM_OHM_M2 = 5e-9 * 2e5  # OKane2022's initial SEI thickness x its resistivity
SEI_OPTION = {"reaction-limited": "reaction limited",
              "solvent-diffusion-limited": "solvent-diffusion limited"}
PLATING_OPTION = {"partially-reversible": "partially reversible",
                  "irreversible": "irreversible"}
PYBAMM_MODEL = {"spme": pybamm.lithium_ion.SPMe, "dfn": pybamm.lithium_ion.DFN}
CELL = make_bpx.Cell(
    "okane2022", "OKane2022",
    "LG M50 21700 with O'Kane et al. 2022's SEI and plating values, 5 Ah")


def bpx_cell(out_dir: Path) -> Path:
    """The OKane2022 BPX file, with the fresh SEI's film as battery-sim's film resistance."""
    path, _ = make_bpx.export(CELL, out_dir)
    doc = json.loads(path.read_text())
    user = doc["Parameterisation"].setdefault("User-defined", {})
    user["battery-sim: negative electrode film resistance [Ohm.m2]"] = FRESH_FILM_OHM_M2
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def pybamm_cycles(cycles: int, sei: str, plating: str, ambient_k: float, c_rate: float,
                  soc0: float = 0.3, form: str = "spme") -> tuple[list[dict], float]:
    """PyBaMM's SPMe or DFN over `cycles` cycles: per cycle its capacity and Li lost (A h)."""
    pv = pybamm.ParameterValues("OKane2022")
    pv.update({"Ambient temperature [K]": ambient_k, "Initial temperature [K]": ambient_k})
    model = PYBAMM_MODEL[form]({
        "thermal": "lumped", "SEI": SEI_OPTION[sei], "SEI film resistance": "distributed",
        "lithium plating": PLATING_OPTION[plating]})
    step = [f"Charge at {c_rate}C until 4.2 V", "Hold at 4.2 V until C/20",
            "Rest for 10 minutes", "Discharge at 1C until 2.5 V", "Rest for 10 minutes"]
    experiment = pybamm.Experiment([tuple(step)] * cycles)
    sim = pybamm.Simulation(model, parameter_values=pv, experiment=experiment,
                            solver=pybamm.IDAKLUSolver(rtol=1e-6, atol=1e-8))
    start = time.perf_counter()
    sol = sim.solve(initial_soc=soc0)
    wall = time.perf_counter() - start
    rows = []
    for k, cyc in enumerate(sol.cycles):
        if cyc is None or len(cyc.steps) < len(step):  # a solver failure ends the list
            break
        discharge = cyc.steps[3]
        q = discharge["Discharge capacity [A.h]"].entries
        rows.append({
            "cycle": k + 1,
            "capacity_ah": float(q[-1] - q[0]),
            "lli_sei_ah": float(cyc["Loss of lithium to negative SEI [mol]"].entries[-1]) * F / 3600,
            "lli_plating_ah": float(
                cyc["Loss of lithium to negative lithium plating [mol]"].entries[-1]) * F / 3600,
            "max_temp_k": float(np.max(cyc["Volume-averaged cell temperature [K]"].entries)),
        })
    return rows, wall


def battery_sim_cycles(cell: Path, out_csv: Path, cycles: int, sei: str, plating: str,
                       ambient_k: float, c_rate: float, soc0: float = 0.3) -> tuple[list[dict], float]:
    """`battery-sim cycle` on the same cell, laws and cycles."""
    cmd = [str(binary()), "cycle", "--params", str(cell), "--model-form", "pybamm-spme",
           "--charge", "cccv", "--c-rate", str(c_rate), "--soc-target", "1",
           "--discharge-c-rate", "1", "--v-max", "4.2", "--v-min", "2.5", "--rest-s", "600",
           "--dt", "10", "--soc0", str(soc0), "--ambient-k", str(ambient_k),
           "--cycles", str(cycles), "--degradation", "sei,plating", "--sei-law", sei,
           "--plating-law", plating, "--plating-site", "electrode-average",
           "--out", str(out_csv)]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    with open(out_csv) as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    return rows, wall


def compare(ours: list[dict], theirs: list[dict]) -> dict:
    """After the last cycle both ran: the capacity each lost since cycle 1, and the lithium
    lost to SEI and to plating, with battery-sim's relative differences."""
    n = min(len(ours), len(theirs))
    a, b = ours[n - 1], theirs[n - 1]
    lost_a = ours[0]["capacity_ah"] - a["capacity_ah"]
    lost_b = theirs[0]["capacity_ah"] - b["capacity_ah"]
    rel = lambda x, y: (x - y) / y if y else float("nan")  # noqa: E731
    return {
        "cycles": n,
        "capacity_lost_ah": (lost_a, lost_b, rel(lost_a, lost_b)),
        "lli_sei_ah": (a["lli_sei_ah"], b["lli_sei_ah"], rel(a["lli_sei_ah"], b["lli_sei_ah"])),
        "lli_plating_ah": (a["lli_plating_ah"], b["lli_plating_ah"],
                           rel(a["lli_plating_ah"], b["lli_plating_ah"])),
        "first_capacity_ah": (ours[0]["capacity_ah"], theirs[0]["capacity_ah"],
                              rel(ours[0]["capacity_ah"], theirs[0]["capacity_ah"])),
        "max_temp_k": (max(r["max_temp_k"] for r in ours[:n]),
                       max(r["max_temp_k"] for r in theirs[:n]), None),
    }


def run(out_dir: Path, cycles: int, sei: str, plating: str, ambient_k: float,
        c_rate: float, form: str = "spme") -> dict:
    cell = bpx_cell(out_dir)
    theirs, wall_pybamm = pybamm_cycles(cycles, sei, plating, ambient_k, c_rate, form=form)
    ours, wall_ours = battery_sim_cycles(
        cell, out_dir / f"cycles-{sei}-{plating}-{ambient_k}-{c_rate}.csv", cycles, sei,
        plating, ambient_k, c_rate)
    if not ours or not theirs:
        raise RuntimeError(f"no cycle to compare: battery-sim ran {len(ours)}, PyBaMM's {form} "
                           f"{len(theirs)} ({theirs[-1] if theirs else ''})")
    result = compare(ours, theirs)
    result["wall_s"] = (wall_ours, wall_pybamm)
    return result


def describe(r: dict) -> str:
    lines = [f"{r['cycles']} cycles; wall battery-sim {r['wall_s'][0]:.1f} s, "
             f"PyBaMM {r['wall_s'][1]:.1f} s"]
    for key in ("first_capacity_ah", "capacity_lost_ah", "lli_sei_ah", "lli_plating_ah",
                "max_temp_k"):
        a, b, rel = r[key]
        tail = "" if rel is None else f" ({rel:+.1%})"
        lines.append(f"  {key}: battery-sim {a:.6g}, PyBaMM {b:.6g}{tail}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--sei", default="reaction-limited", choices=SEI_OPTION)
    ap.add_argument("--plating", default="partially-reversible", choices=PLATING_OPTION)
    ap.add_argument("--ambient-k", type=float, default=298.15)
    ap.add_argument("--c-rate", type=float, default=1.0)
    ap.add_argument("--pybamm-model", default="spme", choices=PYBAMM_MODEL)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    print(describe(run(a.out, a.cycles, a.sei, a.plating, a.ambient_k, a.c_rate,
                       a.pybamm_model)))


if __name__ == "__main__":
    sys.exit(main())
