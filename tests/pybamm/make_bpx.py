"""PyBaMM parameter sets -> BPX 1.1 files, validated by `bpx` and loaded back by PyBaMM.

The cross-check's test cells (docs/fidelity.md). They stand in for the official BPX example
cells (About:Energy's NMC/graphite pouch and LFP 18650), whose files carry no licence that
lets the project commit them; these are derived from PyBaMM's BSD-3-Clause parameter sets
and are written at test time into a scratch directory, never committed:

    python tests/pybamm/make_bpx.py --out DIR [--cells chen2020,mohtat2020,prada2013] [--compare]

For each cell: the stoichiometry window is PyBaMM's electrode SOH at the voltage cut-offs
(so battery-sim's SOC, linear in the anode stoichiometry between the file's limits, is
PyBaMM's `initial_soc`), every function is written as a BPX expression when PyBaMM's
expression tree can be (checked numerically against PyBaMM), else a 201-point table;
activation energies are fitted from three temperatures and checked to be Arrhenius. The
file is validated with `bpx.parse_bpx_obj` and loaded back with
`pybamm.ParameterValues.create_from_bpx`; `--compare` also runs PyBaMM's SPMe on the file
and on the original set (same SOC 1) and prints the difference, which should be ~0.
"""

from __future__ import annotations

import argparse
import atexit
import copy
import json
import math
import os
import shutil
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")

# bpx's Function.to_python_function() writes a temporary .py file per call and never
# deletes it: keep them in a private directory, removed at exit.
tempfile.tempdir = tempfile.mkdtemp(prefix="bpx-fn-")
atexit.register(shutil.rmtree, tempfile.tempdir, True)

import bpx  # noqa: E402
import numpy as np  # noqa: E402
import pybamm  # noqa: E402

F = pybamm.constants.F.value  # C/mol, the exact SI value PyBaMM uses
R = pybamm.constants.R.value  # J/(mol K)


@dataclass(frozen=True)
class Cell:
    """One test cell: a PyBaMM parameter set and what its BPX file needs besides."""

    name: str  # file stem and the name the tests and the doc use
    pybamm_set: str
    description: str
    # Parameters added to (or replacing) the set's before export, with the reason.
    stand_ins: dict = field(default_factory=dict)
    stand_ins_reason: str = ""
    # Functions written as tables although they have an expression, with the reason.
    as_tables: frozenset = frozenset()
    as_tables_reason: str = ""


# Prada2013 (A123 ANR26650 LFP/graphite, 2.3 Ah) has no thermal parameters at all: no
# densities, heat capacities, cooling area, cell volume or heat transfer coefficient, so
# PyBaMM's lumped thermal model cannot run on it. The cross-check compares two
# implementations of the same lumped model on the same file, so any plausible block will
# do; this one is a 26650 can (26 mm x 65 mm: its volume and its whole outer surface), a
# whole-cell density of 2200 kg/m3 (the 76 g of an A123 26650 in that volume), a round
# 1000 J/(kg K) and Chen2020's h = 10 W/(m2 K); copper and aluminium collectors (of zero
# thickness, as PyBaMM's BPX reader sets them).
_R26650, _H26650 = 0.013, 0.065
_PRADA_THERMAL = {
    "Cell volume [m3]": math.pi * _R26650**2 * _H26650,
    "Cell cooling surface area [m2]": 2 * math.pi * _R26650 * _H26650 + 2 * math.pi * _R26650**2,
    "Total heat transfer coefficient [W.m-2.K-1]": 10.0,
    "Negative current collector thickness [m]": 0.0,
    "Positive current collector thickness [m]": 0.0,
    "Negative current collector conductivity [S.m-1]": 5.96e7,
    "Positive current collector conductivity [S.m-1]": 3.55e7,
    **{
        f"{layer} {prop}": value
        for layer in ("Negative current collector", "Positive current collector",
                      "Negative electrode", "Separator", "Positive electrode")
        for prop, value in (("density [kg.m-3]", 2200.0),
                            ("specific heat capacity [J.kg-1.K-1]", 1000.0))
    },
}

