"""A thin, typed client for the battery.v1 plant server, with NumPy arrays in and out.

Currents are in amperes and positive when charging. Per-cell results are arrays indexed
by cell; observations are shaped (num_cells, observation_size).

Closing never hangs the process: `PlantClient.close` ends the client's lock-step streams
(half-closed, then cancelled if the server does not end them), deletes its packs when it
owns them (`delete_packs_on_close`), each wait bounded by `CLOSE_TIMEOUT_S` in all, and only
then closes the channel; it is idempotent. A client still open when the interpreter exits
is closed so by an `atexit` hook, while grpcio's threads still run; garbage collection
closes it too, and from the interpreter's finalization (when those threads are gone and a
wait on them would be forever) nothing is done at all.
"""

from __future__ import annotations

import atexit
import collections
import dataclasses
import os
import queue
import sys
import threading
import time
import weakref
from typing import Iterable, Optional, Sequence

import grpc
import numpy as np

from battery_sim import _wire
from battery_sim._proto.battery.v1 import plant_pb2 as pb
from battery_sim._proto.battery.v1 import plant_pb2_grpc as pb_grpc

_SERVICE = pb.DESCRIPTOR.services_by_name["PlantService"].full_name
_PACK_ID_FIELD = pb.StepRequest.DESCRIPTOR.fields_by_name["pack_id"].number
_CURRENTS_FIELD = pb.StepRequest.DESCRIPTOR.fields_by_name["charge_current_a"].number

OBSERVATION_MODES = {
    "full": pb.OBSERVATION_MODE_FULL,
    "reduced": pb.OBSERVATION_MODE_REDUCED,
    "outputs": pb.OBSERVATION_MODE_OUTPUTS,
}
STRING_TERMINATIONS = {
    "lowest_soc": pb.STRING_TERMINATION_LOWEST_SOC,
    "mean_soc": pb.STRING_TERMINATION_MEAN_SOC,
}
STRING_OBSERVATIONS = {
    "bms": pb.STRING_OBSERVATION_BMS,
    "every_cell": pb.STRING_OBSERVATION_EVERY_CELL,
}
MODEL_FORMS = {
    "paper": pb.MODEL_FORM_PAPER,
    "pybamm-spme": pb.MODEL_FORM_PYBAMM_SPME,
}
# The side reactions' laws and what a reset does to a cell's age (see the proto's Degradation).
SEI_LAWS = {
    "none": pb.SEI_LAW_NONE,
    "reaction-limited": pb.SEI_LAW_REACTION_LIMITED,
    "solvent-diffusion-limited": pb.SEI_LAW_SOLVENT_DIFFUSION_LIMITED,
}
PLATING_LAWS = {
    "none": pb.PLATING_LAW_NONE,
    "irreversible": pb.PLATING_LAW_IRREVERSIBLE,
    "partially-reversible": pb.PLATING_LAW_PARTIALLY_REVERSIBLE,
}
PLATING_SITES = {
    "separator": pb.PLATING_SITE_SEPARATOR,
    "electrode-average": pb.PLATING_SITE_ELECTRODE_AVERAGE,
}
AGES_ON_RESET = {
    "fresh": pb.AGE_ON_RESET_FRESH,
    "keep": pb.AGE_ON_RESET_KEEP,
    "cycle": pb.AGE_ON_RESET_CYCLE,
}
_DEGRADATION_ENUMS = {"sei": SEI_LAWS, "plating": PLATING_LAWS, "plating_site": PLATING_SITES, "on_reset": AGES_ON_RESET}


def _choice(table: dict, name: str, value: str) -> int:
    if value not in table:
        raise ValueError(f"{name} must be one of {sorted(table)}, got {value!r}")
    return table[value]


def _degradation(options: dict) -> "pb.Degradation":
    """A Degradation message from the proto's field names, its enums named as in `SEI_LAWS`,
    `PLATING_LAWS`, `PLATING_SITES` and `AGES_ON_RESET`."""
    fields = {k: _choice(_DEGRADATION_ENUMS[k], k, v) if k in _DEGRADATION_ENUMS else v for k, v in options.items()}
    return pb.Degradation(**fields)


