"""Every wire message of the WMM services, with its encoder and validating decoder.

One module is the contract a real robot bridge must meet (docs/services.md). A payload is
a msgpack map::

    {"v": SCHEMA_VERSION, "type": <tag>, "tick": int, "t": float [s], "stamp_ns": int,
     "src": str, <array field>: [shape (list of int), data (bin)], <scalar field>: ...}

- ``tick``: the control tick the message belongs to (tick k <-> sim time k * dt).
- ``t``: sim time (lockstep) or plant time (real time) of that tick [s].
- ``stamp_ns``: the sender's wall clock (``time.time_ns()``) at publication [ns]; used
  for message ages and hop latency only, never for control.
- arrays: little-endian IEEE-754 float64, C order, with their shape.

`decode` validates schema version, type tag, every field's presence and type, array
shape and dtype, and finiteness; any violation raises `MessageError` naming the message,
the field and the rule (another contract version: `VersionError`, naming both versions).
Callers (services.host) drop, count and log such messages.

The contract is versioned (docs/bridge.md, "Contract versions"): `SCHEMA_VERSION` is one
integer, raised for every change a sender of the previous version cannot meet. A field
added later without raising it is declared optional, with the value receivers use when a
sender leaves it out, in its message's definition (`Message.OPTIONAL`); only a field with
a safe default may be added that way.

All arrays of a decoded or made message are read-only, so the same message object can
be shared by nodes in one process exactly as if it had crossed the wire.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, make_dataclass
from typing import Any, ClassVar, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

from vdc_core.signals import (
    ROBOT_STATE_ARRAYS,
    TRUE_STATE_ARRAYS,
    RobotState,
    TrueState,
    Vec4,
    Vec6,
    Vec7,
    array_fields,
)

SCHEMA_VERSION = 2  # the contract version `v`; what each version changed: docs/bridge.md, "Contract versions"
CHANGES_DOC = 'docs/bridge.md, section "Contract versions"'
_HEADER = ("tick", "t", "stamp_ns", "src")

_F8 = np.dtype("<f8")


class MessageError(ValueError):
    """A payload that is not a valid message (the text names message, field and rule)."""


class VersionError(MessageError):
    """A message of another contract version: the text names both versions and the change
    list, `sender` who sent it (receivers log the first one per stream and sender only).

    Attributes:
        got: the payload's ``v`` (None: it has none); mtype, src: its ``type`` and ``src``
            as sent ("?" when not a string).
    """

    def __init__(self, got: Any, mtype: Any, src: Any) -> None:
        self.got = got
        self.mtype = mtype if isinstance(mtype, str) else "?"
        self.src = src if isinstance(src, str) else "?"
        version = "no contract version (no `v`)" if got is None else f"contract version {got!r}"
        super().__init__(f"{self.mtype} from {self.src!r} refused: {version}, this node speaks version "
                         f"{SCHEMA_VERSION}; what changed: {CHANGES_DOC}")

    @property
    def sender(self) -> str:
        """Who sent it, with its version: one log line per stream and sender."""
        return f"{self.mtype}/{self.src}/v{self.got!r}"


def _ro(a: Any, name: str = "") -> np.ndarray:
    """Copy into a contiguous read-only float64 array."""
    arr = np.array(a, dtype=_F8, copy=True, order="C")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Message:
    """Header shared by every message.

    Attributes:
        tick: control tick index (may be -1 for the initial velocity element).
        t: sim/plant time of the tick [s].
        stamp_ns: sender wall clock at publication [ns].
        src: name of the producing node.
    """

    TYPE: ClassVar[str] = ""
    # Fields a sender of this contract version may leave out, each with the value receivers
    # use then (an array: the list of its values): a field added after its version came out.
    # Only a field whose default is safe for every consumer may be optional; any other change
    # raises SCHEMA_VERSION (docs/bridge.md, "Contract versions").
    OPTIONAL: ClassVar[dict[str, Any]] = {}
    # Derived from the field annotations of each message class (`__init_subclass__`):
    ARRAYS: ClassVar[dict[str, tuple[int, ...]]] = {}  # Annotated[np.ndarray, shape] fields
    SCALARS: ClassVar[dict[str, type | tuple[type, ...]]] = {}  # str / bool / float / dict fields
    DEFAULTS: ClassVar[dict[str, Any]] = {}  # OPTIONAL as decoded values (arrays read-only float64)

    tick: int
    t: float
    stamp_ns: int = 0
    src: str = ""

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if "TYPE" in cls.__dict__:
            cls._derive_schema()

    @classmethod
    def _derive_schema(cls) -> None:
        """Wire fields from the annotations: arrays by shape, scalars by type (header excluded)."""
        hints = get_type_hints(cls, include_extras=True)
        arrays: dict[str, tuple[int, ...]] = {}
        scalars: dict[str, type | tuple[type, ...]] = {}
        for name, h in hints.items():
            if name in _HEADER or get_origin(h) is ClassVar or name == "arrays":
                continue
            if get_origin(h) is not None and get_args(h)[0] is np.ndarray:
                arrays[name] = tuple(get_args(h)[1])
            elif h is float:
                scalars[name] = (float, int)
            elif h in (str, bool, int, dict):
                scalars[name] = h
            else:
                raise TypeError(f"{cls.__name__}.{name}: no wire form for {h!r}")
        cls.ARRAYS, cls.SCALARS = arrays, scalars
        defaults: dict[str, Any] = {}
        for name, value in cls.OPTIONAL.items():
            if name in arrays:
                arr = _ro(value)
                if arr.shape != arrays[name] or not np.isfinite(arr).all():
                    raise TypeError(f"{cls.__name__}.{name}: default {value!r} is not a finite array of shape "
                                    f"{arrays[name]}")
                defaults[name] = arr
            elif name in scalars and isinstance(value, scalars[name]):
                defaults[name] = value
            else:
                raise TypeError(f"{cls.__name__}.{name}: optional, but no such field of that type")
        cls.DEFAULTS = defaults

    @classmethod
    def make(cls, tick: int, t: float, src: str = "", **values: Any):
        """Build a message, copying arrays into read-only float64 (no validation); an
        optional field left out gets its default (Message.OPTIONAL).

        When every array field is given as a float64 array of its (1-D) schema shape (what
        the nodes publish), the copies are one read-only buffer with a view per field."""
        flat = _FLAT.get(cls)
        if flat is not None and len(values) == len(flat):
            parts = []
            for name, shape in flat:
                v = values.get(name)
                if type(v) is not np.ndarray or v.dtype != _F8 or v.shape != shape:
                    break
                parts.append(v.tobytes())  # C order, little-endian float64: a copy
            else:
                return _views(cls, int(tick), float(t), src, np.frombuffer(b"".join(parts), _F8))
        for name in cls.ARRAYS:
            values[name] = _ro(values[name]) if name in values or name not in cls.DEFAULTS else cls.DEFAULTS[name]
        if not cls.SCALARS and len(values) == len(cls.ARRAYS) and cls in _PLAIN_INIT:  # every field given
            return _filled(cls, int(tick), float(t), 0, src, values)
        return cls(tick=int(tick), t=float(t), stamp_ns=0, src=src, **values)

    @classmethod
    def from_flat(cls, tick: int, t: float, src: str, flat: np.ndarray):
        """Build a message of a class with 1-D array fields only from one float64 vector
        holding every field in ARRAYS order (a plant's state vector): one read-only copy,
        each field a view of its slice. Same message as `make` with the slices."""
        if cls not in _FLAT or type(flat) is not np.ndarray or flat.dtype != _F8 or flat.shape != (_FLAT_N[cls],):
            raise ValueError(f"{cls.__name__}.from_flat: expected a float64 vector of {_FLAT_N.get(cls)} values "
                             f"in ARRAYS order")
        return _views(cls, int(tick), float(t), src, np.frombuffer(flat.tobytes(), _F8))


def _views(cls: type[Message], tick: int, t: float, src: str, buf: np.ndarray) -> Message:
    """The message of a _FLAT class whose array fields are the consecutive slices of the
    read-only float64 vector `buf` (views: read-only too)."""
    msg = object.__new__(cls)
    d = msg.__dict__
    d["tick"], d["t"], d["stamp_ns"], d["src"] = tick, t, 0, src
    sl = _SLICES[cls]
    if sl is None:  # one field: the vector itself
        d[_FLAT[cls][0][0]] = buf
    else:
        for name, s in sl:
            d[name] = buf[s]
    return msg


def _filled(cls: type[Message], tick: int, t: float, stamp_ns: int, src: str, values: dict[str, Any]) -> Message:
    """A frozen message with every field set at once: the frozen __init__'s per-field
    object.__setattr__ skipped (make and decode, for the classes in _PLAIN_INIT)."""
    msg = object.__new__(cls)
    msg.__dict__.update(tick=tick, t=t, stamp_ns=stamp_ns, src=src, **values)
    return msg


# ---------------------------------------------------------------------------- control streams


def _record_message(record: type, name: str, tag: str, doc: str, optional: dict[str, Any] | None = None,
                    **namespace: Any) -> type[Message]:
    """The wire form of a vdc_core.signals record: the header plus its array fields
    (`optional`: Message.OPTIONAL)."""
    hints = get_type_hints(record, include_extras=True)
    cls = make_dataclass(name, [(n, hints[n], field(default=None)) for n in array_fields(record)],
                         bases=(Message,), frozen=True,
                         namespace={"TYPE": tag, "__module__": __name__, "OPTIONAL": dict(optional or {}),
                                    **namespace})
    cls.__doc__ = doc
    return cls


# The sensors' state; `phi` / `dphi` / `q_est` are RobotState's documented readings and estimate.
# pose_stamp came after version 1's first text: optional, default -1 = "no localisation fix",
# on which every consumer (vdc_core.controllers and the baselines' estimate()) ignores `pose`
# and runs on wheel odometry from the scenario's start pose, as the simulated plant without
# localisation does (plant_sim.noise.LOCALISATION_HZ = 0, the default).
PlantState = _record_message(
    RobotState, "PlantState", "plant_state",
    "Plant (or robot bridge) state at one tick, key ``plant/state``: the arrays of "
    "vdc_core.signals.RobotState (names, shapes, units and frames declared there).",
    optional={"pose_stamp": [-1.0]},
    phi=RobotState.phi, dphi=RobotState.dphi, q_est=RobotState.q_est)
assert PlantState.ARRAYS == ROBOT_STATE_ARRAYS
# The exact state, for scoring only (the simulated plant publishes it; no controller reads it).
PlantTruth = _record_message(
    TrueState, "PlantTruth", "plant_truth",
    "The simulated plant's exact state at one tick, key ``sim/truth``: the arrays of "
    "vdc_core.signals.TrueState. For scoring and displays; no controller subscribes to it.")
assert PlantTruth.ARRAYS == TRUE_STATE_ARRAYS


@dataclass(frozen=True)
class ArmTorque(Message):
    """Arm motor torque commands for tick k [N m], key ``cmd/arm/torque``."""

    TYPE: ClassVar[str] = "arm_torque"
    tau: Vec7 = None  # type: ignore[assignment]


@dataclass(frozen=True)
class WheelTorque(Message):
    """Required wheel torques tau_mp (eq. 46) [N m], key ``cmd/wheels/torque``."""

    TYPE: ClassVar[str] = "wheel_torque"
    tau: Vec4 = None  # type: ignore[assignment]


@dataclass(frozen=True)
class WheelVelocity(Message):
    """Wheel spin-rate commands [rad/s] (fl, fr, bl, br), key ``cmd/wheels/velocity``."""

    TYPE: ClassVar[str] = "wheel_velocity"
    omega: Vec4 = None  # type: ignore[assignment]


@dataclass(frozen=True)
class VelocityElementMsg(Message):
    """Velocity element at P_p (platform -> arm), key ``vcp/Pp/velocity``.

    V, V_r, dV_r: actual/required twist of P_p in P_p axes and dV_r/dt, (6,) [v; w];
    q_r, dq_r, ddq_r: required arm joint positions, rates, accelerations, (7,).
    """

    TYPE: ClassVar[str] = "velocity_element"
    V: Vec6 = None  # type: ignore[assignment]
    V_r: Vec6 = None  # type: ignore[assignment]
    dV_r: Vec6 = None  # type: ignore[assignment]
    q_r: Vec7 = None  # type: ignore[assignment]
    dq_r: Vec7 = None  # type: ignore[assignment]
    ddq_r: Vec7 = None  # type: ignore[assignment]


@dataclass(frozen=True)
class ForceElementMsg(Message):
    """Force element at P_p (arm -> platform): required force F_r_Pp [f; m], key ``vcp/Pp/force``."""

    TYPE: ClassVar[str] = "force_element"
    F_r: Vec6 = None  # type: ignore[assignment]


# ---------------------------------------------------------------------------- side streams


@dataclass(frozen=True)
class Telemetry(Message):
    """Decimated node telemetry, key ``telemetry/<node>``: named float64 arrays of any shape."""

    TYPE: ClassVar[str] = "telemetry"
    node: str = ""
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class GainsUpdate(Message):
    """A gain update request, key ``config/<node>/gains`` (values: number or list of numbers)."""

    TYPE: ClassVar[str] = "gains_update"
    node: str = ""
    request_id: str = ""
    gains: dict = field(default_factory=dict)


@dataclass(frozen=True)
class GainsAck(Message):
    """The node's answer to a gain update (or the active set), key ``config/<node>/gains/ack``."""

    TYPE: ClassVar[str] = "gains_ack"
    node: str = ""
    request_id: str = ""
    ok: bool = True
    error: str = ""
    gains: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RunControl(Message):
    """Run control, key ``ctl/run``: command is one of RUN_COMMANDS, arg its argument.

    stop: end the run (every node exits); pause / resume: freeze and continue the clock
    master between ticks; estop: latch the plant's safe stop (wheels to zero, arm held)
    until ``reset``; reset: release a latched safe stop; restart: every node goes back to
    the scenario's initial state (arg: optional trajectory name to run from there).
    """

    TYPE: ClassVar[str] = "run_control"
    RUN_COMMANDS: ClassVar[tuple[str, ...]] = ("stop", "pause", "resume", "estop", "reset", "restart")
    command: str = "stop"
    arg: str = ""


@dataclass(frozen=True)
class NodeStatus(Message):
    """A node's status (queryable ``status/<node>``): rate [Hz], counters, mode, pid, host,
    and whether the plant is a simulator (`wmm bridge check` moves anything else only once
    confirmed)."""

    TYPE: ClassVar[str] = "node_status"
    # simulator came after version 1's first text: optional, default False = "a robot", the
    # safe reading (the check then asks before it moves it).
    OPTIONAL: ClassVar[dict[str, Any]] = {"simulator": False}
    node: str = ""
    mode: str = ""
    rate_hz: float = 0.0
    pid: int = 0
    host: str = ""
    counters: dict = field(default_factory=dict)
    simulator: bool = False


MESSAGE_TYPES: dict[str, type[Message]] = {
    m.TYPE: m
    for m in (
        PlantState,
        PlantTruth,
        ArmTorque,
        WheelTorque,
        WheelVelocity,
        VelocityElementMsg,
        ForceElementMsg,
        Telemetry,
        GainsUpdate,
        GainsAck,
        RunControl,
        NodeStatus,
    )
}

# Per schema shape: the shape as msgpack returns it and the byte count (decode fast path).
_SHAPES = {sh for m in MESSAGE_TYPES.values() for sh in m.ARRAYS.values() if sh is not None}
_SHAPE_LISTS = {sh: list(sh) for sh in _SHAPES}
_NBYTES = {sh: 8 * math.prod(sh) for sh in _SHAPES}
# Types whose fields are exactly the header, ARRAYS and SCALARS, with no __post_init__: decode
# sets every one, so it may fill the instance's __dict__ as the generated __init__ would.
_PLAIN_INIT = frozenset(
    m for m in MESSAGE_TYPES.values()
    if m is not Telemetry and not hasattr(m, "__post_init__")
    and sorted(f.name for f in fields(m)) == sorted([*_HEADER, *m.ARRAYS, *m.SCALARS]))
# Plain types with 1-D array fields only (the control streams): `make` and `from_flat` put
# their arrays in one read-only buffer. Per type: ((name, shape), ...) in ARRAYS order, the
# field slices of that buffer (None for a single field: the buffer itself) and its length.
_FLAT = {m: tuple(m.ARRAYS.items()) for m in _PLAIN_INIT
         if m.ARRAYS and not m.SCALARS and all(len(sh) == 1 for sh in m.ARRAYS.values())}
_FLAT_N = {m: sum(sh[0] for _, sh in f) for m, f in _FLAT.items()}


def _field_slices(arrays: tuple[tuple[str, tuple[int, ...]], ...]) -> tuple[tuple[str, slice], ...] | None:
    out, i = [], 0
    for name, (n,) in arrays:
        out.append((name, slice(i, i + n)))
        i += n
    return tuple(out) if len(out) > 1 else None


_SLICES = {m: _field_slices(f) for m, f in _FLAT.items()}
# decode's fast path for the _FLAT types (the per-tick streams): the keys as `encode` writes
# them, and per array its shape as msgpack returns it and its byte count.
_FAST_DECODE = {m.TYPE: (m, ("v", "type", *_HEADER, *m.ARRAYS), tuple((_SHAPE_LISTS[sh], _NBYTES[sh]) for _, sh in f))
                for m, f in _FLAT.items()}


# ---------------------------------------------------------------------------- encode / decode


def _pack_array(a: np.ndarray) -> list:
    if type(a) is not np.ndarray or a.dtype != _F8 or not a.flags.c_contiguous:  # made arrays already are
        a = np.ascontiguousarray(a, dtype=_F8)
    return [list(a.shape), a.tobytes()]


def encode(msg: Message, stamp_ns: int | None = None) -> bytes:
    """Serialize a message to its msgpack payload.

    Args:
        msg: any message of MESSAGE_TYPES.
        stamp_ns: wall-clock stamp to write [ns]; default ``time.time_ns()`` now.
    """
    d: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "type": msg.TYPE,
        "tick": msg.tick,
        "t": msg.t,
        "stamp_ns": time.time_ns() if stamp_ns is None else stamp_ns,
        "src": msg.src,
    }
    for name in msg.ARRAYS:
        d[name] = _pack_array(getattr(msg, name))
    for name in msg.SCALARS:
        d[name] = getattr(msg, name)
    if isinstance(msg, Telemetry):
        d["arrays"] = {k: _pack_array(v) for k, v in msg.arrays.items()}
    return msgpack.packb(d, use_bin_type=True)


