"""The authors' observation scaling, x -> (x - offset) / scale per quantity, as the Rust
agent applies it: `SOC - 0.5`, `(V - 3.5) / 1.2`, `(T - 308) / 22`, an observed ambient
like T, an observed capacity as `(C - C_1C) / (0.1 C_1C)` (0 at the 1C charge, -1 at
10 % below it); `full` observations are left unscaled (the Rust agent's scaling of the full states,
`c / c_max - 0.5` and `c_e / c_e0 - 1`, needs the model's layout, which PackInfo does not
carry).

This is the one place the client scales observations for a learner: `authors_scaling`
gives a pack's `ObservationScaling`, which `battery_sim.sb3.PackVecEnv` applies to its
observations and `scaled_env` (the RLlib env, `battery_sim.ray.rllib`) wraps around a
`ChargingEnv`.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np

from battery_sim.client import OBSERVATION_MODES

_SOC = (0.5, 1.0)
_VOLTAGE_V = (3.5, 1.2)
_TEMP_K = (308.0, 22.0)
_BY_MODE = {"reduced": [_SOC, _TEMP_K], "outputs": [_SOC, _VOLTAGE_V, _TEMP_K]}
_MODE_NAMES = {value: name for name, value in OBSERVATION_MODES.items()}


class ObservationScaling(NamedTuple):
    """A pack's observation scaling: `scaling(obs)` is `((obs - offset) / scale)` as float32,
    for one observation or rows of them; `offset, scale = scaling` unpacks it."""

    offset: np.ndarray
    scale: np.ndarray

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return ((obs - self.offset) / self.scale).astype(np.float32)

    @property
    def space(self) -> gym.spaces.Box:
        """The space of one scaled observation: float32, unbounded."""
        return gym.spaces.Box(-np.inf, np.inf, shape=self.offset.shape, dtype=np.float32)


def authors_scaling(observation: str, info) -> ObservationScaling:
    """The scaling of a pack's observations in mode `observation`, from its `PackInfo`."""
    if observation == "full":
        return ObservationScaling(np.zeros(info.observation_size), np.ones(info.observation_size))
    pairs = list(_BY_MODE[observation]) + ([_TEMP_K] if info.observe_ambient else [])
    if info.observe_capacity:
        pairs.append((info.one_c_current_a, 0.1 * info.one_c_current_a))
    if len(pairs) != info.observation_size:
        raise ValueError(
            f"the authors' scaling covers one cell's {observation!r} observation, not the pack's "
            f"{info.observation_size} values (a series string's?)"
        )
    return ObservationScaling(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))


def scaled_env(env) -> gym.Env:
    """`env` (a `ChargingEnv`) as a learner sees it: observations scaled as the authors do
    (float32), actions in [-1, 1] over the pack's current range."""
    info = env.pack.info
    scaling = authors_scaling(_MODE_NAMES[info.observation], info)
    env = gym.wrappers.TransformObservation(env, scaling, scaling.space)
    return gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
