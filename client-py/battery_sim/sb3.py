"""A Stable-Baselines3 `VecEnv` over one pack: N cells stepped in one request.

    pip install "./client-py[examples]"      # stable-baselines3 (and torch)

SB3's own vectorisation runs one process per environment; here the N environments are the
cells of one server-side pack, stepped in lock-step over one stream, so a step of N cells
costs one round trip. Observations are scaled as the authors' code (and the Rust agent)
does (`battery_sim.scaling`); actions are in [-1, 1], as SB3 recommends, and mapped onto
the pack's current range.
Finished cells reset on the server (auto-reset); their last observation is in
`infos[i]["terminal_observation"]`, and `infos[i]["TimeLimit.truncated"]` says whether the
episode hit the step cap rather than the SOC target.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from battery_sim.client import PlantClient
from battery_sim.envs import AUTHORS_OCV_V, AUTHORS_TEMP_K, env_pack_options, unit_info
from battery_sim.scaling import authors_scaling


class PackVecEnv(VecEnv):
    """`num_envs` cells of one pack as an SB3 vectorised environment; `tls_ca`, `token` and
    `token_file` reach its `PlantClient` as in `battery_sim.envs`."""

    def __init__(
        self,
        num_envs: int,
        address: str = "127.0.0.1:50051",
        observation: str = "reduced",
        control_step_s: float = 60.0,
        random_ocv_v: tuple = AUTHORS_OCV_V,
        random_temp_k: tuple = AUTHORS_TEMP_K,
        seed: int = 0,
        *,
        tls_ca: Optional[str] = None,
        token: Optional[str] = None,
        token_file: Optional[str] = None,
        **pack_options: Any,
    ):
        if pack_options.get("cells_per_string"):
            raise ValueError("PackVecEnv steps independent cells; VectorChargingEnv takes strings")
        self._client = PlantClient(
            address, tls_ca=tls_ca, token=token, token_file=token_file, delete_packs_on_close=True
        )
        self._pack_opts = env_pack_options(observation, control_step_s, random_ocv_v, random_temp_k, pack_options)
        self._pack_opts["auto_reset"] = True
        self._seed = seed
        self._cells = num_envs
        self._open()
        info = self._pack.info
        self._scaled = authors_scaling(observation, info)
        self._limits_a = (info.min_current_a, info.max_current_a)
        observation_space = self._scaled.space
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.render_mode = None  # SB3 asks the environments for it; cells do not render
        super().__init__(num_envs, observation_space, action_space)
        self._actions: Optional[np.ndarray] = None

    def _open(self) -> None:
        self._pack = self._client.create_pack(self._cells, **{**self._pack_opts, "seed": self._seed})
        self._stream = self._pack.stream()

    def current_a(self, actions: np.ndarray) -> np.ndarray:
        """The charging current, A, for actions in [-1, 1] (clipped to it)."""
        lo, hi = self._limits_a
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs), -1.0, 1.0)
        return lo + (a + 1.0) * 0.5 * (hi - lo)

    @property
    def pack(self):
        """The server-side pack behind this environment."""
        return self._pack

    def reset(self) -> np.ndarray:
        # SB3 calls seed() before reset() to ask for a new draw; the pack is re-created
        # with that seed so the same seed gives the same initial conditions.
        seeds = [s for s in self._seeds if s is not None]
        if seeds:
            self._seed = seeds[0]
            self._stream.close()
            self._pack.delete()
            self._open()
            obs = self._pack.initial_observations
        else:
            obs, _ = self._pack.reset()
        self._reset_seeds()
        return self._scaled(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        r = self._stream.send(self.current_a(self._actions))
        infos = [unit_info(r.measurements, self._pack, i) for i in range(self.num_envs)]
        dones = np.logical_or(r.terminated, r.truncated)
        for k, cell in enumerate(r.reset_cells):
            infos[cell]["terminal_observation"] = self._scaled(r.final_observations[k])
            infos[cell]["TimeLimit.truncated"] = bool(r.truncated[cell] and not r.terminated[cell])
        for cell, reason in dict(r.faults).items():
            infos[cell]["fault"] = reason
        return self._scaled(r.observations), np.asarray(r.rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        # Ends the stream, deletes the pack and closes the connection, each wait bounded;
        # idempotent.
        self._client.close()

    # SB3 asks these of the environments behind a VecEnv; the cells have no attributes or
    # methods of their own, and no wrappers.
    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [getattr(self, method_name)(*args, **kwargs)] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)