def _decode_flat(d: dict, cls: type[Message], wire_keys: tuple[str, ...], arrays: tuple) -> Message | None:
    """The message of a well-formed payload of a _FLAT type, exactly as the checks below
    would build it (views of one read-only buffer); None for anything else, which then takes
    those checks and their error messages."""
    if tuple(d) != wire_keys:
        return None
    v, tick, t, stamp, src = d["v"], d["tick"], d["t"], d["stamp_ns"], d["src"]
    if (type(v) is not int or v != SCHEMA_VERSION or type(tick) is not int or type(stamp) is not int
            or type(src) is not str or not ((type(t) is float or type(t) is int) and math.isfinite(t))):
        return None
    chunks = []
    for name, (shape, nbytes) in zip(wire_keys[6:], arrays, strict=True):
        raw = d[name]
        if (type(raw) is not list or len(raw) != 2 or raw[0] != shape or type(raw[1]) is not bytes
                or len(raw[1]) != nbytes):
            return None
        chunks.append(raw[1])
    flat = np.frombuffer(chunks[0] if len(chunks) == 1 else b"".join(chunks), dtype=_F8)
    if not _all_finite(flat):
        return None
    msg = _views(cls, tick, float(t), src, flat)
    msg.__dict__["stamp_ns"] = stamp
    return msg


