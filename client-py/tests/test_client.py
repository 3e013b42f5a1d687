import csv
import subprocess

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import battery_sim
from battery_sim import BatterySimError, ChargingEnv, PlantClient, VectorChargingEnv


def test_server_info(server):
    with PlantClient(server) as c:
        info = c.server_info()
    assert info.protocol == "battery.v1"
    assert "nmc-pouch" in info.parameter_sets
    assert info.full_state_size == 61


def test_charging_env_passes_the_env_checker(server):
    env = ChargingEnv(server)
    check_env(env, skip_render_check=True)
    env.close()


def test_registered_env_runs_a_full_episode(server):
    env = gymnasium.make("battery_sim/FastCharge-v0", address=server, observation="outputs")
    obs, info = env.reset(seed=1)
    assert obs.shape == (3,) and 3.5 <= obs[1] <= 3.7
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.array([60.0], dtype=np.float32))
        steps += 1
        # The paper's reward: -0.1 before the target, -100 per V and -5 per K over the limits.
        expected = -0.1 * (info["soc"] < 0.8) - 100 * info["voltage_violation_v"] - 5 * info["temp_violation_k"]
        assert reward == pytest.approx(expected, abs=1e-12)
        if terminated or truncated:
            break
    assert terminated and not truncated and 10 < steps < 60
    assert obs[0] >= 0.8 and info["soc"] >= 0.8
    env.close()


def test_vector_env_autoresets_in_the_same_step(server):
    env = VectorChargingEnv(8, address=server, soc=0.3, temp_k=298.15, soc_target=0.32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8, 2)
    currents = np.full((8, 1), 100.0, dtype=np.float32)
    currents[4:] = 0.0
    obs, rewards, terminated, truncated, info = env.step(currents)
    assert terminated[:4].all() and not terminated[4:].any()
    assert info["_final_obs"][:4].all() and not info["_final_obs"][4:].any()
    assert all(info["final_obs"][i][0] >= 0.32 for i in range(4))
    # The finished cells are back at their start; the idle ones were never finished.
    np.testing.assert_allclose(obs[:4, 0], 0.3)
    assert rewards[4:] == pytest.approx(-0.1)
    env.close()


def test_bad_input_raises_the_servers_error_with_its_code(server):
    import grpc

    env = ChargingEnv(server)
    env.reset(seed=3)
    with pytest.raises(BatterySimError) as e:
        env.step(np.array([np.nan], dtype=np.float32))
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "NaN" in e.value.details
    with pytest.raises(BatterySimError) as e:
        env.step(np.array([1.0, 2.0], dtype=np.float32))
    assert "expected 1 currents" in e.value.details
    env.close()
    with PlantClient(server) as c:
        pack = c.create_pack(2)
        pack.delete()
        with pytest.raises(BatterySimError) as e:
            pack.step([1.0, 1.0])
        assert e.value.code == grpc.StatusCode.NOT_FOUND
        with pytest.raises(BatterySimError) as e:
            c.create_pack(1, parameters_toml="name = 'x'")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "parameters_toml" in e.value.details


def test_stream_and_unary_steps_agree(server):
    with PlantClient(server) as c:
        a = c.create_pack(4, random_ocv_v=(3.5, 3.7), random_temp_k=(298, 305), seed=11)
        b = c.create_pack(4, random_ocv_v=(3.5, 3.7), random_temp_k=(298, 305), seed=11)
        with b.stream() as s:
            for k in range(5):
                currents = np.linspace(0.0, 100.0, 4) + k
                ra, rb = a.step(currents), s.send(currents)
                np.testing.assert_array_equal(ra.observations, rb.observations)
                np.testing.assert_array_equal(ra.rewards, rb.rewards)


