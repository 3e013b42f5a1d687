"""PyBaMM's reference runs for the cross-check: SPMe or DFN with lumped thermal on a BPX file.

    python tests/pybamm/reference.py CELL.json --out DIR [--model spme|dfn] [--points 160]
                                     [--protocols charge_1C,charge_2C,discharge_1C]

writes DIR/<model>_<protocol>_n<points>.csv (and a .json beside each: timings, states,
why it stopped, the initial stoichiometries). The protocols, at 25 °C (ambient = initial =
298.15 K), lumped thermal:

    charge_1C, charge_2C   CC charge from SOC 0.3 to the upper cut-off or SOC 0.8, whichever
                           comes first
    discharge_1C           CC discharge from SOC 1 to the lower cut-off (at most 1.2 h)

SOC is battery-sim's: linear in the anode's bulk stoichiometry between the file's minimum
and maximum, so SOC 0.8 is reached after exactly 0.5 of the anode window's charge (the
run's end time). The initial state is PyBaMM's `set_initial_state(soc)` (its electrode SOH
at the cut-offs), which for files from make_bpx.py is the same window; `initial_sto`
overrides it with explicit stoichiometries where a file's window differs (the tests check).

"points" is the number of finite volumes in every domain (x_n, x_s, x_p, r_n, r_p).
Solver: IDAKLU, rtol 1e-8, atol 1e-10 (one retry at atol 1e-8 where IDA fails); output on
a 1 s grid plus the event time at a cut-off. CSV columns: t_s, current_a (positive =
charging), voltage_v, temp_k, soc, sto_surf_n, sto_surf_p, sto_bulk_n, sto_bulk_p, then
PyBaMM's voltage terms (V = ocv_surf + eta_r + eta_c + dphi_e + dphi_s for the SPMe) and
the total heat q_total_w.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")

import numpy as np  # noqa: E402
import pybamm  # noqa: E402

T25_K = 298.15
RTOL, ATOL, ATOL_RETRY = 1e-8, 1e-10, 1e-8
F = pybamm.constants.F.value


@dataclass(frozen=True)
class Protocol:
    soc0: float
    c_rate: float  # > 0
    charge: bool
    soc_end: float | None  # the SOC at which a charge is complete
    max_hours_c: float  # a time limit, in hours at 1C


PROTOCOLS = {
    "charge_1C": Protocol(0.3, 1.0, True, 0.8, 0.6),
    "charge_2C": Protocol(0.3, 2.0, True, 0.8, 0.6),
    "discharge_1C": Protocol(1.0, 1.0, False, None, 1.2),
}

COLUMNS = [  # CSV column, PyBaMM variable, sign
    ("t_s", "Time [s]", 1.0),
    ("current_a", "Current [A]", -1.0),  # PyBaMM's positive is discharge
    ("voltage_v", "Voltage [V]", 1.0),
    ("temp_k", "Volume-averaged cell temperature [K]", 1.0),
    ("sto_surf_n", "X-averaged negative particle surface stoichiometry", 1.0),
    ("sto_surf_p", "X-averaged positive particle surface stoichiometry", 1.0),
    ("sto_bulk_n", "Average negative particle stoichiometry", 1.0),
    ("sto_bulk_p", "Average positive particle stoichiometry", 1.0),
    ("ocv_surf_v", "Surface open-circuit voltage [V]", 1.0),
    ("eta_r_v", "X-averaged reaction overpotential [V]", 1.0),
    ("eta_c_v", "X-averaged concentration overpotential [V]", 1.0),
    ("dphi_e_v", "X-averaged electrolyte ohmic losses [V]", 1.0),
    ("dphi_s_v", "X-averaged solid phase ohmic losses [V]", 1.0),
    ("q_total_w", "Total heating [W]", 1.0),
]


def load(path: Path) -> pybamm.ParameterValues:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PyBaMM's pydantic deprecation chatter
        pv = pybamm.ParameterValues.create_from_bpx(str(path))
    pv.update({"Ambient temperature [K]": T25_K, "Initial temperature [K]": T25_K})
    return pv


def anode_window(path: Path) -> tuple[float, float, float]:
    """The file's anode stoichiometry at SOC 0 and 1, and the window's charge in A s."""
    p = json.loads(Path(path).read_text())["Parameterisation"]
    neg, cell = p["Negative electrode"], p["Cell"]
    eps_s = neg["Surface area per unit volume [m-1]"] * neg["Particle radius [m]"] / 3.0
    area = cell["Electrode area [m2]"] * cell[
        "Number of electrode pairs connected in parallel to make a cell"]
    lo, hi = neg["Minimum stoichiometry"], neg["Maximum stoichiometry"]
    charge = F * eps_s * neg["Thickness [m]"] * area * neg["Maximum concentration [mol.m-3]"] * (hi - lo)
    return lo, hi, charge


def pybamm_initial_sto(pv: pybamm.ParameterValues, soc: float) -> tuple[float, float]:
    """PyBaMM's own bulk stoichiometries at `soc` (its electrode SOH at the cut-offs)."""
    pv = pv.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pv.set_initial_state(soc)
    return (float(pv["Initial concentration in negative electrode [mol.m-3]"])
            / float(pv["Maximum concentration in negative electrode [mol.m-3]"]),
            float(pv["Initial concentration in positive electrode [mol.m-3]"])
            / float(pv["Maximum concentration in positive electrode [mol.m-3]"]))


def var_pts(points: int) -> dict:
    return {d: points for d in ("x_n", "x_s", "x_p", "r_n", "r_p")}