def _all_finite(flat: np.ndarray) -> bool:
    """Every value of a float64 vector finite, at a third of np.isfinite(x).all()'s cost on
    the per-tick messages: x . (1e-300, ...) is finite exactly when every x is. A finite x
    contributes at most 1.8e8 (no overflow, and no floating-point warning); an inf stays
    inf and a NaN stays NaN (an array holding both +inf and -inf makes numpy warn once)."""
    n = flat.size
    tiny = _TINY.get(n)
    if tiny is None:
        tiny = np.full(n, 1e-300)
        if n <= 4096:  # the schema's sizes and telemetry's: a few dozen vectors in all
            _TINY[n] = tiny
    return math.isfinite(flat.dot(tiny))


_TINY: dict[int, np.ndarray] = {}


def _unpack_array(mtype: str, name: str, raw: Any, shape: tuple[int, ...] | None) -> np.ndarray:
    if not (isinstance(raw, (list, tuple)) and len(raw) == 2):
        raise MessageError(f"{mtype}.{name}: expected [shape, data], got {type(raw).__name__}")
    rshape, data = raw
    if not isinstance(data, (bytes, bytearray)):
        raise MessageError(f"{mtype}.{name}: data must be bin (little-endian float64), got {type(data).__name__}")
    if not isinstance(rshape, (list, tuple)) or not all(isinstance(s, int) and s >= 0 for s in rshape):
        raise MessageError(f"{mtype}.{name}: shape must be a list of non-negative ints, got {rshape!r}")
    rshape = tuple(rshape)
    if shape is not None and rshape != shape:
        raise MessageError(f"{mtype}.{name}: expected shape {shape}, got {rshape}")
    n = math.prod(rshape)
    if len(data) != 8 * n:
        raise MessageError(f"{mtype}.{name}: {len(data)} bytes do not hold float64 of shape {rshape} ({8 * n} bytes)")
    arr = np.frombuffer(data, dtype=_F8).reshape(rshape)
    return arr