class BatterySimError(RuntimeError):
    """A request the server refused; `code` is the gRPC status code, `details` its message."""

    def __init__(self, code: grpc.StatusCode, details: str):
        super().__init__(f"{code.name}: {details}")
        self.code = code
        self.details = details


def _raise(err: grpc.RpcError) -> BatterySimError:
    return BatterySimError(err.code(), err.details() or "")


@dataclasses.dataclass(frozen=True)
class StepResult:
    """One step of a pack, as arrays over its units: cells, or strings of a series pack
    (measurements stay per cell)."""

    step: int
    observations: np.ndarray  # (num_units, observation_size), after any auto-reset
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    faulted: np.ndarray
    faults: dict  # cell -> reason, for cells that faulted in this step
    measurements: dict  # name -> array, of the step just taken
    reset_cells: np.ndarray
    final_observations: np.ndarray  # (len(reset_cells), observation_size)
    # The server's own time for the step, s, and its physics part (None from a server
    # that does not report them); see StepTiming in the proto.
    server_time_s: Optional[float] = None
    physics_time_s: Optional[float] = None


def _measurements(m: pb.Measurements) -> dict:
    return _wire.read(m.SerializeToString(), pb.Measurements.DESCRIPTOR)


def _step_result(data: bytes) -> StepResult:
    """A StepResponse's bytes as a StepResult."""
    r = _wire.read(data, pb.StepResponse.DESCRIPTOR)
    size = r["observation_size"]
    timing = r["timing"] or {}
    return StepResult(
        step=r["step"],
        observations=r["observations"].reshape(-1, size),
        rewards=r["rewards"],
        terminated=r["terminated"],
        truncated=r["truncated"],
        faulted=r["status"] == pb.CELL_STATUS_FAULTED,
        faults={f["cell"]: f["reason"] for f in r["faults"]},
        measurements=r["measurements"] or _wire.read(b"", pb.Measurements.DESCRIPTOR),
        reset_cells=r["reset_cells"],
        final_observations=r["final_observations"].reshape(-1, size),
        server_time_s=timing.get("server_time_s"),
        physics_time_s=timing.get("physics_time_s"),
    )


def _initial(
    soc: Optional[float] = None,
    ocv_v: Optional[float] = None,
    temp_k: Optional[float] = None,
    random_ocv_v: Optional[tuple] = None,
    random_soc: Optional[tuple] = None,
    random_temp_k: Optional[tuple] = None,
) -> Optional[pb.InitialConditions]:
    if random_ocv_v is not None or random_soc is not None:
        # Without random_temp_k each cell starts at its ambient temperature.
        r = pb.RandomInitial()
        if random_temp_k is not None:
            r.temp_k.CopyFrom(pb.Range(min=random_temp_k[0], max=random_temp_k[1]))
        if random_ocv_v is not None:
            r.ocv_v.CopyFrom(pb.Range(min=random_ocv_v[0], max=random_ocv_v[1]))
        else:
            r.soc.CopyFrom(pb.Range(min=random_soc[0], max=random_soc[1]))
        return pb.InitialConditions(random=r)
    if soc is None and ocv_v is None:
        return None
    cell = pb.CellInitial(soc=soc) if soc is not None else pb.CellInitial(ocv_v=ocv_v)
    if temp_k is not None:
        cell.temp_k = temp_k
    return pb.InitialConditions(fixed=pb.FixedInitial(cells=[cell]))


def _as_interrupt(e: BaseException) -> BaseException:
    """`e`, or the KeyboardInterrupt behind it: CPython can deliver Ctrl-C inside
    `threading.Condition.wait` after it released its lock, and grpc's `with condition:` then
    fails with "cannot release un-acquired lock", the interrupt as its context."""
    if isinstance(e, RuntimeError) and isinstance(e.__context__, KeyboardInterrupt):
        return e.__context__
    return e


