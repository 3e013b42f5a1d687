"""The Stable-Baselines3 VecEnv over one pack. Needs the `examples` extra (SB3 and torch);
run with `pip install "./client-py[examples]" && pytest client-py/tests/test_sb3.py`."""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecCheckNan  # noqa: E402

from battery_sim.sb3 import PackVecEnv  # noqa: E402


def test_cells_step_as_one_vec_env_with_sb3_terminal_observations(server):
    env = VecCheckNan(PackVecEnv(4, server, max_steps=8), raise_exception=True)
    obs = env.reset()
    start = obs.copy()
    assert obs.shape == (4, 2) and obs.dtype == np.float32
    # Scaled as the authors do: SOC - 0.5 and (T - 308) / 22 for SOC 0.2-0.4, T 298-305 K.
    assert np.all(np.abs(obs) < 0.5)
    finished = {}
    for _ in range(8):
        obs, rewards, dones, infos = env.step(np.full((4, 1), 0.5, dtype=np.float32))
        assert rewards.shape == (4,) and dones.shape == (4,)
        for i in np.flatnonzero(dones):
            finished[i] = infos[i]
    # Half the current range never reaches SOC 0.8 in 8 minutes: every cell hits the cap.
    assert sorted(finished) == [0, 1, 2, 3]
    for i, info in finished.items():
        assert info["TimeLimit.truncated"] is True
        # The last observation before the reset: charged for 8 minutes from the start.
        assert info["terminal_observation"].shape == (2,)
        assert info["terminal_observation"][0] > start[i][0] + 0.05
    env.close()


def test_seeding_gives_the_same_initial_draws(server):
    env = PackVecEnv(3, server)
    env.seed(7)
    first = env.reset()
    env.seed(7)
    again = env.reset()
    env.seed(8)
    other = env.reset()
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    env.close()


def test_actions_map_onto_the_current_range(server):
    env = PackVecEnv(3, server)
    lo, hi = env.pack.info.min_current_a, env.pack.info.max_current_a
    np.testing.assert_allclose(env.current_a(np.array([-1.0, 0.0, 2.0])), [lo, (lo + hi) / 2, hi])
    env.close()


def test_td3_learns_over_it_without_error(server):
    env = PackVecEnv(4, server)
    model = sb3.TD3("MlpPolicy", env, learning_starts=16, batch_size=16, policy_kwargs={"net_arch": [8]}, seed=0)
    model.learn(total_timesteps=64)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (4, 1) and np.all(np.abs(action) <= 1)
    env.close()


def test_the_lifetime_reward_reaches_sb3_through_the_vec_env(server):
    # Cells that age, cycled by the plant between episodes, the lithium each step loses for
    # good (SEI and dead lithium; plated lithium may strip back) priced in the reward: SB3's
    # infos carry the age columns and the rewards the price.
    lifetime = dict(degradation={"sei": "reaction-limited", "plating": "partially-reversible",
                                 "acceleration": 100.0, "on_reset": "cycle"})
    rewards = {}
    for weight in (0.0, -1e3):
        env = PackVecEnv(2, server, seed=1, lithium_loss_weight_per_ah=weight, **lifetime)
        env.reset()
        _, _, _, first = env.step(np.ones((2, 1)))
        _, reward, _, info = env.step(np.ones((2, 1)))
        assert info[0]["lithium_lost_step_ah"] > 0 and "capacity_ah" in info[0]
        # The second step's loss for good: the growth of the running totals over it.
        totals = [i[0]["sei_lithium_ah"] + i[0]["dead_lithium_ah"] for i in (first, info)]
        for_good_ah = totals[1] - totals[0]
        assert 0 < for_good_ah < info[0]["lithium_lost_step_ah"]
        rewards[weight] = (reward, for_good_ah)
        env.close()
    (plain, _), (priced, lost_ah) = rewards[0.0], rewards[-1e3]
    assert priced[0] == pytest.approx(plain[0] - 1e3 * lost_ah, rel=1e-6)  # SB3 rewards are float32
