"""Train TD3 (Stable-Baselines3) on the vectorised environment; optional dependency.

    pip install "./client-py[examples]"
    battery-sim serve &   python client-py/examples/train_td3.py --timesteps 100000

The observation is scaled as the authors' code does, and the action space is normalised
to [-1, 1] (as SB3 recommends) and mapped back onto the pack's current range.
"""

import argparse

import gymnasium as gym
import numpy as np

from battery_sim import ChargingEnv


class Scaled(gym.Wrapper):
    """[SOC - 0.5, (T - 308) / 22] observations and [-1, 1] actions."""

    def __init__(self, env):
        super().__init__(env)
        self.lo, self.hi = float(env.action_space.low[0]), float(env.action_space.high[0])
        self.observation_space = gym.spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _obs(self, obs):
        return np.array([obs[0] - 0.5, (obs[1] - 308.0) / 22.0], dtype=np.float32)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return self._obs(obs), info

    def step(self, action):
        current = self.lo + (float(np.clip(action[0], -1, 1)) + 1) * 0.5 * (self.hi - self.lo)
        obs, r, term, trunc, info = self.env.step(np.array([current], dtype=np.float32))
        return self._obs(obs), r, term, trunc, info


def main():
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    ap = argparse.ArgumentParser()
    ap.add_argument("--address", default="127.0.0.1:50051")
    ap.add_argument("--timesteps", type=int, default=100_000)
    args = ap.parse_args()
    env = Scaled(ChargingEnv(args.address))
    model = TD3("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)), verbose=1, seed=0)
    model.learn(total_timesteps=args.timesteps)
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        total, done = total + r, term or trunc
    print(f"deterministic episode: return {total:.2f}, charged in {info['episode_time_s'] / 60:.1f} min")


if __name__ == "__main__":
    main()
