"""`python -m battery_sim.ray study ...`: the study's trials on a Ray cluster (see docs/cluster.md)."""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import time
import uuid

import ray
from ray import tune
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

import battery_sim
from battery_sim.ray import nodes, plan, results


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m battery_sim.ray", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    st = sub.add_parser(
        "study",
        help="the paper's study, its scenarios or a grid of TrainConfig fields as Ray Tune trials",
        description="Runs `ddpg-agent trial` for every trial as a Ray Tune trial, each against the "
        "`battery-sim serve` of its node, and gathers the run directories, trials.csv, timing.json "
        "and the report into --out on this machine.",
    )
    st.add_argument("--address", required=True, help="Ray cluster to join: HEAD_IP:PORT, or auto")
    st.add_argument("--seeds", type=int, required=True, help="seeds per observation mode (0..K-1)")
    st.add_argument("--episodes", type=int, help="episodes on the fresh cell (default: the agent's, 3000)")
    st.add_argument("--aged-episodes", type=int, help="episodes of each adaptation run (default: half)")
    st.add_argument("--obs", nargs="+", choices=plan.PAPER_OBS, default=list(plan.PAPER_OBS),
                    help="observation modes of the paper's trials (the report needs both)")
    st.add_argument("--scenarios", nargs="*", choices=plan.SCENARIOS, default=[],
                    help="scenarios to add, a reduced-state run per seed each")
    st.add_argument("--scenario-seeds", type=int, help="seeds per scenario (default: --seeds)")
    st.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2",
                    help="a TrainConfig field over values (dotted: learner.actor_lr=1e-4,3e-4); "
                    "repeat for a product; each point gets its own study subdirectory")
    st.add_argument("--cpus-per-trial", type=float, default=1.0,
                    help="Ray CPUs a trial takes (the agent is one thread; its server shares the node)")
    st.add_argument("--bin-dir", default=os.environ.get("BATTERY_SIM_BIN_DIR"),
                    help="directory with battery-sim and ddpg-agent on every node "
                    "(default: $BATTERY_SIM_BIN_DIR, else PATH)")
    st.add_argument("--socket-dir", help="where each node's server puts its Unix socket (default: /tmp)")
    st.add_argument("--out", required=True, type=pathlib.Path, help="study directory on this machine")
    return ap


def _nodes(n: int) -> str:
    return f"{n} node" if n == 1 else f"{n} nodes"


def study(args, specs: list) -> int:
    """Runs the trials `specs` on the cluster; returns the exit code (1 when a trial failed)."""
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    # A relative --bin-dir means the same place below this directory on every node.
    bin_dir = os.path.abspath(args.bin_dir) if args.bin_dir else None
    run_id = uuid.uuid4().hex[:8]
    ray.init(address=args.address, namespace=nodes.NAMESPACE, logging_level="WARNING",
             runtime_env={"py_modules": [str(pathlib.Path(battery_sim.__file__).parent)]})
    alive = [n for n in ray.nodes() if n["Alive"]]
    cpus = sum(n["Resources"].get("CPU", 0.0) for n in alive)
    jobs = max(1, min(len(specs), int(cpus // args.cpus_per_trial)))
    print(f"{len(specs)} trials on {_nodes(len(alive))} ({cpus:g} CPUs, {jobs} at a time)", file=sys.stderr)
    collector = nodes.Collector.options(
        name=f"collector-{run_id}",
        namespace=nodes.NAMESPACE,
        scheduling_strategy=NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False),
    ).remote(str(out))
    servers = []
    started_unix_s, started = time.time(), time.monotonic()
    try:
        servers = nodes.start_servers(run_id, alive, bin_dir, args.socket_dir)
        launch = {"run_id": run_id, "bin_dir": bin_dir, "collector": f"collector-{run_id}"}
        tuner = tune.Tuner(
            tune.with_resources(nodes.run_trial, {"cpu": args.cpus_per_trial}),
            param_space={"trial": tune.grid_search(specs), "launch": launch},
            run_config=tune.RunConfig(name=f"tune-{run_id}", storage_path=str(out / "tune"), verbose=0),
        )
        grid = tuner.fit()
    finally:
        nodes.stop_servers(servers)
        ray.kill(collector)
    total_s = time.monotonic() - started
    failed = [r.error for r in grid if r.error is not None]
    reported = [{**r.metrics, "args": r.config["trial"]["args"], "point": r.config["trial"]["point"]}
                for r in grid if r.error is None]
    rows = [results.run_row(out / m["point"], m["point"], m, run) for m in reported for run in m["runs"].split(",")]
    rows.sort(key=lambda r: (r["grid_point"], r["run"]))
    results.write_trials_csv(out / "trials.csv", rows)
    for point in sorted({s["point"] for s in specs}):
        mine = [m for m in reported if m["point"] == point]
        results.write_timing(out / point, mine, started_unix_s, total_s, jobs, len(alive))
        if set(plan.PAPER_OBS) <= set(args.obs) and not failed:
            agent = nodes.binary("ddpg-agent", bin_dir)
            subprocess.run([agent, "report", str(out / point)], check=True)
    used = sorted({r["node"] for r in rows})
    print(f"{len(reported)} of {len(specs)} trials done on {_nodes(len(used))} in {total_s:.0f} s; "
          f"{out / 'trials.csv'}", file=sys.stderr)
    for e in failed:
        print(f"trial failed: {e}", file=sys.stderr)
    if not set(plan.PAPER_OBS) <= set(args.obs):
        print("no report: it compares both observation modes (--obs reduced full)", file=sys.stderr)
    return 1 if failed else 0


def main(argv=None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    for flag in ("seeds", "episodes", "aged_episodes", "scenario_seeds"):
        value = getattr(args, flag)
        if value is not None and value < (0 if flag == "scenario_seeds" else 1):
            ap.error(f"--{flag.replace('_', '-')} must be positive, got {value}")
    if not args.cpus_per_trial > 0:
        ap.error(f"--cpus-per-trial must be positive, got {args.cpus_per_trial}")
    try:
        specs = plan.trials(args.obs, args.seeds, args.scenarios,
                            args.seeds if args.scenario_seeds is None else args.scenario_seeds,
                            args.episodes, args.aged_episodes, args.grid)
    except ValueError as e:
        ap.error(str(e))
    return study(args, specs)


if __name__ == "__main__":
    sys.exit(main())
