"""The fast wire reader and writer against protobuf's own parser, on random messages."""

import numpy as np
import pytest
from google.protobuf.descriptor import FieldDescriptor

from battery_sim import _wire
from battery_sim._proto.battery.v1 import plant_pb2 as pb
from battery_sim.client import _step_result


def _random_response(rng: np.random.Generator, cells: int) -> pb.StepResponse:
    """A StepResponse with every field set or empty at random; long varints included."""
    size = int(rng.integers(1, 5))
    doubles = lambda n: rng.normal(300.0, 50.0, n).tolist()  # noqa: E731
    reset = sorted(rng.choice(max(cells, 1), size=int(rng.integers(0, cells + 1)), replace=False).tolist())
    r = pb.StepResponse(
        pack_id="pack-%06d-%08x" % (rng.integers(1e6), rng.integers(2**32)),
        step=int(rng.integers(0, 2**50)),
        observation_size=size,
        observations=doubles(cells * size),
        rewards=doubles(cells),
        terminated=rng.random(cells) < 0.5,
        truncated=rng.random(cells) < 0.1,
        status=rng.choice([pb.CELL_STATUS_OK, pb.CELL_STATUS_FAULTED], cells).tolist(),
        faults=[pb.CellFault(cell=int(c), reason=f"domain: c_s ≥ c_max at {c}") for c in reset[:2]],
        reset_cells=[c * 1000 for c in reset],  # up to three varint bytes each
        final_observations=doubles(len(reset) * size),
    )
    if rng.random() < 0.8:
        r.timing.CopyFrom(pb.StepTiming(server_time_s=rng.random(), physics_time_s=rng.random()))
    if rng.random() < 0.9:
        m = r.measurements
        for f in pb.Measurements.DESCRIPTOR.fields:
            if f.type == FieldDescriptor.TYPE_DOUBLE:
                getattr(m, f.name).extend(doubles(cells if f.name != "string_voltage_v" else cells // 4))
        m.episode_steps.extend(rng.integers(0, 2**31, cells).tolist())
    return r


def _assert_same(got: dict, msg) -> None:
    """`got` (from `_wire.read`) holds exactly what protobuf parsed into `msg`."""
    for f in msg.DESCRIPTOR.fields:
        value, want = got[f.name], getattr(msg, f.name)
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            if f.is_repeated:
                assert len(value) == len(want), f.name
                for v, w in zip(value, want):
                    _assert_same(v, w)
            elif msg.HasField(f.name):
                _assert_same(value, want)
            else:
                assert value is None, f.name
        elif f.is_repeated:
            expected = {FieldDescriptor.TYPE_DOUBLE: np.float64, FieldDescriptor.TYPE_BOOL: bool}.get(f.type, np.int64)
            assert value.dtype == expected and value.flags.writeable, f.name
            np.testing.assert_array_equal(value, np.asarray(list(want), dtype=expected), err_msg=f.name)
        else:
            assert value == want and type(value) is type(want), f.name


@pytest.mark.parametrize("cells", [0, 1, 3, 256])
def test_the_reader_agrees_with_protobuf_on_random_responses(cells):
    rng = np.random.default_rng(cells)
    for _ in range(20):
        msg = _random_response(rng, cells)
        _assert_same(_wire.read(msg.SerializeToString(), pb.StepResponse.DESCRIPTOR), msg)


def _key(number: int, wire: int) -> bytes:
    return _wire._encode_varint(number << 3 | wire)


def test_unknown_fields_are_skipped_and_other_encodings_go_through_protobuf():
    msg = _random_response(np.random.default_rng(7), 16)
    data = msg.SerializeToString()
    newer = (
        _key(1000, 0) + _wire._encode_varint(2**40)
        + _key(1001, 1) + bytes(8)
        + _key(1002, 2) + b"\x03abc"
        + _key(1003, 5) + bytes(4)
    )
    _assert_same(_wire.read(data + newer, pb.StepResponse.DESCRIPTOR), msg)
    rewards = pb.StepResponse.DESCRIPTOR.fields_by_name["rewards"].number
    observations = pb.StepResponse.DESCRIPTOR.fields_by_name["observations"].number
    for extra in (
        _key(rewards, 1) + np.float64(-7.5).tobytes(),  # one more reward, unpacked
        _wire.packed_doubles(observations, np.arange(msg.observation_size)),  # a second piece
        _key(10, 2) + b"\x00",  # measurements again: protobuf merges the two
    ):
        expected = pb.StepResponse.FromString(data + extra)
        _assert_same(_wire.read(data + extra, pb.StepResponse.DESCRIPTOR), expected)


def test_step_results_keep_their_shapes_and_the_servers_timing():
    msg = _random_response(np.random.default_rng(3), 8)
    msg.timing.CopyFrom(pb.StepTiming(server_time_s=2e-3, physics_time_s=1.5e-3))
    r = _step_result(msg.SerializeToString())
    assert r.observations.shape == (8, msg.observation_size)
    assert r.final_observations.shape == (len(msg.reset_cells), msg.observation_size)
    np.testing.assert_array_equal(r.faulted, np.asarray(msg.status) == pb.CELL_STATUS_FAULTED)
    assert r.faults == {f.cell: f.reason for f in msg.faults}
    assert (r.server_time_s, r.physics_time_s) == (2e-3, 1.5e-3)
    msg.ClearField("timing")
    assert _step_result(msg.SerializeToString()).server_time_s is None


@pytest.mark.parametrize("currents", [[], [0.0], [61.956461, -0.0, np.nan, np.inf, 1e-300]])
def test_requests_written_here_parse_as_protobuf_writes_them(currents):
    data = _wire.string(1, "pack-000001-deadbeef") + _wire.packed_doubles(2, np.asarray(currents))
    want = pb.StepRequest(pack_id="pack-000001-deadbeef", charge_current_a=currents)
    assert data == want.SerializeToString()
