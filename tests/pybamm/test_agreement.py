"""battery-sim's `--model-form pybamm-spme` against PyBaMM 26.10's SPMe (issue 26).

Run with `bash scripts/pybamm-check.sh` (docs/fidelity.md). Each test records its figures
(`record_property("figure", ...)`), which conftest.py prints after pytest's summary.

What is compared: the same BPX file (make_bpx.py, from PyBaMM's own parameter sets) goes
to PyBaMM's SPMe with lumped thermal (reference.py: IDAKLU at rtol 1e-8 / atol 1e-10, 160
finite volumes in every domain, which is converged to 0.01-0.04 mV RMS) and to battery-sim's
release binary, on three protocols at 25 °C: CC charge from SOC 0.3 at 1C and at 2C (to
4.2 V or SOC 0.8) and a 1C discharge from SOC 1 to the lower cut-off.

The issue's targets: voltage RMS within 2 mV at 1C and 2C charge, the end of charge within
0.5 %, the end temperature within 0.2 K. They are asserted on battery-sim's fine grid
(FINE, the reference's own 160 points), where what is left is the difference of the two
implementations of the same equations, and on battery-sim's default grid for the form (80
radial intervals, 80,40,80 in the electrolyte), which adds its discretisation error.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

try:
    import pybamm  # noqa: F401
    import bpx  # noqa: F401
except ImportError as e:  # under CI the suite must not pass by skipping everything
    if CI:
        raise
    pytest.skip(f"PyBaMM or bpx is not installed ({e}); run scripts/pybamm-check.sh",
                allow_module_level=True)

from agreement import binary, compare, describe  # noqa: E402
from lab import Lab  # noqa: E402
from reference import PROTOCOLS, pybamm_initial_sto, load  # noqa: E402

CELLS = ("chen2020", "mohtat2020")
CHARGES = ("charge_1C", "charge_2C")
ALL = tuple(PROTOCOLS)
# battery-sim's finest grid worth running: PyBaMM's 160 finite volumes in every electrolyte
# region and in the particles (a run takes 0.2 s).
FINE = (160, "160,160,160")

# The targets.
V_RMS_MV = 2.0
END_REL = 0.005
END_DT_K = 0.2


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    exe = binary()
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        msg = (f"no battery-sim binary at {exe}: build it (cargo build --release) or set "
               f"BATTERY_SIM_BIN_DIR")
        if CI:
            pytest.fail(msg, pytrace=False)
        pytest.skip(msg)
    return Lab(tmp_path_factory.mktemp("pybamm-check"))


def _record(record_property, label: str, c: dict) -> None:
    record_property("figure", f"{label}: {describe(c)}")


# ---------------------------------------------------------------------------------------
# The files and the initial state: both programs must start from the same cell.
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell", CELLS)
def test_bpx_window_is_pybamms_soh(lab, cell, record_property):
    """make_bpx writes PyBaMM's electrode SOH at the cut-offs as the file's stoichiometry
    window; PyBaMM, reading the file back, must find the same window, or SOC 0.3 would
    mean different states in the two programs."""
    path = lab.cell(cell)
    p = json.loads(path.read_text())["Parameterisation"]
    window = {(d, s): p[f"{d.capitalize()} electrode"][f"{s} stoichiometry"]
              for d in ("negative", "positive") for s in ("Minimum", "Maximum")}
    pv = load(path)
    x0, y0 = pybamm_initial_sto(pv, 0.0)
    x1, y1 = pybamm_initial_sto(pv, 1.0)
    record_property("figure", f"{cell} BPX window: anode {x0:.6f}-{x1:.6f}, cathode "
                              f"{y1:.6f}-{y0:.6f}; notes: {'; '.join(lab.notes(cell))}")
    # 1e-6: PyBaMM's SOH solve is iterative (its own tolerance ~1e-8 on the stoichiometry).
    assert x0 == pytest.approx(window["negative", "Minimum"], abs=1e-6)
    assert x1 == pytest.approx(window["negative", "Maximum"], abs=1e-6)
    assert y1 == pytest.approx(window["positive", "Minimum"], abs=1e-6)
    assert y0 == pytest.approx(window["positive", "Maximum"], abs=1e-6)


@pytest.mark.parametrize("cell", CELLS)
def test_bpx_round_trip(lab, cell, record_property):
    """PyBaMM on the BPX file behaves as PyBaMM on the parameter set it came from (SPMe,
    1C discharge from SOC 1, 600 s): what BPX cannot carry (per-layer heat capacities, the
    shipped initial concentrations) does not change these cells. Measured: 5e-6 mV and
    6e-8 K; the bounds are far below anything the comparisons resolve."""
    import make_bpx
    r = make_bpx.round_trip(make_bpx.CELLS[cell], lab.cell(cell))
    record_property("figure", f"{cell} PyBaMM on the set vs on its BPX file: max |dV| "
                              f"{r['max_dv_mv']:.1e} mV, max |dT| {r['max_dt_k']:.1e} K")
    assert r["max_dv_mv"] < 1e-3 and r["max_dt_k"] < 1e-5


@pytest.mark.parametrize("cell", CELLS)
@pytest.mark.parametrize("protocol", ALL)
def test_same_initial_state(lab, cell, protocol, record_property):
    """battery-sim's SOC (linear in the anode's stoichiometry over the window) and PyBaMM's
    set_initial_state(soc) give the same bulk stoichiometries at t = 0."""
    ref, _ = lab.ref(cell, protocol)
    run = lab.run(cell, "pybamm-spme", protocol)
    dn = run["theta_bulk_n"][0] - ref["sto_bulk_n"][0]
    dp = run["theta_bulk_p"][0] - ref["sto_bulk_p"][0]
    record_property("figure", f"{cell} {protocol} initial bulk stoichiometry: anode "
                              f"{ref['sto_bulk_n'][0]:.6f} ({dn:+.1e}), cathode "
                              f"{ref['sto_bulk_p'][0]:.6f} ({dp:+.1e})")
    # 1e-6 in stoichiometry is ~0.01 mV of OCV on these cells: far below anything below.
    assert abs(dn) < 1e-6 and abs(dp) < 1e-6


# ---------------------------------------------------------------------------------------
# The targets.
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell", CELLS)
@pytest.mark.parametrize("protocol", ALL)
def test_targets_fine_grid(lab, cell, protocol, record_property):
    """On matching meshes the two SPMe implementations agree to the issue's targets, with
    a wide margin (measured: 0.01-0.31 mV RMS, end within 0.04 %, T within 0.01 K). The
    discharge is held to the same bounds although the issue names only the charges."""
    ref, _ = lab.ref(cell, protocol)
    c = compare(lab.run(cell, "pybamm-spme", protocol, FINE), ref, protocol, lab.cell(cell))
    _record(record_property, f"{cell} {protocol} pybamm-spme r{FINE[0]}/x{FINE[1]}", c)
    assert c["why"] == c["why_ref"], "the two runs ended on different limits"
    assert c["rms_mv"] < V_RMS_MV
    assert abs(c["end_rel"]) < END_REL
    assert abs(c["end_dT_k"]) < END_DT_K


@pytest.mark.parametrize("cell", CELLS)
@pytest.mark.parametrize("protocol", ALL)
def test_targets_default_grid(lab, cell, protocol, record_property):
    """battery-sim's default grid for the form (80 radial intervals, 80,40,80 in the
    electrolyte) against the converged reference: its discretisation error is added to
    the difference above, and every target is still met with margin. Measured: Chen2020
    0.14 / 0.66 / 0.20 mV RMS (1C, 2C charge, 1C discharge), end at most 0.26 % early, end
    T within 0.02 K; Mohtat2020 0.02-0.06 mV, 0.00 %, 0.00 K. The hard case is Chen2020
    at 2C charge: the particle grid sets its RMS (the onset of the step), the electrolyte
    grid its end of charge; the previous default, 40 and 40,20,40, missed the end of
    charge (-1.12 %) and sat at the RMS target itself (1.97 mV)."""
    ref, _ = lab.ref(cell, protocol)
    c = compare(lab.run(cell, "pybamm-spme", protocol), ref, protocol, lab.cell(cell))
    _record(record_property, f"{cell} {protocol} pybamm-spme default grid", c)
    assert c["why"] == c["why_ref"]
    assert c["rms_mv"] < V_RMS_MV
    assert abs(c["end_rel"]) < END_REL
    assert abs(c["end_dT_k"]) < END_DT_K


def test_grid_convergence(lab, record_property):
    """What is left at the default grid (80 / 80,40,80, third below) is battery-sim's
    discretisation error: refining both grids towards the reference's mesh brings the hard
    case (Chen2020, 2C charge) monotonically onto PyBaMM, from the previous default (40 /
    40,20,40, which missed the end-of-charge target) through the default to FINE. The end
    of charge follows the voltage offset near 4.2 V (the voltage climbs 0.42 mV/s there, so
    1.5 mV is 3.6 s), which is set mostly by the electrolyte grid; the RMS mostly by the
    particle grid (the onset of the step)."""
    ref, _ = lab.ref("chen2020", "charge_2C")
    grids = [(40, "40,20,40"), (80, "40,20,40"), (80, "80,40,80"), (160, "80,40,80"), FINE]
    rows = []
    for g in grids:
        c = compare(lab.run("chen2020", "pybamm-spme", "charge_2C", g), ref, "charge_2C",
                    lab.cell("chen2020"))
        rows.append(c)
        _record(record_property, f"chen2020 charge_2C r{g[0]}/x{g[1]}", c)
    default = compare(lab.run("chen2020", "pybamm-spme", "charge_2C"), ref, "charge_2C",
                      lab.cell("chen2020"))
    # the form's default grid is the third of the list: the same run, to the last digit
    assert (default["rms_mv"], default["end_s"]) == (rows[2]["rms_mv"], rows[2]["end_s"])
    rms = [c["rms_mv"] for c in rows]
    end = [abs(c["end_rel"]) for c in rows]
    assert all(a > b for a, b in zip(rms, rms[1:])), rms
    assert all(a > b for a, b in zip(end, end[1:])), end
    assert rms[-1] < 0.5 and end[-1] < 0.001


# ---------------------------------------------------------------------------------------
# Why the form matters: the paper's SPMeT on the same file.
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell", CELLS)
def test_paper_form_is_measurably_worse(lab, cell, record_property):
    """The paper's form differs from PyBaMM's SPMe in four terms (model/src/forms.rs): the
    electrolyte's potential between the collectors rather than between the electrodes'
    averages, the transport properties at the regions' current concentrations, one asinh
    at the electrode's mean concentration instead of the electrode average of the local
    ones, and |I (V - U(bulk))| as the heat instead of PyBaMM's irreversible + reversible
    heat at the particle surfaces. On the same file at 1C charge that costs (measured)
    21 mV RMS and +8.6 K on Chen2020 and 2.3 mV and +0.7 K on Mohtat2020 (whose charge
    cools by its entropic term, which the paper's heat has not), against 0.02-0.14 mV and
    0.00 K for the pybamm-spme form: the bounds below are a third of those gaps."""
    ref, _ = lab.ref(cell, "charge_1C")
    path = lab.cell(cell)
    paper = compare(lab.run(cell, "paper", "charge_1C"), ref, "charge_1C", path)
    spme = compare(lab.run(cell, "pybamm-spme", "charge_1C"), ref, "charge_1C", path)
    _record(record_property, f"{cell} charge_1C paper form", paper)
    assert paper["rms_mv"] > 5 * spme["rms_mv"]
    assert paper["rms_mv"] > {"chen2020": 7.0, "mohtat2020": 0.8}[cell]
    assert abs(paper["end_dT_k"]) > {"chen2020": 3.0, "mohtat2020": 0.2}[cell]


# ---------------------------------------------------------------------------------------
# PyBaMM's DFN: how far the SPMe itself is from it (a model-form gap, not an error).
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell", CELLS)
def test_against_dfn_2c_charge(lab, cell, record_property):
    """The DFN (PyBaMM, 80 points per domain) at 2C charge, the protocol where the two
    models part most. battery-sim's pybamm-spme form must sit where PyBaMM's SPMe sits:
    its distance from the DFN within 1 mV (RMS) of the SPMe's own. On Mohtat2020 the SPMe
    is within 1 mV of the DFN, so there battery-sim is too (bound 2 mV); on Chen2020 the
    SPMe's uniform reaction distribution fails in the strongly polarised electrolyte and
    the SPMe reaches 4.2 V ~90 s before the DFN (~59 mV RMS): a few-mV DFN target is not
    met on that cell by either SPMe, and no bound is asserted beyond the consistency."""
    dfn, info = lab.ref(cell, "charge_2C", model="dfn")
    spme, _ = lab.ref(cell, "charge_2C")
    path = lab.cell(cell)
    ours = compare(lab.run(cell, "pybamm-spme", "charge_2C", FINE), dfn, "charge_2C", path)
    theirs = compare(spme, dfn, "charge_2C", path)
    _record(record_property, f"{cell} charge_2C PyBaMM SPMe vs PyBaMM DFN", theirs)
    _record(record_property, f"{cell} charge_2C battery-sim vs PyBaMM DFN", ours)
    record_property("figure", f"{cell} DFN n{info['points']}: {info['states']} states, "
                              f"{info['wall_s']} s wall")
    assert abs(ours["rms_mv"] - theirs["rms_mv"]) < 1.0
    assert abs(ours["end_rel"] - theirs["end_rel"]) < 0.005
    if cell == "mohtat2020":
        assert ours["rms_mv"] < 2.0


def test_wall_times(lab, record_property):
    """Not a check: the session's wall times of every solve and run, for the doc."""
    for what, s in sorted(lab.walls.items()):
        record_property("figure", f"wall {s:6.1f} s  {what}")
    assert np.isfinite(sum(lab.walls.values()))
