"""Prints every figure the cross-check measured, after pytest's own summary.

Each test of test_agreement.py records its figures with `record_property("figure", text)`;
they are printed here in the order the tests ran, whether the test passed or not, so a CI
log carries the whole table (docs/fidelity.md has the same measurements, and more).

Under CI=true a missing PyBaMM, bpx or battery-sim binary fails the run (test_agreement.py
raises at import, or its `lab` fixture fails); elsewhere the suite is skipped instead.
"""

import time

_START = time.perf_counter()


def pytest_configure(config):
    # bpx 1.1.1 uses pyparsing names that pyparsing 3.3 deprecates: not ours to fix.
    config.addinivalue_line("filterwarnings", "ignore:.*deprecated - use:DeprecationWarning")


def _outcome(report) -> str:
    return "xfailed" if hasattr(report, "wasxfail") and report.skipped else report.outcome


def pytest_terminal_summary(terminalreporter):
    reports = [r for key in ("passed", "failed", "xfailed", "xpassed", "error")
               for r in terminalreporter.stats.get(key, []) if r.when == "call"]
    reports.sort(key=lambda r: r.start)
    lines = [f"{_outcome(r):>7}  {text}" for r in reports
             for name, text in r.user_properties if name == "figure"]
    if lines:
        terminalreporter.section("battery-sim against PyBaMM: every figure")
        for line in lines:
            terminalreporter.write_line(line)
        terminalreporter.write_line(f"wall time of the session: {time.perf_counter() - _START:.0f} s")
