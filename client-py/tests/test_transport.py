"""The Python client over a Unix socket (`unix:PATH`) against the same server over TCP."""

import grpc
import numpy as np
import pytest

from battery_sim import BatterySimError, ChargingEnv, PlantClient


def _steps(address):
    with PlantClient(address) as c:
        pack = c.create_pack(3, observation="outputs", random_ocv_v=(3.5, 3.7), seed=5)
        results = [pack.step([10.0, 50.0, 90.0]), pack.step([90.0, 50.0, 10.0])]
        with pack.stream() as s:
            results += [s.send([30.0, 30.0, 30.0]), s.send([60.0, 0.0, 60.0])]
        pack.delete()
    return results


def test_a_unix_socket_gives_the_same_results_as_tcp(server, unix_server):
    for u, t in zip(_steps(unix_server), _steps(server)):
        assert u.step == t.step
        np.testing.assert_array_equal(u.observations, t.observations)
        np.testing.assert_array_equal(u.rewards, t.rewards)
        np.testing.assert_array_equal(u.measurements["voltage_v"], t.measurements["voltage_v"])


def test_the_env_runs_over_a_unix_socket(unix_server):
    env = ChargingEnv(unix_server, observation="outputs")
    obs, _ = env.reset(seed=1)
    obs2, reward, terminated, truncated, info = env.step(env.action_space.high)
    assert obs.shape == obs2.shape == (3,)
    assert obs2[0] > obs[0], "charging raises the SOC"
    env.close()


def test_a_missing_socket_is_unavailable():
    with PlantClient("unix:/nonexistent-dir/plant.sock") as c:
        with pytest.raises(BatterySimError) as e:
            c.server_info()
    assert e.value.code == grpc.StatusCode.UNAVAILABLE