def test_steps_report_the_servers_time_with_the_physics_inside_it(server):
    with PlantClient(server) as c:
        for cells in (1, 64):  # stepped inline, and on rayon
            pack = c.create_pack(cells)
            with pack.stream() as s:
                for r in (pack.step(np.full(cells, 30.0)), s.send(np.full(cells, 30.0))):
                    assert np.isfinite([r.server_time_s, r.physics_time_s]).all()
                    assert 0.0 < r.physics_time_s <= r.server_time_s


def test_results_equal_the_rust_model(server, battery_sim_bin, tmp_path):
    # The same requests through the Rust CLI: a 1C charge from SOC 0.3 with 60 s steps.
    profile = tmp_path / "profile.csv"
    profile.write_text("t_s,current_a\n0,61.956461\n600,61.956461\n")
    out = tmp_path / "traj.csv"
    subprocess.run(
        [str(battery_sim_bin), "simulate", "--protocol", "profile", "--profile", str(profile), "--dt", "60", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    rows = list(csv.DictReader(out.open()))[1:]
    with PlantClient(server) as c:
        pack = c.create_pack(1, observation="outputs", soc=0.3, temp_k=298.15)
        for row in rows:
            r = pack.step([61.956461])
            # The CSV keeps 9 decimals; the values themselves are bit-identical.
            assert r.measurements["voltage_v"][0] == pytest.approx(float(row["voltage_v"]), abs=1e-9)
            assert r.measurements["temp_k"][0] == pytest.approx(float(row["temp_k"]), abs=1e-9)
            assert r.observations[0, 0] == pytest.approx(float(row["soc"]), abs=1e-9)


def test_package_registers_its_env():
    assert "battery_sim/FastCharge-v0" in gymnasium.registry
    assert battery_sim.ChargingEnv is ChargingEnv


def test_envs_pass_the_plating_and_ambient_options_through(server):
    options = dict(
        min_plating_overpotential_v=0.05,
        plating_weight_per_v=-200.0,
        ambient_temp_k_range=(283.15, 313.15),
        observe_ambient=True,
        random_temp_k=None,  # start each cell at its drawn ambient
    )
    env = ChargingEnv(server, observation="outputs", **options)
    info = env.pack.info
    assert info.min_plating_overpotential_v == 0.05 and info.plating_weight_per_v == -200.0
    assert (info.ambient_temp_k_range.min, info.ambient_temp_k_range.max) == (283.15, 313.15)
    assert info.observe_ambient and env.observation_space.shape == (4,)
    obs, reset_info = env.reset(seed=4)
    assert env.observation_space.contains(obs)
    assert obs[3] == reset_info["ambient_temp_k"] == obs[2]  # observed, and the start temperature
    assert 283.15 <= obs[3] <= 313.15
    # The full current breaks a 50 mV plating limit within the first minute.
    obs, reward, terminated, truncated, step_info = env.step(np.array([info.max_current_a], dtype=np.float32))
    violation = step_info["plating_violation_v"]
    assert violation == pytest.approx(0.05 - step_info["plating_overpotential_v"], abs=1e-15) and violation > 0
    expected = -0.1 - 100 * step_info["voltage_violation_v"] - 5 * step_info["temp_violation_k"] - 200 * violation
    assert reward == pytest.approx(expected, abs=1e-12)
    env.close()

    venv = VectorChargingEnv(3, address=server, **options)
    assert venv.single_observation_space.shape == (3,) and venv.pack.info.observe_ambient
    obs, _ = venv.reset(seed=5)
    obs, rewards, _, _, vinfo = venv.step(np.full((3, 1), venv.pack.info.max_current_a, dtype=np.float32))
    np.testing.assert_array_equal(obs[:, 2], vinfo["ambient_temp_k"])
    assert (vinfo["plating_violation_v"] > 0).all()
    np.testing.assert_allclose(rewards, -0.1 - 100 * vinfo["voltage_violation_v"] - 200 * vinfo["plating_violation_v"]
                               - 5 * vinfo["temp_violation_k"], atol=1e-12)
    venv.close()


def test_the_bms_current_limit_cuts_the_current_that_would_break_a_limit(server):
    # 1.8C from SOC 0.3 at 25 C takes the cell past 4.2 V before SOC 0.8; with the limit
    # the server cuts the current instead, so no step breaks it and the cut steps end at it.
    env = ChargingEnv(server, observation="outputs", bms_current_limit=True)
    assert env.pack.info.bms_current_limit
    env.reset(seed=1)
    top = env.pack.info.max_current_a
    cut, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([top], dtype=np.float32))
        done = terminated or truncated
        assert info["voltage_v"] <= 4.2 and info["voltage_violation_v"] == 0.0
        if info["current_a"] < top - 1e-3:  # the action travels as float32
            cut += 1
            assert info["voltage_v"] > 4.2 - 1e-3  # cut to the largest that keeps it
    assert cut > 0 and terminated
    env.close()


def test_a_landing_charge_stops_on_the_soc_target_and_counts_its_share_of_the_last_step(server):
    # Under the BMS limit 1.8C is cut before SOC 0.8 at 25 C; the last step carries just what
    # is left, and charge_time_s counts it by its share of the cut current, so it ends less
    # than a step short of the episode's whole steps.
    env = ChargingEnv(server, soc=0.3, bms_current_limit=True, land_on_soc_target=True)
    assert env.pack.info.land_on_soc_target
    env.reset(seed=1)
    top = env.pack.info.max_current_a
    done, steps = False, 0
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([top], dtype=np.float32))
        done, steps = terminated or truncated, steps + 1
    assert terminated and abs(info["soc"] - 0.8) < 1e-5  # not a step's 2e-2 past it
    assert info["episode_time_s"] == 60.0 * steps
    assert info["episode_time_s"] - 60.0 < info["charge_time_s"] < info["episode_time_s"]
    env.close()