class Pack:
    """A pack of cells on the server; create it with `PlantClient.create_pack`. Its units
    (one current, reward and observation each) are its cells, or its series strings."""

    def __init__(self, client: "PlantClient", response: pb.CreatePackResponse):
        self._client = client
        self.info = response.info
        self.id = response.info.pack_id
        self.num_cells = response.info.num_cells
        self.num_units = response.info.num_strings or response.info.num_cells
        self.cells_per_unit = self.num_cells // self.num_units
        self.observation_size = response.info.observation_size
        self.initial_observations = np.asarray(response.observations, dtype=np.float64).reshape(
            self.num_units, self.observation_size
        )
        self.initial_measurements = _measurements(response.measurements)
        self._request_prefix = _wire.string(_PACK_ID_FIELD, self.id)

    def _request(self, currents) -> bytes:
        """A StepRequest's bytes: the pack id's field, then the currents packed."""
        arr = np.asarray(currents, dtype=np.float64).reshape(-1)
        return self._request_prefix + _wire.packed_doubles(_CURRENTS_FIELD, arr)

    def step(self, charge_current_a) -> StepResult:
        """One control step with one current per unit: cell, or string (A, charging > 0)."""
        try:
            return _step_result(self._client._step(self._request(charge_current_a)))
        except grpc.RpcError as e:
            raise _raise(e) from None

    def reset(self, cells: Optional[Iterable[int]] = None, *, age: Optional[str] = None, **initial) -> tuple:
        """Resets `cells` (strings in a series pack; all when None); returns (observations,
        measurements) for them. `age` (`"fresh"`, `"keep"`, `"cycle"`) says what becomes of
        an ageing cell's age; by default the pack's own."""
        req = pb.ResetCellsRequest(pack_id=self.id, cells=list(cells or []))
        if age is not None:
            req.age = _choice(AGES_ON_RESET, "age", age)
        init = _initial(**initial)
        if init is not None:
            req.initial.CopyFrom(init)
        try:
            r = self._client._stub.ResetCells(req)
        except grpc.RpcError as e:
            raise _raise(e) from None
        obs = np.asarray(r.observations, dtype=np.float64).reshape(-1, self.observation_size)
        return obs, _measurements(r.measurements)

    def stream(self) -> "LockStepStream":
        """A lock-step stream for this pack: `send(currents)` returns the step's result."""
        return LockStepStream(self)

    def delete(self, timeout: Optional[float] = None) -> None:
        """Deletes the pack on the server (waiting at most `timeout` s, when given)."""
        self._client._delete_pack(self.id, timeout)


CLOSE_TIMEOUT_S = 1.0
"""How long closing a client (or, at exit, all of them) may wait in all, s: for its streams
to end and its packs to be deleted; a server that does not answer by then is left to drop
them itself (its idle timeout)."""

# A half-closed stream normally ends in one round trip; one the server has not ended by then
# (a step still running, or a server that does not answer) is cancelled.
_STREAM_GRACE_S = 0.5
# Cancelling is local: grpcio's channel thread ends the call at once.
_CANCEL_WAIT_S = 0.2

_CLOSE = object()


class _StreamCall:
    """One StepStream call: the queue its requests are read from (on grpcio's thread), its
    responses, and whether it has ended. Its client holds it until it has ended, so that
    closing the client can end it first even when its `LockStepStream` is gone."""

    def __init__(self, client: "PlantClient"):
        # SimpleQueue's put and get are C: a hand-off through it takes a sixth of one
        # through Queue, whose Condition is Python.
        self.requests: queue.SimpleQueue = queue.SimpleQueue()
        self.ended = threading.Event()
        self.half_closed = False
        self.responses = client._step_stream(iter(self.requests.get, _CLOSE))
        live, ended = client._calls, self.ended
        live.add(self)

        def on_end(_call, call=self):
            ended.set()
            live.discard(call)

        self.responses.add_done_callback(on_end)

    def half_close(self) -> None:
        """Ends the requests: the server then ends the call. Never blocks."""
        if not self.half_closed:
            self.half_closed = True
            self.requests.put(_CLOSE)


def _end_calls(calls: list, grace_s: float) -> bool:
    """Half-closes the calls, waits up to `grace_s` for the server to end them, cancels those
    it has not ended and waits (briefly) for that; whether all have ended."""
    for call in calls:
        call.half_close()
    _wait_ended(calls, grace_s)
    late = [call for call in calls if not call.ended.is_set()]
    for call in late:
        call.responses.cancel()
    return _wait_ended(late, _CANCEL_WAIT_S) and all(call.ended.is_set() for call in calls)


