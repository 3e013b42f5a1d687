"""One place that makes, solves and runs everything the cross-check needs, each thing once.

Used by test_agreement.py (one Lab per pytest session) and fidelity.py. BPX files, PyBaMM
solutions and battery-sim trajectories are memoised in memory and written under `root`.
With $BATTERY_SIM_PYBAMM_REFS set to a directory, PyBaMM's solutions are also kept there
and reused by later sessions while the PyBaMM version and the BPX file's bytes are
unchanged (reference.run checks both); without it every session solves afresh.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import make_bpx
import reference
from agreement import simulate

# PyBaMM's reference meshes (docs/fidelity.md, "Meshes"): its SPMe on 160 points per domain
# is 0.01-0.04 mV RMS from 320 on Chen2020; its DFN on 80 is 0.3-0.9 mV RMS from 40 and
# takes seconds (160 would take minutes on a small machine).
SPME_POINTS = 160
DFN_POINTS = 80


class Lab:
    def __init__(self, root: Path):
        self.root = Path(root)
        keep = os.environ.get("BATTERY_SIM_PYBAMM_REFS")
        self.ref_dir = Path(keep) if keep else self.root / "pybamm"
        self.reuse = bool(keep)
        self._cells: dict[str, tuple[Path, list[str]]] = {}
        self._refs: dict[tuple, tuple[dict, dict]] = {}
        self._runs: dict[tuple, dict] = {}
        self.walls: dict[str, float] = {}  # what took how long, s

    def cell(self, name: str) -> Path:
        """The BPX file of make_bpx.CELLS[name], written and validated once."""
        if name not in self._cells:
            start = time.perf_counter()
            self._cells[name] = make_bpx.export(make_bpx.CELLS[name], self.root / "cells")
            self.walls[f"bpx {name}"] = time.perf_counter() - start
        return self._cells[name][0]

    def notes(self, name: str) -> list[str]:
        self.cell(name)
        return self._cells[name][1]

    def ref(self, name: str, protocol: str, model: str = "spme",
            points: int | None = None) -> tuple[dict, dict]:
        """PyBaMM's solution (columns, information) of the protocol on the cell."""
        points = points or (SPME_POINTS if model == "spme" else DFN_POINTS)
        key = (name, model, protocol, points)
        if key not in self._refs:
            start = time.perf_counter()
            self._refs[key] = reference.run(self.cell(name), self.ref_dir / name, model,
                                            protocol, points, reuse=self.reuse)
            self.walls[f"pybamm {name} {model} {protocol} n{points}"] = time.perf_counter() - start
        return self._refs[key]

    def run(self, name: str, form: str, protocol: str,
            grid: tuple[int, str] | None = None) -> dict:
        """battery-sim's trajectory (grid None: the form's default grid)."""
        key = (name, form, protocol, grid)
        if key not in self._runs:
            tag = "default" if grid is None else f"r{grid[0]}_x{grid[1].replace(',', '-')}"
            out = self.root / "battery-sim" / name / f"{form}_{protocol}_{tag}.csv"
            out.parent.mkdir(parents=True, exist_ok=True)
            start = time.perf_counter()
            self._runs[key] = simulate(self.cell(name), form, protocol, out, grid)
            self.walls[f"battery-sim {name} {form} {protocol} {tag}"] = time.perf_counter() - start
        return self._runs[key]
