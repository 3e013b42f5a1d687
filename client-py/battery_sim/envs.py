"""Gymnasium environments over a battery-sim pack: one cell, or a vector of cells.

Observations are the server's physical values (`reduced` = [soc, temp_k], `outputs` =
[soc, voltage_v, temp_k], `full` = the 61 model states; with `observe_ambient=True` the
cell's ambient temperature, K, is appended); actions are the charging current in amperes,
in the pack's limits. `terminated` (SOC target reached or fault) and `truncated` (step
cap) are passed on as the server says. Every other keyword (`min_plating_overpotential_v`,
`plating_weight_per_v`, `ambient_temp_k_range`, `variation`, ...) goes to
`PlantClient.create_pack`; `info` carries the measurements, `plating_violation_v` and
`ambient_temp_k` included.

With `cells_per_string=S` each environment is a series string of S cells: one action (the
string's current), the reward and the episode of its worst cell, and the observation its
BMS view `[min_soc, mean_soc, max_voltage_v, max_temp_k]` (or with
`string_observation="every_cell"` every cell's observation in turn). `info` then holds
arrays over the string's cells and its `string_voltage_v`.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from battery_sim._proto.battery.v1 import plant_pb2 as pb
from battery_sim.client import PlantClient

# Bounds wide enough for noisy observations; the physical ranges are far inside them.
_TEMP_BOUNDS_K = (150.0, 450.0)
_BOUNDS = {
    "reduced": (np.array([-1.0, _TEMP_BOUNDS_K[0]]), np.array([2.0, _TEMP_BOUNDS_K[1]])),
    "outputs": (np.array([-1.0, 0.0, _TEMP_BOUNDS_K[0]]), np.array([2.0, 6.0, _TEMP_BOUNDS_K[1]])),
}

# The authors' training draws: open-circuit voltage and temperature per episode.
AUTHORS_OCV_V = (3.5, 3.7)
AUTHORS_TEMP_K = (298.0, 305.0)


# A string's BMS view: [min_soc, mean_soc, max_voltage_v, max_temp_k].
_BMS_BOUNDS = (np.array([-1.0, -1.0, 0.0, _TEMP_BOUNDS_K[0]]), np.array([2.0, 2.0, 6.0, _TEMP_BOUNDS_K[1]]))


def _observation_space(observation: str, info) -> gym.spaces.Box:
    size, observe_ambient = info.observation_size, info.observe_ambient
    if observation == "full":
        return gym.spaces.Box(low=-np.inf, high=np.inf, shape=(size,), dtype=np.float64)
    lo, hi = _BOUNDS[observation]
    if info.num_strings:
        if info.topology.string_observation == pb.STRING_OBSERVATION_EVERY_CELL:
            s = info.topology.cells_per_string
            lo, hi = np.tile(lo, s), np.tile(hi, s)
        else:
            lo, hi = _BMS_BOUNDS
    if observe_ambient:
        lo, hi = np.append(lo, _TEMP_BOUNDS_K[0]), np.append(hi, _TEMP_BOUNDS_K[1])
    if info.observe_capacity:
        lo, hi = np.append(lo, 0.0), np.append(hi, np.inf)
    if lo.shape != (size,):
        raise RuntimeError(f"the server's observation size {size} does not fit {observation!r} observations")
    return gym.spaces.Box(low=lo, high=hi, dtype=np.float64)


def env_pack_options(observation, control_step_s, random_ocv_v, random_temp_k, options) -> dict:
    """`PlantClient.create_pack`'s options for an environment's arguments: `options` with the
    observation mode and control step, and the random initial draws unless a fixed start
    (`soc` or `ocv_v`) is given."""
    opts = dict(options)
    opts.setdefault("observation", observation)
    opts.setdefault("control_step_s", control_step_s)
    if "soc" not in opts and "ocv_v" not in opts:
        opts.setdefault("random_ocv_v", random_ocv_v)
        opts.setdefault("random_temp_k", random_temp_k)
    return opts


def unit_info(measurements: dict, pack, u: int) -> dict:
    """Unit `u`'s measurements: a cell's values, or arrays over a string's cells (and its
    terminal voltage). The age columns (`capacity_ah`, `lithium_lost_ah`, ...) come only
    when the cells age: the server leaves them empty otherwise."""
    cells = {name: values for name, values in measurements.items() if name != "string_voltage_v" and len(values)}
    if not pack.info.num_strings:
        return {name: values[u] for name, values in cells.items()}
    s = pack.cells_per_unit
    info = {name: values[u * s : (u + 1) * s] for name, values in cells.items()}
    info["string_voltage_v"] = measurements["string_voltage_v"][u]
    return info


class ChargingEnv(gym.Env):
    """One cell (or one series string, with `cells_per_string`) on the plant server; each
    reset starts a new episode from the pack's initial conditions (by default the authors'
    random draws)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        address: str = "127.0.0.1:50051",
        observation: str = "reduced",
        control_step_s: float = 60.0,
        random_ocv_v: tuple = AUTHORS_OCV_V,
        random_temp_k: tuple = AUTHORS_TEMP_K,
        *,
        tls_ca: Optional[str] = None,
        token: Optional[str] = None,
        token_file: Optional[str] = None,
        **pack_options: Any,
    ):
        self._client = PlantClient(
            address, tls_ca=tls_ca, token=token, token_file=token_file, delete_packs_on_close=True
        )
        self._options = env_pack_options(observation, control_step_s, random_ocv_v, random_temp_k, pack_options)
        self._cells = max(1, self._options.get("cells_per_string", 0))
        self._pack = self._client.create_pack(self._cells, **self._options)
        info = self._pack.info
        self.observation_space = _observation_space(observation, info)
        self.action_space = gym.spaces.Box(
            low=np.float32(info.min_current_a), high=np.float32(info.max_current_a), shape=(1,), dtype=np.float32
        )
        self._limits = (info.min_current_a, info.max_current_a)

    @property
    def pack(self):
        """The server-side pack behind this environment."""
        return self._pack

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None:
            # A seed re-creates the pack: the same seed gives the same initial draws.
            self._pack.delete()
            self._pack = self._client.create_pack(self._cells, **{**self._options, "seed": seed})
            obs, measurements = self._pack.initial_observations, self._pack.initial_measurements
        else:
            obs, measurements = self._pack.reset(**(options or {}))
        return obs[0].astype(np.float64), unit_info(measurements, self._pack, 0)

    def step(self, action):
        current = np.asarray(action, dtype=np.float64).reshape(-1)
        # float32 actions at the bounds round past them; NaN stays NaN for the server to refuse.
        current = np.clip(current, *self._limits)
        r = self._pack.step(current)
        info = unit_info(r.measurements, self._pack, 0)
        if r.faults:  # the cell's reason; a string's names its faulted cells
            reasons = [why if not self._pack.info.num_strings else f"cell {c}: {why}" for c, why in r.faults.items()]
            info["fault"] = "; ".join(reasons)
        return r.observations[0].astype(np.float64), float(r.rewards[0]), bool(r.terminated[0]), bool(r.truncated[0]), info

    def close(self):
        # Deletes the pack and closes the connection, each wait bounded; idempotent.
        self._client.close()


