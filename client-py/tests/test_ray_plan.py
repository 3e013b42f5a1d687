"""The launcher's plan of trials: flags per trial and the grid of TrainConfig fields (no Ray needed)."""

import pytest

from battery_sim.ray import plan


def test_the_paper_trials_mix_both_modes_per_seed_then_the_scenarios_follow():
    specs = plan.trials(["reduced", "full"], 2, ["plating"], 1, 30, 15, [])
    assert [s["args"] for s in specs] == [
        ["--obs", "reduced", "--seed", "0", "--episodes", "30", "--aged-episodes", "15"],
        ["--obs", "full", "--seed", "0", "--episodes", "30", "--aged-episodes", "15"],
        ["--obs", "reduced", "--seed", "1", "--episodes", "30", "--aged-episodes", "15"],
        ["--obs", "full", "--seed", "1", "--episodes", "30", "--aged-episodes", "15"],
        ["--scenario", "plating", "--seed", "0", "--episodes", "30"],
    ]
    assert all(s["subdir"] == "" and s["config_toml"] == "" for s in specs)


def test_a_grid_is_the_product_of_its_fields_each_point_its_own_subdirectory():
    specs = plan.trials(["reduced"], 1, [], 0, None, None, ["learner.actor_lr=1e-4,3e-4", "noise.kind=ou,gaussian"])
    assert [s["subdir"] for s in specs] == [
        "learner.actor_lr=1e-4+noise.kind=ou", "learner.actor_lr=1e-4+noise.kind=gaussian",
        "learner.actor_lr=3e-4+noise.kind=ou", "learner.actor_lr=3e-4+noise.kind=gaussian",
    ]
    # Numbers stay TOML numbers, words become strings; dotted keys reach nested tables.
    assert specs[0]["config_toml"] == 'learner.actor_lr = 1e-4\nnoise.kind = "ou"\n'


@pytest.mark.parametrize("bad", ["episodes", "=1,2", "episodes="])
def test_a_malformed_grid_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="FIELD=V1,V2"):
        plan.parse_grid([bad])


@pytest.mark.parametrize(
    "grid, episodes, message",
    [
        (["seed=1,2"], None, "the study sets obs, seed, cell per trial"),
        (["obs=full"], None, "the study sets obs, seed, cell per trial"),
        (["episodes=10,20"], 30, "--grid episodes and --episodes: give one"),
    ],
)
def test_a_grid_over_what_the_flags_set_is_refused_not_overridden(grid, episodes, message):
    with pytest.raises(ValueError, match=message):
        plan.trials(["reduced"], 1, [], 0, episodes, None, grid)
    if episodes is not None:  # without the flag the grid decides
        assert plan.trials(["reduced"], 1, [], 0, None, None, grid)[0]["config_toml"] == "episodes = 10\n"