def test_new_options_unset_change_nothing_and_bad_ones_name_their_field(server):
    import grpc

    with PlantClient(server) as c:
        pack = c.create_pack(1, soc=0.3)
        assert not pack.info.HasField("min_plating_overpotential_v") and not pack.info.observe_ambient
        r = pack.step([100.0])
        assert r.measurements["plating_violation_v"].tolist() == [0.0]
        assert r.measurements["ambient_temp_k"].tolist() == [298.15]
        for kwargs, field in (
            (dict(min_plating_overpotential_v=float("nan")), "constraints.min_plating_overpotential_v"),
            (dict(plating_weight_per_v=5.0), "reward.plating_weight_per_v"),
            (dict(ambient_temp_k_range=(310.0, 290.0)), "ambient_temp_k_range"),
        ):
            with pytest.raises(BatterySimError) as e:
                c.create_pack(1, **kwargs)
            assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and field in e.value.details


def test_string_envs_take_one_current_per_string_and_follow_the_worst_cell(server):
    import grpc

    spread = dict(diffusivity_scale_spread=0.05, heat_generation_spread=0.05, film_resistance_spread_ohm_m2=0.005)
    env = ChargingEnv(server, observation="outputs", cells_per_string=4, variation=spread, soc=0.3, temp_k=298.15,
                      max_voltage_v=3.9)
    assert env.observation_space.shape == (4,) and env.action_space.shape == (1,)
    assert env.pack.info.num_strings == 1 and env.pack.num_cells == 4
    obs, info = env.reset(seed=2)
    assert env.observation_space.contains(obs) and info["voltage_v"].shape == (4,)
    obs, reward, terminated, truncated, info = env.step(np.array([env.pack.info.max_current_a], dtype=np.float32))
    # The BMS view and the reward follow the worst cell; the string's voltage is the sum.
    np.testing.assert_allclose(obs, [info["soc"].min(), info["soc"].mean(), info["voltage_v"].max(), info["temp_k"].max()])
    assert info["voltage_v"].max() > info["voltage_v"].min(), "the cells differ"
    expected = -0.1 - 100 * info["voltage_violation_v"].max() - 5 * info["temp_violation_k"].max()
    assert reward == pytest.approx(expected, abs=1e-12) and info["voltage_violation_v"].max() > 0
    assert info["string_voltage_v"] == pytest.approx(info["voltage_v"].sum(), abs=1e-12)
    env.close()

    venv = VectorChargingEnv(3, address=server, cells_per_string=4, variation=spread)
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (3, 4) and venv.action_space.shape == (3, 1)
    obs, rewards, terminated, truncated, vinfo = venv.step(np.full((3, 1), 50.0, dtype=np.float32))
    assert rewards.shape == (3,) and vinfo["voltage_v"].shape == (12,) and vinfo["string_voltage_v"].shape == (3,)
    venv.close()

    with PlantClient(server) as c:
        with pytest.raises(BatterySimError) as e:
            c.create_pack(6, cells_per_string=4)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "topology.cells_per_string" in e.value.details
        pack = c.create_pack(8, cells_per_string=4)
        with pytest.raises(BatterySimError) as e:
            pack.step([1.0] * 8)
        assert "charge_current_a: expected 2 currents, one per string" in e.value.details