def decode(payload: bytes | bytearray | memoryview, expect: type[Message] | None = None) -> Message:
    """Parse and validate a payload.

    Args:
        payload: msgpack bytes.
        expect: the message class required on this key (None: any known type).

    Returns:
        The message, arrays read-only float64 of the schema's shapes, all finite.

    Raises:
        MessageError: on any violation, naming the message, field and broken rule.
    """
    try:
        d = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several types
        raise MessageError(f"payload is not msgpack: {exc}") from None
    if type(d) is dict and type(d.get("type")) is str:
        fast = _FAST_DECODE.get(d["type"])
        if fast is not None and (expect is None or fast[0] is expect):
            msg = _decode_flat(d, *fast)
            if msg is not None:
                return msg
    if not isinstance(d, dict):
        raise MessageError(f"payload must be a msgpack map, got {type(d).__name__}")
    v = d.get("v")
    if v != SCHEMA_VERSION or isinstance(v, bool):
        raise VersionError(v, d.get("type"), d.get("src"))
    mtype = d.get("type")
    cls = MESSAGE_TYPES.get(mtype) if type(mtype) is str else None  # a list or map is no type (nor hashable)
    if cls is None:
        raise MessageError(f"unknown message type {mtype!r}; valid: {', '.join(MESSAGE_TYPES)}")
    if expect is not None and cls is not expect:
        raise MessageError(f"expected message type {expect.TYPE!r} on this key, got {mtype!r}")
    tick, t, stamp, src = (d.get(k) for k in _HEADER)
    if not isinstance(tick, int) or isinstance(tick, bool):
        raise MessageError(f"{mtype}.tick: expected int, got {type(tick).__name__}")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise MessageError(f"{mtype}.t: expected a finite number, got {t!r}")
    if not isinstance(stamp, int) or isinstance(stamp, bool):
        raise MessageError(f"{mtype}.stamp_ns: expected int, got {type(stamp).__name__}")
    if not isinstance(src, str):
        raise MessageError(f"{mtype}.src: expected str, got {type(src).__name__}")
    values: dict[str, Any] = {}
    chunks: list[bytes] = []  # the well-formed arrays' bytes, read below as one buffer
    fast: list[tuple[str, tuple[int, ...], int]] = []
    slow: list[np.ndarray] = []  # arrays that took the detailed checks
    for name, shape in cls.ARRAYS.items():
        raw = d.get(name)
        if raw is None and name not in d:
            if name not in cls.DEFAULTS:
                raise MessageError(f"{mtype}.{name}: missing")
            values[name] = cls.DEFAULTS[name]  # an optional field left out (Message.OPTIONAL); finite
            continue
        # fast path for the well-formed case; anything else gets the detailed checks
        if (shape is not None and type(raw) is list and len(raw) == 2 and type(raw[1]) is bytes
                and raw[0] == _SHAPE_LISTS[shape] and len(raw[1]) == _NBYTES[shape]):
            chunks.append(raw[1])
            fast.append((name, shape, _NBYTES[shape] // 8))
            values[name] = None  # keeps the field order
        else:
            values[name] = arr = _unpack_array(mtype, name, raw, shape)
            slow.append(arr)
    finite = True
    if chunks:  # one read-only float64 buffer; each field a view of its slice (one finiteness test)
        flat = np.frombuffer(chunks[0] if len(chunks) == 1 else b"".join(chunks), dtype=_F8)
        finite = _all_finite(flat)
        if len(fast) == 1:
            name, shape, _ = fast[0]
            values[name] = flat if len(shape) == 1 else flat.reshape(shape)
        else:
            off = 0
            for name, shape, n in fast:
                view = flat[off:off + n]
                values[name] = view if len(shape) == 1 else view.reshape(shape)
                off += n
    if slow:
        finite = finite and all(a.size == 0 or np.isfinite(a).all() for a in slow)
    for name, typ in cls.SCALARS.items():
        if name not in d:
            if name not in cls.DEFAULTS:
                raise MessageError(f"{mtype}.{name}: missing")
            values[name] = cls.DEFAULTS[name]
            continue
        val = d[name]
        if not isinstance(val, typ) or (typ is not bool and isinstance(val, bool)):
            raise MessageError(f"{mtype}.{name}: expected {typ}, got {type(val).__name__}")
        values[name] = val
    if cls is Telemetry:
        raw = d.get("arrays")
        if not isinstance(raw, dict):
            raise MessageError(f"{mtype}.arrays: expected a map of name -> array")
        values["arrays"] = {str(k): _unpack_array(mtype, f"arrays.{k}", a, None) for k, a in raw.items()}
    if cls is GainsUpdate or cls is GainsAck:
        _check_gains(mtype, values["gains"])
    if cls is RunControl and values["command"] not in RunControl.RUN_COMMANDS:
        raise MessageError(f"{mtype}.command: {values['command']!r} not one of {RunControl.RUN_COMMANDS}")
    if cls is Telemetry:
        arrays = list(values["arrays"].values())
        if arrays:
            flat = np.frombuffer(b"".join([a.tobytes() for a in arrays]), dtype=_F8)
            finite = _all_finite(flat)
    if not finite:
        names = list(cls.ARRAYS or values.get("arrays", {}))
        arrays = list(values["arrays"].values()) if cls is Telemetry else [values[n] for n in cls.ARRAYS]
        bad = [n for n, a in zip(names, arrays, strict=True) if not np.isfinite(a).all()]
        raise MessageError(f"{mtype}: non-finite values in {', '.join(bad)}")
    if cls in _PLAIN_INIT:  # every field is set here
        return _filled(cls, tick, float(t), stamp, src, values)
    return cls(tick=tick, t=float(t), stamp_ns=stamp, src=src, **values)


def _check_gains(mtype: str, gains: dict) -> None:
    for k, val in gains.items():
        if not isinstance(k, str):
            raise MessageError(f"{mtype}.gains: keys must be str, got {k!r}")
        vals = val if isinstance(val, list) else [val]
        for x in vals:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise MessageError(f"{mtype}.gains.{k}: expected finite number(s), got {val!r}")