class VectorChargingEnv(VectorEnv):
    """N cells (or N series strings, with `cells_per_string`) of one pack stepped in one
    request (lock-step stream), with Gymnasium's
    same-step autoreset: a finished cell returns its reset observation, and its last one in
    `info["final_obs"]` (mask `info["_final_obs"]`). `info`'s measurements are per cell."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        address: str = "127.0.0.1:50051",
        observation: str = "reduced",
        control_step_s: float = 60.0,
        random_ocv_v: tuple = AUTHORS_OCV_V,
        random_temp_k: tuple = AUTHORS_TEMP_K,
        *,
        tls_ca: Optional[str] = None,
        token: Optional[str] = None,
        token_file: Optional[str] = None,
        **pack_options: Any,
    ):
        self.num_envs = num_envs
        self._client = PlantClient(
            address, tls_ca=tls_ca, token=token, token_file=token_file, delete_packs_on_close=True
        )
        self._options = env_pack_options(observation, control_step_s, random_ocv_v, random_temp_k, pack_options)
        self._options["auto_reset"] = True
        self._open(self._options.get("seed", 0))
        info = self._pack.info
        self.single_observation_space = _observation_space(observation, info)
        self.single_action_space = gym.spaces.Box(
            low=np.float32(info.min_current_a), high=np.float32(info.max_current_a), shape=(1,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._limits = (info.min_current_a, info.max_current_a)

    def _open(self, seed: int) -> None:
        cells = self.num_envs * max(1, self._options.get("cells_per_string", 0))
        self._pack = self._client.create_pack(cells, **{**self._options, "seed": seed})
        self._stream = self._pack.stream()

    @property
    def pack(self):
        """The server-side pack behind this environment."""
        return self._pack

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            self._stream.close()
            self._pack.delete()
            self._open(seed)
            return self._pack.initial_observations.copy(), dict(self._pack.initial_measurements)
        obs, measurements = self._pack.reset(**(options or {}))
        return obs, measurements

    def step(self, actions):
        currents = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs), *self._limits)
        r = self._stream.send(currents)
        info: dict = dict(r.measurements)
        if len(r.reset_cells):
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[r.reset_cells] = True
            final = np.empty(self.num_envs, dtype=object)
            for k, cell in enumerate(r.reset_cells):
                final[cell] = r.final_observations[k]
            info["final_obs"] = final
            info["_final_obs"] = mask
        if r.faults:
            info["faults"] = dict(r.faults)
        return r.observations, r.rewards, r.terminated, r.truncated, info

    def close_extras(self, **kwargs):
        # Ends the stream, deletes the pack and closes the connection, each wait bounded
        # (and none from the interpreter's finalization, where Gymnasium < 1.4 closes a
        # vector env left open); idempotent.
        self._client.close()
