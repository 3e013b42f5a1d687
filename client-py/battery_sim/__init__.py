"""battery_sim: Python client and Gymnasium environments for the battery-sim plant server.

Currents are in amperes and positive when charging.
"""

import gymnasium

from battery_sim.client import BatterySimError, LockStepStream, Pack, PlantClient, StepResult
from battery_sim.envs import ChargingEnv, VectorChargingEnv

__all__ = [
    "BatterySimError",
    "ChargingEnv",
    "LockStepStream",
    "Pack",
    "PlantClient",
    "StepResult",
    "VectorChargingEnv",
]

if "battery_sim/FastCharge-v0" not in gymnasium.registry:
    gymnasium.register(id="battery_sim/FastCharge-v0", entry_point="battery_sim.envs:ChargingEnv")