def test_packs_over_consecutive_cell_ranges_draw_what_one_pack_draws(server):
    start = dict(random_ocv_v=(3.5, 3.7), random_temp_k=(290.0, 305.0), seed=11, auto_reset=True, max_steps=2)
    currents = np.linspace(20.0, 90.0, 6)
    with PlantClient(server) as c:
        whole = c.create_pack(6, first_cell_index=0, **start)
        parts = [c.create_pack(2, first_cell_index=0, **start), c.create_pack(4, first_cell_index=2, **start)]
        assert [p.info.first_cell_index for p in parts] == [0, 2]
        np.testing.assert_array_equal(
            whole.initial_observations, np.concatenate([p.initial_observations for p in parts])
        )
        # Steps and the auto-resets after the step cap draw the same too.
        for _ in range(5):
            w = whole.step(currents)
            split = [parts[0].step(currents[:2]), parts[1].step(currents[2:])]
            np.testing.assert_array_equal(w.observations, np.concatenate([r.observations for r in split]))
        # Without the index each pack draws from one stream of its own: the second pack's
        # cells start where the whole pack's first cells start, not its cells 2..6.
        plain = c.create_pack(4, **start)
        assert not plain.info.HasField("first_cell_index")
        assert not np.array_equal(plain.initial_observations, whole.initial_observations[2:])


def test_a_bpx_cell_in_pybamms_form(server):
    """A BPX file's text and PyBaMM's SPMe form reach the server: the pack reports the form
    and the state count of its finer grid, its full observation has that many entries, and a
    charge raises the SOC; an unknown form is refused before anything is sent."""
    from pathlib import Path

    import grpc

    from battery_sim.client import pb

    bpx = (Path(__file__).resolve().parents[2] / "model/tests/data/chen2020_bpx.json").read_text()
    with PlantClient(server) as c:
        pack = c.create_pack(2, parameters_bpx_json=bpx, model_form="pybamm-spme", observation="full")
        assert pack.info.model_form == pb.MODEL_FORM_PYBAMM_SPME
        assert pack.observation_size == pack.info.state_size > 61
        soc0 = pack.initial_measurements["soc"]
        r = pack.step([5.0, 5.0])
        assert np.all(r.measurements["soc"] > soc0)
        assert np.all(np.isfinite(r.observations))
        with pytest.raises(ValueError, match="model_form"):
            c.create_pack(1, model_form="dfn")
        with pytest.raises(BatterySimError) as e:
            c.create_pack(1, parameters_bpx_json="{}")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT


