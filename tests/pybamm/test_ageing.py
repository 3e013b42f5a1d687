"""battery-sim's side reactions against PyBaMM 26.10's on OKane2022 (issue 27), short:
10 cycles at 25 °C and 1C (ageing.py runs the full 100, docs/ageing.md has its table).

Run with `bash scripts/pybamm-check.sh`. Tolerances: the issue's, on the two signals that
build up smoothly (lithium lost to SEI within 10 %, to plating within 20 %) and on the first
cycle's capacity (0.5 %: the two SPMe implementations agree to 0.3 % at the end of a 1C
charge, docs/fidelity.md). The capacity lost since cycle 1 is a difference of two
discharges of 4.9 A h; over 10 cycles it is 7 mAh and its bound is 1 mAh absolute, the
resolution of a discharge's end at PyBaMM's cut-off and battery-sim's 10 s steps.
"""

from __future__ import annotations

import os

import pytest

CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

try:
    import pybamm  # noqa: F401
    import bpx  # noqa: F401
except ImportError as e:
    if CI:
        raise
    pytest.skip(f"PyBaMM or bpx is not installed ({e}); run scripts/pybamm-check.sh",
                allow_module_level=True)

import ageing  # noqa: E402


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    return ageing.run(tmp_path_factory.mktemp("ageing"), 10, "reaction-limited",
                      "partially-reversible", 298.15, 1.0)


def test_ageing_agrees_with_pybamm_over_ten_cycles(short_run, record_property):
    r = short_run
    record_property("figure", "OKane2022 10 cycles CC-CV 1C, 25 °C: " +
                    ageing.describe(r).replace("\n", ";"))
    assert r["cycles"] == 10
    assert abs(r["first_capacity_ah"][2]) < 0.005
    assert abs(r["lli_sei_ah"][2]) < 0.10
    assert abs(r["lli_plating_ah"][2]) < 0.20
    ours, theirs, _ = r["capacity_lost_ah"]
    assert theirs > 0.003, "PyBaMM's cell barely aged: the test would not see a difference"
    assert abs(ours - theirs) < 1e-3
