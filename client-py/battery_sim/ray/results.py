"""What the driver makes of the gathered run directories: trials.csv, timing.json, the report."""

from __future__ import annotations

import csv
import json
import pathlib
import tomllib

from battery_sim.ray.plan import SCENARIOS

#: trials.csv's columns, one row per run directory (a paper trial has a fresh and an aged run).
COLUMNS = (
    "grid_point",
    "trial",
    "run",
    "obs",
    "seed",
    "cell",
    "scenario",
    "node",
    "reached_target",
    "charge_time_min",
    "governor_charge_time_min",
    "test_return",
    "max_voltage_violation_v",
    "max_temp_violation_k",
    "max_plating_violation_v",
    "run_wall_s",
    "trial_wall_s",
)


def _json(path: pathlib.Path):
    # Rust writes NaN as null.
    return json.loads(path.read_text())


def run_row(study: pathlib.Path, point: str, metrics: dict, run: str) -> dict:
    """One row of trials.csv from a run directory and its trial's reported metrics."""
    d = study / run
    cfg = tomllib.loads((d / "config.toml").read_text())
    summary = _json(d / "summary.json")
    validation = _json(d / "validation.json")
    governor = next(b for b in _json(d / "baselines.json") if b["name"].startswith("governor"))
    last_soc = validation["trajectory"][-1][4]
    prefix = run.split("-", 1)[0]
    scenario = prefix if prefix in SCENARIOS else ""

    def minutes(s):
        return "" if s is None else f"{s / 60.0:.1f}"

    return {
        "grid_point": point,
        "trial": metrics["trial"],
        "run": run,
        "obs": cfg["obs"],
        "seed": cfg["seed"],
        "cell": cfg["cell"],
        "scenario": scenario,
        "node": metrics["node"],
        # The plant ends an episode at the SOC target; the step cap or a fault ends it short.
        "reached_target": last_soc >= 0.8 - 1e-9,
        "charge_time_min": minutes(summary["charge_time_s"]),
        "governor_charge_time_min": minutes(governor["charge_time_s"]),
        "test_return": f"{summary['test_return']:.2f}",
        "max_voltage_violation_v": summary["max_voltage_violation_v"],
        "max_temp_violation_k": summary["max_temp_violation_k"],
        "max_plating_violation_v": summary["max_plating_violation_v"],
        "run_wall_s": f"{summary['wall_s']:.1f}",
        "trial_wall_s": f"{metrics['wall_s']:.1f}",
    }


def write_trials_csv(path: pathlib.Path, rows: list) -> None:
    """Writes trials.csv."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)


def write_timing(study: pathlib.Path, reported: list, started_unix_s: float, total_s: float, jobs: int, nodes: int):
    """timing.json in the format `ddpg-agent report` reads (`Timing` in agent/src/study/runs.rs)."""
    paper = [m["finished_unix_s"] - started_unix_s for m in reported if m["args"][0] != "--scenario"]
    # As `ddpg-agent experiment` has it: until the last paper trial, when scenarios follow.
    scenarios = any(m["args"][0] == "--scenario" for m in reported)
    timing = {
        "commit": reported[0]["commit"] if reported else "unknown",
        "total_s": total_s,
        "paper_s": max(paper) if paper and scenarios else None,
        "jobs": jobs,
        "cluster_nodes": nodes,
        "trials": sorted([m["trial"], m["wall_s"]] for m in reported),
    }
    (study / "timing.json").write_text(json.dumps(timing, indent=2))