CELLS = {
    c.name: c
    for c in (
        Cell("chen2020", "Chen2020",
             "LG M50 21700, graphite(-SiOx) / NMC811, 5 Ah: the hard case (strongly polarised "
             "electrolyte at 2C, where PyBaMM's SPMe is far from its DFN)"),
        Cell("mohtat2020", "Mohtat2020",
             "graphite / NMC532 pouch, 5 Ah: the clean case (SPMe within 1 mV of the DFN)"),
        Cell("prada2013", "Prada2013",
             "A123 26650, graphite / LFP, 2.3 Ah: the LFP cell (flat OCP, 50 nm particles)",
             stand_ins=_PRADA_THERMAL,
             stand_ins_reason="Prada2013 has no thermal parameters; a 26650 can's volume and "
                              "surface, 2200 kg/m3 and 1000 J/(kg K) for the whole cell and "
                              "h = 10 W/(m2 K) stand in",
             as_tables=frozenset({"electrolyte conductivity"}),
             as_tables_reason="Prada2013's conductivity is a quartic in c_e that turns negative "
                              "above 4264 mol/m3, and battery-sim refuses a conductivity that is "
                              "not positive on all of [0, 8192] mol/m3; written as a table over "
                              "[0, 3000] mol/m3, which PyBaMM and battery-sim both extend "
                              "linearly (upwards)"),
    )
}


# ----------------------------------------------------------------------------------------
# PyBaMM expression tree -> BPX expression string (one variable x; exp, tanh, cosh)
# ----------------------------------------------------------------------------------------
class NotExpressible(Exception):
    pass


_BINARY = {"Addition": "+", "Subtraction": "-", "Multiplication": "*", "Division": "/",
           "Power": "**"}
_UNARY = {"Exp": "exp", "Tanh": "tanh", "Cosh": "cosh"}  # what bpx and PyBaMM both evaluate


def _number(v: float) -> str:
    s = repr(float(v))
    return f"({s})" if v < 0 else s


def tree_to_bpx(sym: pybamm.Symbol) -> str:
    kind = type(sym).__name__
    if isinstance(sym, pybamm.Scalar):
        return _number(sym.value)
    if isinstance(sym, pybamm.Variable) and sym.name == "x":
        return "x"
    if kind in _BINARY:
        a, b = sym.children
        return f"({tree_to_bpx(a)} {_BINARY[kind]} {tree_to_bpx(b)})"
    if kind == "Negate":
        return f"(-{tree_to_bpx(sym.children[0])})"
    if kind in _UNARY:
        return f"{_UNARY[kind]}({tree_to_bpx(sym.children[0])})"
    if kind == "Sqrt":  # bpx validates sqrt(), but PyBaMM cannot evaluate it
        return f"({tree_to_bpx(sym.children[0])} ** 0.5)"
    if kind == "Sinh":
        u = tree_to_bpx(sym.children[0])
        return f"((exp({u}) - exp(-{u})) / 2)"
    raise NotExpressible(kind)


def _value(v) -> float:
    # An interpolant evaluates to a 1x1 array, an expression to a scalar.
    x = v.evaluate() if isinstance(v, pybamm.Symbol) else v
    return float(np.asarray(x).reshape(-1)[0]) if np.size(x) == 1 else float(x)