def test_an_interrupt_inside_grpcs_wait_is_one_keyboard_interrupt():
    """CPython can deliver Ctrl-C inside `Condition.wait` after it released its lock; grpc's
    `with condition:` then fails with 'cannot release un-acquired lock', the interrupt as its
    context. `LockStepStream.send` must raise the interrupt alone: one traceback, no lock
    error chained to it."""
    import traceback
    from types import SimpleNamespace

    from battery_sim.client import LockStepStream

    class Responses:
        def __next__(self):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise RuntimeError("cannot release un-acquired lock")

        def cancel(self):
            pass

    stream = LockStepStream.__new__(LockStepStream)
    stream._interrupted = False
    stream._pack = SimpleNamespace(_request=lambda currents: currents)
    stream._call = SimpleNamespace(half_closed=False, requests=SimpleNamespace(put=lambda r: None),
                                   responses=Responses(), half_close=lambda: None)
    with pytest.raises(KeyboardInterrupt) as caught:
        stream.send([1.0])
    text = "".join(traceback.format_exception(caught.value))
    assert text.count("Traceback (most recent call last)") == 1, text
    assert "un-acquired" not in text
    assert stream._interrupted


def test_ageing_cells_through_the_client_and_the_envs(server):
    degradation = {"sei": "reaction-limited", "plating": "partially-reversible", "acceleration": 100.0,
                   "on_reset": "cycle"}
    with PlantClient(server) as c:
        pack = c.create_pack(1, soc=0.3, degradation=degradation, lithium_loss_weight_per_ah=-1e3)
        assert pack.info.degradation.on_reset == battery_sim.client.AGES_ON_RESET["cycle"]
        assert pack.info.state_size == 64
        r = pack.step([pack.info.one_c_current_a])
        m = r.measurements
        assert m["lithium_lost_step_ah"][0] > 0 and m["lithium_lost_ah"][0] == m["lithium_lost_step_ah"][0]
        assert m["capacity_ah"][0] > 50.0
        _, kept = pack.reset(age="keep")
        assert kept["lithium_lost_ah"][0] == m["lithium_lost_ah"][0]
        _, fresh = pack.reset(age="fresh")
        assert fresh["lithium_lost_ah"].tolist() == [0.0]
        with pytest.raises(ValueError, match="age must be one of"):
            pack.reset(age="young")
        with pytest.raises(ValueError, match="sei must be one of"):
            c.create_pack(1, degradation={"sei": "fast"})
        with pytest.raises(BatterySimError, match="degradation.acceleration"):
            c.create_pack(1, degradation={"sei": "reaction-limited", "acceleration": -1.0})
    # The environments pass the options through and put the age columns in `info`, only
    # when the cells age.
    env = ChargingEnv(server, degradation=degradation)
    _, info = env.reset(seed=2)
    _, _, _, _, info = env.step(np.array([50.0], dtype=np.float32))
    assert info["lithium_lost_ah"] > 0 and "capacity_ah" in info
    env.close()
    env = ChargingEnv(server)
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.array([50.0], dtype=np.float32))
    assert "capacity_ah" not in info and "voltage_v" in info
    env.close()
    # The capacity as an observation, last, scaled as the Rust agent scales it.
    env = ChargingEnv(server, degradation=degradation, observe_ambient=True, observe_capacity=True)
    obs, info = env.reset(seed=2)
    assert env.observation_space.shape == (4,) and obs[3] > 50.0
    obs, _, _, _, info = env.step(np.array([50.0], dtype=np.float32))
    assert obs[3] == info["capacity_ah"]
    from battery_sim.scaling import authors_scaling

    scaling = authors_scaling("reduced", env.pack.info)
    one_c = env.pack.info.one_c_current_a
    assert abs(scaling(obs)[3] - (obs[3] / one_c - 1.0) * 10.0) < 1e-5
    env.close()
    with PlantClient(server) as c, pytest.raises(BatterySimError, match="observe_capacity"):
        c.create_pack(1, observe_capacity=True)