def solve(cell_path: Path, model: str, protocol: str, points: int,
          initial_sto: tuple[float, float] | None = None, atol: float = ATOL) -> tuple[dict, dict]:
    """One run: (columns as arrays, information about the run)."""
    prot = PROTOCOLS[protocol]
    pv = load(cell_path)
    current = prot.c_rate * float(pv["Nominal cell capacity [A.h]"])
    lo, hi, window_as = anode_window(cell_path)
    t_end = 3600.0 * prot.max_hours_c / prot.c_rate
    if prot.soc_end is not None:  # the anode's stoichiometry moves at I / (its charge)
        t_end = min(t_end, (prot.soc_end - prot.soc0) * window_as / current)
    pv.update({"Current function [A]": -current if prot.charge else current})
    if initial_sto is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pv.set_initial_state(prot.soc0)
    else:
        for dom, sto in zip(("negative", "positive"), initial_sto):
            pv.update({f"Initial concentration in {dom} electrode [mol.m-3]":
                       sto * float(pv[f"Maximum concentration in {dom} electrode [mol.m-3]"])})
    kind = {"spme": pybamm.lithium_ion.SPMe, "dfn": pybamm.lithium_ion.DFN}[model]
    start = time.perf_counter()
    sim = pybamm.Simulation(kind({"thermal": "lumped"}), parameter_values=pv,
                            solver=pybamm.IDAKLUSolver(rtol=RTOL, atol=atol),
                            var_pts=var_pts(points))
    try:
        sol = sim.solve(t_eval=[0.0, t_end], t_interp=np.append(np.arange(0.0, t_end, 1.0), t_end))
    except pybamm.SolverError:
        if atol == ATOL_RETRY:
            raise
        return solve(cell_path, model, protocol, points, initial_sto, ATOL_RETRY)
    wall = time.perf_counter() - start
    data = {col: sign * np.asarray(sol[name].entries, dtype=float) for col, name, sign in COLUMNS}
    data["soc"] = (data["sto_bulk_n"] - lo) / (hi - lo)
    info = {
        "cell": Path(cell_path).stem, "model": model, "protocol": protocol, "points": points,
        "pybamm": pybamm.__version__, "rtol": RTOL, "atol": atol,
        "wall_s": round(wall, 2), "solve_s": round(float(sol.solve_time.value), 3),
        "states": int(sim.built_model.len_rhs_and_alg),
        "termination": str(sol.termination), "t_end_s": float(data["t_s"][-1]),
        "t_limit_s": t_end,
        "initial_sto": [float(data["sto_bulk_n"][0]), float(data["sto_bulk_p"][0])],
        "initial_sto_explicit": initial_sto is not None,
    }
    return data, info


def csv_columns() -> list[str]:
    return ["t_s", "current_a", "voltage_v", "temp_k", "soc"] + [c for c, _, _ in COLUMNS[4:]]


def write(out_dir: Path, data: dict, info: dict) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"{info['model']}_{info['protocol']}_n{info['points']}"
    cols = csv_columns()
    with open(out_dir / f"{stem}.csv", "w") as f:
        f.write(",".join(cols) + "\n")
        np.savetxt(f, np.column_stack([data[c] for c in cols]), delimiter=",", fmt="%.10g")
    (out_dir / f"{stem}.json").write_text(json.dumps(info, indent=1) + "\n")
    return out_dir / f"{stem}.csv"


def run(cell_path: Path, out_dir: Path, model: str, protocol: str, points: int,
        initial_sto=None, reuse: bool = False) -> tuple[dict, dict]:
    """solve() and write(), or read an earlier run of the same file and settings if `reuse`."""
    stem = out_dir / f"{model}_{protocol}_n{points}"
    digest = hashlib.sha256(Path(cell_path).read_bytes()).hexdigest()
    if reuse and stem.with_suffix(".json").exists():
        info = json.loads(stem.with_suffix(".json").read_text())
        if (info.get("pybamm"), info.get("cell_sha256"), info.get("initial_sto_explicit")) == (
                pybamm.__version__, digest, initial_sto is not None):
            return read_csv(stem.with_suffix(".csv")), info
    data, info = solve(cell_path, model, protocol, points, initial_sto)
    info["cell_sha256"] = digest
    write(out_dir, data, info)
    return data, info


def read_csv(path: Path) -> dict:
    """A CSV with a header line as {column: array}; numeric columns as floats, the others
    (battery-sim's `limit`) as strings."""
    with open(path) as f:
        header = f.readline().strip().split(",")
        rows = [line.rstrip("\n").split(",") for line in f if line.strip()]
    out = {}
    for k, c in enumerate(header):
        col = [r[k] for r in rows]
        try:
            out[c] = np.array(col, dtype=float)
        except ValueError:
            out[c] = np.array(col)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cell", type=Path, help="a BPX file")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--model", choices=("spme", "dfn"), default="spme")
    ap.add_argument("--points", default="160", help="one or more, e.g. 20,40,80")
    ap.add_argument("--protocols", default=",".join(PROTOCOLS))
    args = ap.parse_args(argv)
    for points in map(int, args.points.split(",")):
        for prot in filter(None, args.protocols.split(",")):
            _, info = run(args.cell, args.out, args.model, prot, points)
            print(f"{args.out}/{args.model}_{prot}_n{points}: {info['termination']} at "
                  f"{info['t_end_s']:.1f} s, {info['states']} states, {info['wall_s']} s wall",
                  flush=True)


if __name__ == "__main__":
    sys.exit(main())
