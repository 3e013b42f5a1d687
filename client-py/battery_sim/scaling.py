"""The authors' observation scaling, x -> (x - offset) / scale per quantity, as the Rust
agent applies it: `SOC - 0.5`, `(V - 3.5) / 1.2`, `(T - 308) / 22`, an observed ambient
like T; `full` observations are left unscaled."""

from __future__ import annotations

import numpy as np

_SOC = (0.5, 1.0)
_VOLTAGE_V = (3.5, 1.2)
_TEMP_K = (308.0, 22.0)
_BY_MODE = {"reduced": [_SOC, _TEMP_K], "outputs": [_SOC, _VOLTAGE_V, _TEMP_K]}


def authors_scaling(observation: str, info) -> tuple:
    """(offset, scale) arrays for a pack's observations, from its `PackInfo`."""
    if observation == "full":
        return np.zeros(info.observation_size), np.ones(info.observation_size)
    pairs = list(_BY_MODE[observation]) + ([_TEMP_K] if info.observe_ambient else [])
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
