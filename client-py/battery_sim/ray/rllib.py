"""RLlib environments on a Ray cluster: each env runner's cells live on its own node's server.

`node_cell_env` is an RLlib env creator (`tune.register_env(name, node_cell_env)`): it finds
the `PlantServer` that `nodes.start_servers` put on the env runner's node and returns a
`ChargingEnv` there, its observations scaled as the authors do and its action in [-1, 1]
over the pack's current range. `env_config`: `run_id` (that of `start_servers`) or `address`
(a server of your own), and any `ChargingEnv` argument (`observation`, `control_step_s`, pack
options).
"""

from __future__ import annotations

import gymnasium as gym

from battery_sim.envs import ChargingEnv
from battery_sim.ray.nodes import node_server
from battery_sim.scaling import scaled_env


def node_cell_env(env_config: dict) -> gym.Env:
    """One cell on the plant server of this node (or at `env_config["address"]`, when given
    instead of `run_id`), scaled for a learner (`battery_sim.scaling.scaled_env`)."""
    options = {k: v for k, v in dict(env_config).items() if k not in ("run_id", "address")}
    address = env_config["address"] if "address" in env_config else node_server(env_config["run_id"])
    return scaled_env(ChargingEnv(address, **options))
