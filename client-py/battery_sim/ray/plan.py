"""The study's trials as `ddpg-agent trial` flags, over an optional grid of `TrainConfig` fields."""

from __future__ import annotations

import itertools
import tomllib

#: The observation modes the paper compares (the report needs both).
PAPER_OBS = ("reduced", "full")
#: The study's scenarios (`ddpg-agent experiment --scenarios`).
SCENARIOS = ("plating", "ambient")
#: TrainConfig fields each trial sets itself (its flags override a config file).
PER_TRIAL = ("obs", "seed", "cell")


def toml_value(text: str) -> str:
    """`text` as a TOML value: as written when it is one (1e-4, true, [20, 20]), else a string."""
    try:
        tomllib.loads(f"v = {text}")
        return text
    except tomllib.TOMLDecodeError:
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def parse_grid(items: list) -> list:
    """`FIELD=V1,V2 ...` (dotted fields: `learner.actor_lr=1e-4,3e-4`) as a list of points,
    each a list of (field, TOML value); one empty point without a grid."""
    axes = []
    for item in items:
        field, sep, values = item.partition("=")
        if not sep or not field.strip() or not values.strip():
            raise ValueError(f"--grid expects FIELD=V1,V2,..., got {item!r}")
        axes.append([(field.strip(), toml_value(v.strip())) for v in values.split(",")])
    return [list(point) for point in itertools.product(*axes)]


def point_name(point: list) -> str:
    """The study subdirectory of one grid point ('' without a grid)."""
    return "+".join(f"{field}={value.strip(chr(34))}" for field, value in point)


def trials(
    obs: list,
    seeds: int,
    scenarios: list,
    scenario_seeds: int,
    episodes: int | None,
    aged_episodes: int | None,
    grid: list,
) -> list:
    """Every trial: per grid point, the paper's trials (seed-major, so concurrent trials mix
    the observation modes, as `ddpg-agent experiment` orders them), then the scenarios'."""
    common = [] if episodes is None else ["--episodes", str(episodes)]
    points = parse_grid(grid)
    for field, _ in points[0]:
        if field in PER_TRIAL:
            raise ValueError(f"--grid {field}: the study sets {', '.join(PER_TRIAL)} per trial")
        if field == "episodes" and episodes is not None:
            raise ValueError("--grid episodes and --episodes: give one (the flag would win)")
    out = []
    for point in points:
        toml = "".join(f"{field} = {value}\n" for field, value in point)
        base = {"subdir": point_name(point), "config_toml": toml, "point": point_name(point)}
        for seed, mode in itertools.product(range(seeds), obs):
            aged = [] if aged_episodes is None else ["--aged-episodes", str(aged_episodes)]
            out.append({**base, "args": ["--obs", mode, "--seed", str(seed), *common, *aged]})
        for scenario, seed in itertools.product(scenarios, range(scenario_seeds)):
            out.append({**base, "args": ["--scenario", scenario, "--seed", str(seed), *common]})
    return out
