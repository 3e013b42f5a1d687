"""RLlib environments on a Ray cluster: each env runner's cells live on its own node's server.

`node_cell_env` is an RLlib env creator (`tune.register_env(name, node_cell_env)`): it finds
the `PlantServer` that `nodes.start_servers` put on the env runner's node and returns a
`ChargingEnv` there, its observations scaled as the authors do and its action in [-1, 1]
over the pack's current range. `env_config`: `run_id` (that of `start_servers`), and any
`ChargingEnv` argument (`observation`, `control_step_s`, pack options).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from battery_sim.envs import ChargingEnv
from battery_sim.ray.nodes import node_server
from battery_sim.scaling import authors_scaling


def node_cell_env(env_config: dict) -> gym.Env:
    """One cell on the plant server of this node, scaled for a learner."""
    options = {k: v for k, v in dict(env_config).items() if k != "run_id"}
    env = ChargingEnv(node_server(env_config["run_id"]), **options)
    offset, scale = authors_scaling(options.get("observation", "reduced"), env.pack.info)
    box = gym.spaces.Box(-np.inf, np.inf, shape=env.observation_space.shape, dtype=np.float32)
    env = gym.wrappers.TransformObservation(env, lambda o: ((o - offset) / scale).astype(np.float32), box)
    return gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