def function_to_bpx(fn, args_after_x, x_grid, notes: list[str], what: str, table=False):
    """A BPX FloatFunctionTable for fn(x, *args_after_x): a number, an expression (checked
    against PyBaMM at 8 points) or, failing that or when asked, a table on x_grid."""
    if table:
        return {"x": [float(v) for v in x_grid],
                "y": [_value(fn(pybamm.Scalar(v), *args_after_x)) for v in x_grid]}
    if not callable(fn):
        return float(fn)
    expr = fn(pybamm.Variable("x"), *args_after_x)
    if not isinstance(expr, pybamm.Symbol):
        return float(expr)
    if not expr.has_symbol_of_classes(pybamm.Variable):
        return float(expr.evaluate())
    try:
        s = tree_to_bpx(expr)
        bpx.Function.validate(s)
        f = bpx.Function(s).to_python_function()
        for xv in x_grid[:: max(1, len(x_grid) // 7)]:
            want = _value(fn(pybamm.Scalar(xv), *args_after_x))
            got = float(f(xv))
            if not math.isclose(want, got, rel_tol=1e-9, abs_tol=1e-15):
                raise AssertionError(f"{what}: expression {got} != PyBaMM {want} at x = {xv}")
        return s
    except NotExpressible as e:
        notes.append(f"{what}: PyBaMM node {e} has no BPX form; written as a "
                     f"{len(x_grid)}-point table")
    return {"x": [float(v) for v in x_grid],
            "y": [_value(fn(pybamm.Scalar(v), *args_after_x)) for v in x_grid]}


def arrhenius_energy(fn, args_at, t_ref: float, notes: list[str], what: str, dt=10.0) -> float:
    """Activation energy [J/mol] of fn = g * exp(Ea/R (1/T_ref - 1/T)), from T_ref and
    T_ref + dt, checked at T_ref - 2 dt. args_at(T) gives fn's arguments."""
    if not callable(fn):
        return 0.0
    f1, f2 = _value(fn(*args_at(t_ref))), _value(fn(*args_at(t_ref + dt)))
    if f1 == f2:
        return 0.0
    ea = R * math.log(f2 / f1) / (1.0 / t_ref - 1.0 / (t_ref + dt))
    f3 = _value(fn(*args_at(t_ref - 2 * dt)))
    if not math.isclose(f3, f1 * math.exp(ea / R * (1.0 / t_ref - 1.0 / (t_ref - 2 * dt))),
                        rel_tol=1e-6):
        notes.append(f"{what}: temperature dependence is not Arrhenius (fitted {ea:.0f} J/mol)")
    return round(ea, 6)


# ----------------------------------------------------------------------------------------
# PyBaMM ParameterValues -> BPX document
# ----------------------------------------------------------------------------------------
def parameter_values(cell: Cell) -> pybamm.ParameterValues:
    """The cell's PyBaMM set with its stand-ins."""
    pv = pybamm.ParameterValues(cell.pybamm_set)
    pv.update(cell.stand_ins, check_already_exists=False)
    return pv


def pybamm_to_bpx(pv: pybamm.ParameterValues, cell: Cell) -> tuple[dict, list[str]]:
    """The BPX document for pv and the list of what the mapping changed or dropped."""
    notes: list[str] = []
    if cell.stand_ins:
        notes.append(f"stand-ins: {cell.stand_ins_reason}")
    if cell.as_tables:
        notes.append(f"tables: {cell.as_tables_reason}")
    t_ref = float(pv["Reference temperature [K]"])
    c_e0 = float(pv["Initial concentration in electrolyte [mol.m-3]"])
    sto_grid = np.linspace(0.0, 1.0, 201)
    ce_grid = np.linspace(0.0, 3000.0, 151)
    T_ref = pybamm.Scalar(t_ref)
    x0, x100, y100, y0 = pybamm.lithium_ion.get_min_max_stoichiometries(pv)

    def electrode(domain: str, sto_min: float, sto_max: float) -> dict:
        D = domain.capitalize()
        eps = float(pv[f"{D} electrode porosity"])
        b_e = float(pv[f"{D} electrode Bruggeman coefficient (electrolyte)"])
        b_s = float(pv[f"{D} electrode Bruggeman coefficient (electrode)"])
        eps_s = float(pv[f"{D} electrode active material volume fraction"])
        radius = float(pv[f"{D} particle radius [m]"])
        c_max = float(pv[f"Maximum concentration in {domain} electrode [mol.m-3]"])
        sigma = float(pv[f"{D} electrode conductivity [S.m-1]"])
        j0 = pv[f"{D} electrode exchange-current density [A.m-2]"]
        # BPX: j0 = F k sqrt(c_e/c_e0 x (1 - x)) Arrhenius; k from x = 0.5 at c_e0, checked
        # at two other points.
        k = _value(j0(c_e0, 0.5 * c_max, c_max, t_ref)) / (F * 0.5)
        for ce, x in [(500.0, 0.2), (1500.0, 0.8)]:
            if not math.isclose(F * k * math.sqrt(ce / c_e0 * x * (1 - x)),
                                _value(j0(ce, x * c_max, c_max, t_ref)), rel_tol=1e-6):
                notes.append(f"{D} j0 is not of BPX's form sqrt(c_e x (1 - x)): k fitted at x = 0.5")
                break
        diffusivity = pv[f"{D} particle diffusivity [m2.s-1]"]
        return {
            "Thickness [m]": float(pv[f"{D} electrode thickness [m]"]),
            "Porosity": eps,
            "Transport efficiency": eps**b_e,  # PyBaMM reads b = ln B / ln eps back
            # BPX's conductivity is the effective one: fold PyBaMM's (1 - eps)^b_s in.
            "Conductivity [S.m-1]": sigma * (1.0 - eps) ** b_s,
            "Particle radius [m]": radius,
            "Surface area per unit volume [m-1]": 3.0 * eps_s / radius,
            "Maximum concentration [mol.m-3]": c_max,
            "Minimum stoichiometry": float(sto_min),
            "Maximum stoichiometry": float(sto_max),
            "Diffusivity [m2.s-1]": function_to_bpx(diffusivity, (T_ref,), sto_grid, notes,
                                                    f"{D} particle diffusivity"),
            "Diffusivity activation energy [J.mol-1]": arrhenius_energy(
                diffusivity, lambda T: (pybamm.Scalar(0.5), pybamm.Scalar(T)), t_ref, notes,
                f"{D} particle diffusivity"),
            "OCP [V]": function_to_bpx(pv[f"{D} electrode OCP [V]"], (), sto_grid, notes,
                                       f"{D} OCP"),
            "Entropic change coefficient [V.K-1]": function_to_bpx(
                pv[f"{D} electrode OCP entropic change [V.K-1]"], (), sto_grid, notes,
                f"{D} entropic change"),
            "Reaction rate constant [mol.m-2.s-1]": k,
            "Reaction rate constant activation energy [J.mol-1]": arrhenius_energy(
                j0, lambda T: (c_e0, 0.5 * c_max, c_max, T), t_ref, notes, f"{D} j0"),
        }

    t_plus = pv["Cation transference number"]
    if callable(t_plus):
        notes.append("cation transference number is a function; BPX takes a constant "
                     "(its value at c_e0, T_ref)")
        t_plus = _value(t_plus(pybamm.Scalar(c_e0), T_ref))
    if _value(pv["Thermodynamic factor"]) != 1.0:
        notes.append("thermodynamic factor is not 1; BPX fixes it at 1")
    at_ce0 = lambda T: (pybamm.Scalar(c_e0), pybamm.Scalar(T))  # noqa: E731
    electrolyte = {
        "Cation transference number": float(t_plus),
        "Diffusivity [m2.s-1]": function_to_bpx(pv["Electrolyte diffusivity [m2.s-1]"], (T_ref,),
                                                ce_grid, notes, "electrolyte diffusivity"),
        "Diffusivity activation energy [J.mol-1]": arrhenius_energy(
            pv["Electrolyte diffusivity [m2.s-1]"], at_ce0, t_ref, notes, "electrolyte diffusivity"),
        "Conductivity [S.m-1]": function_to_bpx(
            pv["Electrolyte conductivity [S.m-1]"], (T_ref,), ce_grid, notes,
            "electrolyte conductivity", table="electrolyte conductivity" in cell.as_tables),
        "Conductivity activation energy [J.mol-1]": arrhenius_energy(
            pv["Electrolyte conductivity [S.m-1]"], at_ce0, t_ref, notes, "electrolyte conductivity"),
    }
    eps_sep = float(pv["Separator porosity"])
    if eps_sep >= 1.0:  # PyBaMM's reader divides by ln(eps)
        raise ValueError(f"{cell.name}: separator porosity {eps_sep}: PyBaMM cannot read it back")
    separator = {
        "Thickness [m]": float(pv["Separator thickness [m]"]),
        "Porosity": eps_sep,
        "Transport efficiency": eps_sep ** float(pv["Separator Bruggeman coefficient (electrolyte)"]),
    }

    # Lumped thermal: keep PyBaMM's thickness-weighted volumetric heat capacity (collectors
    # included) as one density and one specific heat.
    layers = ["Negative current collector", "Negative electrode", "Separator",
              "Positive electrode", "Positive current collector"]
    thickness = [float(pv[f"{layer} thickness [m]"]) for layer in layers]

    def at_t_ref(v) -> float:
        return _value(v(T_ref)) if callable(v) else float(v)

    rho = [at_t_ref(pv[f"{layer} density [kg.m-3]"]) for layer in layers]
    cp = [at_t_ref(pv[f"{layer} specific heat capacity [J.kg-1.K-1]"]) for layer in layers]
    if any(callable(pv[f"{layer} specific heat capacity [J.kg-1.K-1]"]) for layer in layers):
        notes.append("specific heat capacity depends on temperature; BPX takes its value at T_ref")
    rho_mean = sum(L * d for L, d in zip(thickness, rho)) / sum(thickness)
    rho_cp = sum(L * d * c for L, d, c in zip(thickness, rho, cp)) / sum(thickness)

    cell_section = {
        "Electrode area [m2]": float(pv["Electrode width [m]"]) * float(pv["Electrode height [m]"]),
        "External surface area [m2]": float(pv["Cell cooling surface area [m2]"]),
        "Volume [m3]": float(pv["Cell volume [m3]"]),
        "Number of electrode pairs connected in parallel to make a cell": int(
            pv["Number of electrodes connected in parallel to make a cell"]),
        "Lower voltage cut-off [V]": float(pv["Lower voltage cut-off [V]"]),
        "Upper voltage cut-off [V]": float(pv["Upper voltage cut-off [V]"]),
        "Nominal cell capacity [A.h]": float(pv["Nominal cell capacity [A.h]"]),
        "Reference temperature [K]": t_ref,
        "Density [kg.m-3]": rho_mean,
        "Specific heat capacity [J.K-1.kg-1]": rho_cp / rho_mean,
    }
    state = {
        "Initial conditions": {
            "Initial state-of-charge": 1.0,
            "Initial temperature [K]": float(pv["Initial temperature [K]"]),
            "Initial electrolyte concentration [mol.m-3]": c_e0,
        },
        "Thermal environment": {
            "Ambient temperature [K]": float(pv["Ambient temperature [K]"]),
            "Heat transfer coefficient [W.m-2.K-1]": float(
                pv["Total heat transfer coefficient [W.m-2.K-1]"]),
        },
    }
    citations = pv["citations"] if "citations" in pv.keys() else []
    doc = {
        "Header": {
            "BPX": bpx.__version__,
            "Title": f"PyBaMM's {cell.pybamm_set} parameter set as BPX",
            "Description": f"{cell.description}. Written by battery-sim's tests/pybamm/make_bpx.py "
                           f"from pybamm {pybamm.__version__}; stoichiometry window from PyBaMM's "
                           f"electrode SOH at the voltage cut-offs."
                           + (f" Stand-ins: {cell.stand_ins_reason}." if cell.stand_ins else "")
                           + (f" Tables: {cell.as_tables_reason}." if cell.as_tables else ""),
            "References": "; ".join(str(c) for c in citations),
            "Model": "SPMe",
        },
        "Parameterisation": {
            "Cell": cell_section,
            "Electrolyte": electrolyte,
            "Negative electrode": electrode("negative", x0, x100),
            "Positive electrode": electrode("positive", y100, y0),
            "Separator": separator,
        },
        "State": state,
    }
    notes.append("initial electrode concentrations: replaced by the SOH window and State SOC 1")
    notes.append("per-layer densities and heat capacities: lumped (rho*cp kept)")
    return doc, notes


# ----------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------
def validate(path: Path) -> pybamm.ParameterValues:
    """Parse the file with bpx (strict: any warning but PyBaMM's own is an error) and load
    it with PyBaMM's create_from_bpx; returns the loaded values."""
    doc = json.loads(Path(path).read_text())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        bpx.parse_bpx_obj(copy.deepcopy(doc))  # bpx mutates what it parses
    bpx_warnings = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    if bpx_warnings:
        raise ValueError(f"{path}: bpx warns: {bpx_warnings}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PyBaMM's pydantic deprecation chatter
        return pybamm.ParameterValues.create_from_bpx(str(path))


def export(cell: Cell, out_dir: Path) -> tuple[Path, list[str]]:
    """Write out_dir/<cell>.json, validated and loaded back; returns the path and notes."""
    doc, notes = pybamm_to_bpx(parameter_values(cell), cell)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{cell.name}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    validate(path)
    return path, notes


def round_trip(cell: Cell, path: Path) -> dict:
    """PyBaMM's SPMe with lumped thermal, 1C discharge from SOC 1 (10 min, PyBaMM's default
    mesh), on the original set and on the BPX file: the largest voltage and temperature
    differences. The original is put at the same SOC 1 as the file (its shipped initial
    concentrations are not the SOH's 100 %)."""
    original = parameter_values(cell)
    original.set_initial_state(1.0)
    loaded = validate(path)
    runs = []
    for pv in (original, loaded):
        pv = copy.deepcopy(pv)
        pv["Current function [A]"] = float(pv["Nominal cell capacity [A.h]"])
        sim = pybamm.Simulation(pybamm.lithium_ion.SPMe({"thermal": "lumped"}),
                                parameter_values=pv, solver=pybamm.IDAKLUSolver(rtol=1e-8, atol=1e-10))
        sol = sim.solve([0.0, 600.0], t_interp=np.arange(0.0, 601.0, 1.0))
        runs.append((sol["Voltage [V]"].entries, sol["Volume-averaged cell temperature [K]"].entries))
    (va, ta), (vb, tb) = runs
    return {"max_dv_mv": float(np.max(np.abs(va - vb))) * 1e3,
            "max_dt_k": float(np.max(np.abs(ta - tb)))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="directory for the BPX files")
    ap.add_argument("--cells", default=",".join(CELLS), help=f"of {', '.join(CELLS)}")
    ap.add_argument("--compare", action="store_true",
                    help="also run PyBaMM on each file and on its original set")
    args = ap.parse_args(argv)
    for name in filter(None, args.cells.split(",")):
        cell = CELLS[name]
        path, notes = export(cell, args.out)
        print(f"{path}: bpx {bpx.__version__} valid, loaded by pybamm {pybamm.__version__}")
        for n in notes:
            print(f"  - {n}")
        if args.compare:
            r = round_trip(cell, path)
            print(f"  original vs BPX, SPMe 1C discharge 600 s: max |dV| {r['max_dv_mv']:.2e} mV, "
                  f"max |dT| {r['max_dt_k']:.2e} K")


if __name__ == "__main__":
    sys.exit(main())