def _wait_ended(calls: list, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    return all([call.ended.wait(max(0.0, deadline - time.monotonic())) for call in calls])


class LockStepStream:
    """StepStream as a call per step: each `send` writes one request and reads its response."""

    _finalizing = staticmethod(sys.is_finalizing)  # bound here: module globals may be gone by then

    def __init__(self, pack: Pack):
        self._pack = pack
        self._call = _StreamCall(pack._client)
        self._interrupted = False

    def send(self, charge_current_a) -> StepResult:
        """One lock-step step."""
        call = self._call
        if call.half_closed:
            if self._interrupted:
                raise BatterySimError(
                    grpc.StatusCode.CANCELLED,
                    "this stream was interrupted between a step's request and its response, and is "
                    "ended; open another with Pack.stream()",
                )
            raise ValueError("send on a closed LockStepStream")
        request = self._pack._request(charge_current_a)
        try:
            call.requests.put(request)
            data = next(call.responses)
        except grpc.RpcError as e:
            raise _raise(e) from None
        except BaseException as e:
            # Interrupted (KeyboardInterrupt) between the request and its response, which
            # would then answer the next send: the stream is ended instead.
            self._interrupted = True
            call.half_close()
            call.responses.cancel()
            # from None: the interrupt alone, not grpc's lock error as its context.
            raise _as_interrupt(e) from None
        return _step_result(data)

    def close(self, timeout: float = _STREAM_GRACE_S) -> None:
        """Ends the stream (the pack stays): half-closes it, waits up to `timeout` s for the
        server to end it and cancels it if it has not. Idempotent."""
        if self._finalizing():
            return
        _end_calls([self._call], timeout)

    def __enter__(self) -> "LockStepStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        # Half-closing is a put on a queue: it neither blocks nor takes a lock grpcio holds.
        call = getattr(self, "_call", None)
        if call is not None and not self._finalizing():
            call.half_close()


TOKEN_ENV = "BATTERY_SIM_TOKEN"
"""The environment variable that holds the client's token when none is given."""


class _CallDetails(
    collections.namedtuple("_CallDetails", ("method", "timeout", "metadata", "credentials", "wait_for_ready", "compression")),
    grpc.ClientCallDetails,
):
    pass


class _Bearer(
    grpc.UnaryUnaryClientInterceptor,
    grpc.UnaryStreamClientInterceptor,
    grpc.StreamUnaryClientInterceptor,
    grpc.StreamStreamClientInterceptor,
):
    """Adds `authorization: Bearer TOKEN` to every call (over TLS or plaintext alike, which
    grpcio's call credentials are not)."""

    def __init__(self, token: str):
        self._header = ("authorization", f"Bearer {token}")

    def _details(self, d):
        metadata = list(d.metadata or []) + [self._header]
        return _CallDetails(d.method, d.timeout, metadata, d.credentials, d.wait_for_ready, d.compression)

    def intercept_unary_unary(self, continuation, details, request):
        return continuation(self._details(details), request)

    def intercept_unary_stream(self, continuation, details, request):
        return continuation(self._details(details), request)

    def intercept_stream_unary(self, continuation, details, requests):
        return continuation(self._details(details), requests)

    def intercept_stream_stream(self, continuation, details, requests):
        return continuation(self._details(details), requests)


def _token(token: Optional[str], token_file: Optional[str]) -> Optional[str]:
    """The token given, else the first line of `token_file`, else $BATTERY_SIM_TOKEN."""
    if token is None and token_file is not None:
        with open(token_file, encoding="utf-8") as f:
            token = f.readline().strip()
        if not token:
            raise ValueError(f"token file {token_file} holds no token")
    if token is None:
        token = os.environ.get(TOKEN_ENV) or None
    return token


class PlantClient:
    """A connection to `battery-sim serve` at `address`: `HOST:PORT` (an `http://` prefix is
    dropped), `https://HOST:PORT` for a server started with `--tls-cert` (trusting the CA
    in the PEM file `tls_ca`, else the system's roots), or `unix:PATH` for a server started
    with `--addr unix:PATH`. For a server started with `--tokens`, the token is `token`, else
    the first line of `token_file`, else the `BATTERY_SIM_TOKEN` environment variable.
    With `delete_packs_on_close`, closing the client (or the process exiting) deletes the
    packs it created and has not deleted; the environments create their clients so."""

    _finalizing = staticmethod(sys.is_finalizing)  # bound here: module globals may be gone by then

    def __init__(
        self,
        address: str = "127.0.0.1:50051",
        max_message_bytes: int = 256 << 20,
        *,
        tls_ca: Optional[str] = None,
        token: Optional[str] = None,
        token_file: Optional[str] = None,
        delete_packs_on_close: bool = False,
    ):
        self._closed = True  # until the channel exists
        tls = address.startswith("https://")
        if tls_ca is not None and not tls:
            raise ValueError(f"tls_ca is given but {address!r} is not https://HOST:PORT (TLS is only over TCP)")
        address = address.removeprefix("http://").removeprefix("https://")
        options = [
            ("grpc.max_receive_message_length", max_message_bytes),
            ("grpc.max_send_message_length", max_message_bytes),
        ]
        if address.startswith("unix:"):
            # grpcio would send the socket path, percent-encoded, as the HTTP/2 :authority,
            # which the server's HTTP/2 stack refuses as malformed (RST_STREAM).
            options.append(("grpc.default_authority", "localhost"))
        if tls:
            root = None
            if tls_ca is not None:
                with open(tls_ca, "rb") as f:
                    root = f.read()
            credentials = grpc.ssl_channel_credentials(root_certificates=root)
            self._channel = grpc.secure_channel(address, credentials, options=options)
        else:
            self._channel = grpc.insecure_channel(address, options=options)
        token = _token(token, token_file)
        if token is not None:
            self._channel = grpc.intercept_channel(self._channel, _Bearer(token))
        self._stub = pb_grpc.PlantServiceStub(self._channel)
        # Step and StepStream carry bytes both ways, read and written by `_wire`.
        self._step = self._channel.unary_unary(f"/{_SERVICE}/Step")
        self._step_stream = self._channel.stream_stream(f"/{_SERVICE}/StepStream")
        self._delete_packs_on_close = delete_packs_on_close
        self._packs: dict = {}  # ids of the packs created and not deleted, in creation order
        self._calls: set = set()  # the StepStream calls that have not ended
        self._lock = threading.Lock()
        self._pid = os.getpid()
        self._closed = False
        _OPEN_CLIENTS.add(self)

    def server_info(self) -> pb.ServerInfo:
        """Version, parameter sets, limits and observation modes of the server."""
        try:
            return self._stub.GetServerInfo(pb.GetServerInfoRequest())
        except grpc.RpcError as e:
            raise _raise(e) from None

    def create_pack(
        self,
        num_cells: int = 1,
        *,
        observation: str = "reduced",
        control_step_s: Optional[float] = None,
        parameter_set: Optional[str] = None,
        parameters_toml: Optional[str] = None,
        parameters_bpx_json: Optional[str] = None,
        model_form: Optional[str] = None,
        soc: Optional[float] = None,
        ocv_v: Optional[float] = None,
        temp_k: Optional[float] = None,
        random_ocv_v: Optional[tuple] = None,
        random_soc: Optional[tuple] = None,
        random_temp_k: Optional[tuple] = None,
        min_current_a: Optional[float] = None,
        max_current_a: Optional[float] = None,
        max_voltage_v: Optional[float] = None,
        max_temp_k: Optional[float] = None,
        soc_target: Optional[float] = None,
        max_steps: Optional[int] = None,
        ambient_temp_k: Optional[float] = None,
        ambient_temp_k_range: Optional[tuple] = None,
        observe_ambient: bool = False,
        min_plating_overpotential_v: Optional[float] = None,
        plating_weight_per_v: Optional[float] = None,
        bms_current_limit: bool = False,
        land_on_soc_target: bool = False,
        auto_reset: bool = False,
        seed: int = 0,
        ageing: Sequence[dict] = (),
        variation: Optional[dict] = None,
        cells_per_string: int = 0,
        string_termination: str = "lowest_soc",
        string_observation: str = "bms",
        coupling_conductance_w_per_k: float = 0.0,
        first_cell_index: Optional[int] = None,
        degradation: Optional[dict] = None,
        lithium_loss_weight_per_ah: Optional[float] = None,
        observe_capacity: bool = False,
    ) -> Pack:
        """Creates a pack; every option not given takes the server's default (the paper's).

        A cell of your own comes as `parameters_toml` (the project's format) or
        `parameters_bpx_json` (the text of a BPX file); `model_form` (`"paper"` or
        `"pybamm-spme"`) chooses the form of the output equations, by default the set's own.

        `ambient_temp_k_range=(lo, hi)` draws each cell's ambient (K) at every reset, and a
        cell without a start temperature starts at it; `observe_ambient` appends the
        ambient to each observation. `min_plating_overpotential_v` (V) enforces a plating
        limit; `plating_weight_per_v` (<= 0) weighs its shortfall in the reward.
        `bms_current_limit` has the server cut each step's charging current to the largest that
        keeps the cells within the limits, as a BMS does (`measurements.current_a`: applied).
        `land_on_soc_target` has a charge's last step carry just the current that lands it on
        `soc_target`, as a charger that stops there does; `measurements.charge_time_s` counts
        that step by its share of the current the server would otherwise have applied.
        `variation` (keys of `CellVariation`: `diffusivity_scale_spread`, ...) spreads the
        cells. `cells_per_string=S` wires the cells in series strings of S (one current per
        string, the worst cell decides; see the proto's `Topology`), ending on the lowest
        (`"lowest_soc"`) or mean (`"mean_soc"`) SOC and observed through a `"bms"` view or
        `"every_cell"`, with `coupling_conductance_w_per_k` (W/K) between neighbours.
        `first_cell_index=k` makes this pack's cell i the global cell k + i with its own
        random streams keyed by (seed, k + i), so that packs of one seed over consecutive
        ranges (on one server or several) draw what one pack over the whole range draws.
        `degradation` makes the cells age (keys of the proto's `Degradation`, e.g.
        `{"sei": "reaction-limited", "plating": "partially-reversible", "acceleration": 100,
        "on_reset": "cycle"}`); the measurements then carry `capacity_ah`, `lithium_lost_ah`
        and the rest, and `lithium_loss_weight_per_ah` (<= 0) weighs the lithium each step loses
        for good (to SEI and dead lithium);
        `observe_capacity` appends each cell's capacity (A h) to its observation, last.
        """
        if observation not in OBSERVATION_MODES:
            raise ValueError(f"observation must be one of {sorted(OBSERVATION_MODES)}, got {observation!r}")
        req = pb.CreatePackRequest(
            num_cells=num_cells,
            observation=OBSERVATION_MODES[observation],
            auto_reset=auto_reset,
            observe_ambient=observe_ambient,
            observe_capacity=observe_capacity,
            land_on_soc_target=land_on_soc_target,
            seed=seed,
            ageing=[pb.Ageing(**a) for a in ageing],
        )
        if variation is not None:
            req.variation.CopyFrom(pb.CellVariation(**variation))
        if cells_per_string or coupling_conductance_w_per_k:
            req.topology.CopyFrom(
                pb.Topology(
                    cells_per_string=cells_per_string,
                    termination=STRING_TERMINATIONS[string_termination],
                    string_observation=STRING_OBSERVATIONS[string_observation],
                    coupling_conductance_w_per_k=coupling_conductance_w_per_k,
                )
            )
        if parameter_set is not None:
            req.parameter_set = parameter_set
        if parameters_toml is not None:
            req.parameters_toml = parameters_toml
        if parameters_bpx_json is not None:
            req.parameters_bpx_json = parameters_bpx_json
        if model_form is not None:
            if model_form not in MODEL_FORMS:
                raise ValueError(f"model_form must be one of {sorted(MODEL_FORMS)}, got {model_form!r}")
            req.model_form = MODEL_FORMS[model_form]
        init = _initial(soc, ocv_v, temp_k, random_ocv_v, random_soc, random_temp_k)
        if init is not None:
            req.initial.CopyFrom(init)
        for field, value in (
            ("control_step_s", control_step_s),
            ("soc_target", soc_target),
            ("max_steps", max_steps),
            ("ambient_temp_k", ambient_temp_k),
            ("first_cell_index", first_cell_index),
        ):
            if value is not None:
                setattr(req, field, value)
        if min_current_a is not None:
            req.current_limits.min_current_a = min_current_a
        if max_current_a is not None:
            req.current_limits.max_current_a = max_current_a
        if max_voltage_v is not None:
            req.constraints.max_voltage_v = max_voltage_v
        if max_temp_k is not None:
            req.constraints.max_temp_k = max_temp_k
        if min_plating_overpotential_v is not None:
            req.constraints.min_plating_overpotential_v = min_plating_overpotential_v
        if bms_current_limit:
            req.constraints.bms_current_limit = True
        if plating_weight_per_v is not None:
            req.reward.plating_weight_per_v = plating_weight_per_v
        if lithium_loss_weight_per_ah is not None:
            req.reward.lithium_loss_weight_per_ah = lithium_loss_weight_per_ah
        if degradation is not None:
            req.degradation.CopyFrom(_degradation(degradation))
        if ambient_temp_k_range is not None:
            req.ambient_temp_k_range.CopyFrom(pb.Range(min=ambient_temp_k_range[0], max=ambient_temp_k_range[1]))
        try:
            pack = Pack(self, self._stub.CreatePack(req))
        except grpc.RpcError as e:
            raise _raise(e) from None
        self._packs[pack.id] = None
        return pack

    def _delete_pack(self, pack_id: str, timeout: Optional[float]) -> None:
        try:
            self._stub.DeletePack(pb.DeletePackRequest(pack_id=pack_id), timeout=timeout)
        except grpc.RpcError as e:
            if e.code() == grpc.StatusCode.NOT_FOUND:
                self._packs.pop(pack_id, None)
            raise _raise(e) from None
        self._packs.pop(pack_id, None)

    @property
    def closed(self) -> bool:
        """Whether `close` has been called."""
        return self._closed

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Closes the connection: ends the client's streams, deletes its packs if it was made
        with `delete_packs_on_close`, then closes the channel; it waits `timeout` s at most
        (a stream or a pack the server has not answered for by then is left to it).
        Idempotent."""
        if self._finalizing():  # before any lookup of the module's globals
            self._closed = True
            return
        _close_clients([self], timeout)

    def _take_close(self) -> bool:
        """Marks the client closed; whether it was open (and so is this caller's to close)."""
        with self._lock:
            was_open, self._closed = not self._closed, True
        return was_open

    def __enter__(self) -> "PlantClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        # Garbage collection, not finalization (see the module's docstring), and not the
        # copy of a client in a forked child: the packs are the parent's.
        if not getattr(self, "_closed", True) and not self._finalizing() and self._pid == os.getpid():
            self.close()


# The clients not closed yet, closed at exit (`_close_at_exit`); not those of a forked parent.
_OPEN_CLIENTS: "weakref.WeakSet[PlantClient]" = weakref.WeakSet()
os.register_at_fork(after_in_child=_OPEN_CLIENTS.clear)


def _close_clients(clients: list, timeout: float) -> None:
    """Closes the open ones of `clients` in three steps, each bounded: their streams end (all
    at once), their packs are deleted (those that own them), their channels close (those
    whose streams have ended: closing a channel waits for its calls to end, on grpcio's
    channel thread)."""
    clients = [c for c in clients if c._take_close()]
    if not clients or sys.is_finalizing():
        return  # grpcio's threads are gone: a wait for them would be a wait forever
    deadline = time.monotonic() + timeout
    calls = {c: list(c._calls) for c in clients}
    _end_calls([call for cs in calls.values() for call in cs], min(_STREAM_GRACE_S, timeout))
    for c in clients:
        if c._delete_packs_on_close:
            for pack_id in list(c._packs):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                try:
                    c._delete_pack(pack_id, left)
                except BatterySimError:  # the server is gone, or did not answer in time
                    pass
        if all(call.ended.is_set() for call in calls[c]):
            c._channel.close()


@atexit.register
def _close_at_exit() -> None:
    """Closes the clients left open, while grpcio's threads still run (atexit hooks run
    before the interpreter finalizes), within one `CLOSE_TIMEOUT_S` for them all."""
    _close_clients(list(_OPEN_CLIENTS), CLOSE_TIMEOUT_S)
