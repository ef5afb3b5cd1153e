"""Every wire message round-trips bit-exactly; malformed payloads are rejected clearly."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import msgpack
import numpy as np
import pytest

from services import keys
from services.messages import (
    _FAST_DECODE,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ArmTorque,
    GainsAck,
    GainsUpdate,
    Message,
    MessageError,
    NodeStatus,
    PlantState,
    RunControl,
    Telemetry,
    VersionError,
    WheelTorque,
    _all_finite,
    decode,
    encode,
)
from tests.services.wire import OMIT, tampered
from vdc_core.signals import Vec4

RNG = np.random.default_rng(0)


def sample(cls: type[Message]) -> Message:
    """A message of `cls` with random arrays of the schema's shapes."""
    arrays = {n: RNG.standard_normal(s) for n, s in cls.ARRAYS.items()}
    if cls is Telemetry:
        return Telemetry(tick=5, t=0.005, src="arm", node="arm",
                         arrays={"a": RNG.standard_normal(3), "m": RNG.standard_normal((2, 4)), "s": np.array([1.0])})
    if cls is GainsUpdate:
        return GainsUpdate(tick=0, t=0.0, src="dash", node="arm", request_id="r1", gains={"k": 2.0, "v": [1.0, 2]})
    if cls is GainsAck:
        return GainsAck(tick=0, t=0.0, src="arm", node="arm", request_id="r1", ok=False, error="k > 10",
                        gains={"k": 1.5})
    if cls is RunControl:
        return RunControl(tick=3, t=0.003, src="plant", command="stop")
    if cls is NodeStatus:
        return NodeStatus(tick=9, t=0.009, src="arm", node="arm", mode="lockstep", rate_hz=999.5, pid=12,
                          host="h", counters={"steps": 9})
    return cls.make(-1 if cls.TYPE == "velocity_element" else 7, 0.007, "src", **arrays)


def equal(a: Message, b: Message) -> bool:
    if type(a) is not type(b) or (a.tick, a.t, a.src) != (b.tick, b.t, b.src):
        return False
    for n in a.ARRAYS:
        x, y = getattr(a, n), getattr(b, n)
        if x.shape != y.shape or x.tobytes() != y.tobytes():
            return False
    for n in a.SCALARS:
        if getattr(a, n) != getattr(b, n):
            return False
    if isinstance(a, Telemetry):
        return a.arrays.keys() == b.arrays.keys() and all(
            a.arrays[k].tobytes() == b.arrays[k].tobytes() and a.arrays[k].shape == b.arrays[k].shape for k in a.arrays)
    return True


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=list(MESSAGE_TYPES))
def test_round_trip(cls):
    m = sample(cls)
    payload = encode(m, stamp_ns=123)
    out = decode(payload, cls)
    assert equal(m, out)
    assert out.stamp_ns == 123
    assert decode(payload).TYPE == cls.TYPE  # without an expected type too
    for n in cls.ARRAYS:
        assert getattr(out, n).dtype == np.float64 and not getattr(out, n).flags.writeable


def test_round_trip_is_bit_exact_for_awkward_floats():
    vals = np.array([5e-324, -0.0, 1e308, math.pi, np.nextafter(1.0, 2.0), -1.0 / 3.0, 2.0**-1074])
    m = WheelTorque.make(1, 0.001, "p", tau=vals[:4])
    assert decode(encode(m)).tau.tobytes() == vals[:4].tobytes()


def test_every_stream_has_a_type():
    for s in keys.CONTROL_STREAMS:
        assert keys.stream_type(s).TYPE in MESSAGE_TYPES


def _raw(cls=PlantState, **changes):
    return tampered(sample(cls), **changes)


def _arr(a):
    a = np.asarray(a, dtype="<f8")
    return [list(a.shape), a.tobytes()]


BAD = {
    "not msgpack": (b"\xc1\xff\x00garbage", "not msgpack"),
    "not a map": (msgpack.packb([1, 2, 3]), "msgpack map"),
    "version": (_raw(v=SCHEMA_VERSION + 1), f"contract version {SCHEMA_VERSION + 1}, this node speaks version"),
    "no version": (_raw(v=OMIT), "no contract version"),
    "version true": (_raw(v=True), "contract version True"),
    "unknown type": (_raw(type="nope"), "unknown message type"),
    "wrong type for key": (_raw(WheelTorque), "expected message type"),
    "tick not int": (_raw(tick=1.5), "tick"),
    "t not finite": (_raw(t=float("nan")), ".t"),
    "missing field": (_raw(theta=OMIT), "plant_state.theta: missing"),
    "wrong shape": (_raw(theta=_arr(np.zeros(6))), "expected shape (7,)"),
    "wrong dtype/size": (_raw(theta=[[7], np.zeros(7, dtype="<f4").tobytes()]), "do not hold float64"),
    "data not bytes": (_raw(theta=[[7], [0.0] * 7]), "data must be bin"),
    "nan": (_raw(theta=_arr([0, 0, np.nan, 0, 0, 0, 0])), "non-finite values in theta"),
    "inf": (_raw(ft_pp=_arr([0, 0, 0, np.inf, 0, 0])), "non-finite values in ft_pp"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_rejects_malformed(name):
    payload, text = BAD[name]
    with pytest.raises(MessageError, match=text.replace("(", r"\(").replace(")", r"\)")):
        decode(payload, PlantState)


def test_rejects_bad_side_messages():
    with pytest.raises(MessageError, match="command"):
        decode(_raw(RunControl, command="explode"))
    with pytest.raises(MessageError, match="gains.k"):
        decode(_raw(GainsUpdate, gains={"k": "high"}))
    with pytest.raises(MessageError, match="non-finite"):
        decode(_raw(Telemetry, arrays={"x": _arr([np.nan])}))
    with pytest.raises(MessageError, match="node"):
        decode(_raw(NodeStatus, node=3))


# ---------------------------------------------------------------------------- optional fields


def test_an_optional_field_left_out_gets_its_default():
    assert PlantState.OPTIONAL == {"pose_stamp": [-1.0]}  # docs/bridge.md, "Contract versions"
    out = decode(_raw(pose_stamp=OMIT), PlantState)
    assert out.pose_stamp.tolist() == [-1.0] and out.pose_stamp.dtype == np.float64
    assert not out.pose_stamp.flags.writeable
    made = PlantState.make(0, 0.0, "plant", **{n: np.zeros(sh) for n, sh in PlantState.ARRAYS.items()
                                                if n != "pose_stamp"})
    assert made.pose_stamp.tolist() == [-1.0]
    # sent, it is used (and checked) like any other field
    assert decode(_raw(pose_stamp=_arr([2.5])), PlantState).pose_stamp.tolist() == [2.5]
    for bad, text in [(_arr([1.0, 2.0]), "expected shape (1,)"), (_arr([np.nan]), "non-finite values in pose_stamp"),
                      (None, "pose_stamp: expected [shape, data]")]:
        with pytest.raises(MessageError, match=text.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            decode(_raw(pose_stamp=bad), PlantState)


def test_required_fields_stay_required():
    for cls in MESSAGE_TYPES.values():
        for n in cls.ARRAYS:
            if n not in cls.OPTIONAL:
                with pytest.raises(MessageError, match=f"{cls.TYPE}.{n}: missing"):
                    decode(_raw(cls, **{n: OMIT}), cls)


def test_an_optional_field_needs_a_safe_default_of_its_shape():
    with pytest.raises(TypeError, match="default"):
        @dataclass(frozen=True)
        class Bad(ArmTorque):  # noqa: F841
            TYPE: ClassVar[str] = "bad"
            OPTIONAL: ClassVar[dict] = {"extra": [0.0, 1.0]}
            extra: Vec4 = None  # type: ignore[assignment]
    with pytest.raises(TypeError, match="no such field"):
        @dataclass(frozen=True)
        class Unknown(ArmTorque):  # noqa: F841
            TYPE: ClassVar[str] = "unknown"
            OPTIONAL: ClassVar[dict] = {"nope": 1.0}


def test_another_version_is_a_version_error_naming_the_sender():
    with pytest.raises(VersionError) as e:
        decode(_raw(v=0, src="bridge-of-v0"), PlantState)
    assert e.value.got == 0 and e.value.src == "bridge-of-v0" and e.value.mtype == "plant_state"
    assert e.value.sender == "plant_state/bridge-of-v0/v0"
    assert 'docs/bridge.md, section "Contract versions"' in str(e.value)


def test_made_arrays_are_read_only_copies_in_every_path():
    """`make` (one shared buffer when every field is a float64 vector of its shape, else a copy
    per field) and `from_flat` give the same message; a producer's later mutation never shows."""
    for cls in MESSAGE_TYPES.values():
        if cls.SCALARS or cls is Telemetry:
            continue
        given = {n: RNG.standard_normal(s) for n, s in cls.ARRAYS.items()}
        # lists (the per-field path) and strided views (the shared buffer's, copied in C order)
        odd = {n: v.tolist() if i % 2 else np.repeat(v, 2)[::2] for i, (n, v) in enumerate(given.items())}
        flat = np.concatenate(list(given.values()))
        made = [cls.make(3, 0.003, "p", **dict(given)), cls.make(3, 0.003, "p", **odd)]
        if all(len(s) == 1 for s in cls.ARRAYS.values()):
            made.append(cls.from_flat(3, 0.003, "p", flat))
        for v in given.values():
            v[...] = 7.0  # the producer writes into its arrays afterwards
        flat[...] = 7.0
        for m in made:
            for n in cls.ARRAYS:
                a = getattr(m, n)
                assert a.dtype == np.float64 and not a.flags.writeable and a.shape == cls.ARRAYS[n]
                assert not (a == 7.0).all()
                with pytest.raises(ValueError):
                    a[...] = 0.0
        assert encode(made[0], stamp_ns=1) == encode(cls(tick=3, t=0.003, src="p", **{
            n: getattr(made[0], n).copy() for n in cls.ARRAYS}), stamp_ns=1)
        for m in made[1:]:
            assert encode(m, stamp_ns=1) == encode(made[0], stamp_ns=1)
    with pytest.raises(ValueError, match="from_flat"):
        PlantState.from_flat(0, 0.0, "p", np.zeros(3))


@pytest.mark.parametrize("cls", [c for c in MESSAGE_TYPES.values() if c.TYPE in _FAST_DECODE],
                         ids=[t for t in MESSAGE_TYPES if t in _FAST_DECODE])
def test_the_fast_decode_path_builds_what_the_checked_path_builds(cls):
    """A payload as `encode` writes it takes decode's fast path; the same map with its keys
    in another order takes the field-by-field checks. Both give the same message: values,
    header, field order, read-only arrays, and arrays that share one buffer."""
    m = sample(cls)
    payload = encode(m, stamp_ns=77)
    d = msgpack.unpackb(payload, raw=False)
    reordered = msgpack.packb(dict(reversed(list(d.items()))), use_bin_type=True)
    fast, checked = decode(payload, cls), decode(reordered, cls)
    assert equal(fast, m) and equal(checked, m)
    assert list(vars(fast)) == list(vars(checked)) and vars(fast)["stamp_ns"] == vars(checked)["stamp_ns"] == 77
    for n in cls.ARRAYS:
        a, b = getattr(fast, n), getattr(checked, n)
        assert a.shape == b.shape and not a.flags.writeable and not b.flags.writeable
    # and a non-finite value still gets the checked path's error, naming the field
    name = next(iter(cls.ARRAYS))
    bad = dict(d)
    arr = np.frombuffer(bad[name][1], dtype="<f8").copy()
    arr[0] = np.nan
    bad[name] = [bad[name][0], arr.tobytes()]
    with pytest.raises(MessageError, match=f"non-finite values in {name}"):
        decode(msgpack.packb(bad, use_bin_type=True), cls)


def test_a_malformed_type_or_version_is_a_message_error_not_a_crash():
    """The fast path looks at "type" first: an unhashable one, or a wrong version with it,
    still gets the checked path's errors."""
    d = msgpack.unpackb(encode(sample(ArmTorque)), raw=False)
    with pytest.raises(MessageError, match="unknown message type"):
        decode(msgpack.packb({**d, "type": ["arm_torque"]}, use_bin_type=True))
    with pytest.raises(VersionError):
        decode(msgpack.packb({**d, "v": SCHEMA_VERSION + 1, "type": {"a": 1}}, use_bin_type=True))
    with pytest.raises(VersionError):
        decode(msgpack.packb({**d, "v": True}, use_bin_type=True), ArmTorque)


def test_the_finiteness_test_takes_huge_and_tiny_finite_values_and_rejects_inf_and_nan():
    """x . (1e-300, ...): inf and NaN are not finite, the largest and smallest finite values
    are, and none of it raises a floating-point warning."""
    import warnings

    big = np.finfo(np.float64).max
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not _all_finite(np.array([1.0, np.inf]))
        assert not _all_finite(np.array([np.nan, 1.0]))
        assert not _all_finite(np.array([1.0, -np.inf, np.nan]))
        assert not _all_finite(np.full(5000, np.nan)) and _all_finite(np.ones(5000))
        assert _all_finite(np.array([5e-324, -0.0, 1e150])) and _all_finite(np.zeros(0))
        assert _all_finite(np.full(4096, big)) and _all_finite(np.full(4096, -big))
        assert not _all_finite(np.array([big, -np.inf]))
        m = WheelTorque.make(1, 0.001, "p", tau=np.array([big, -big, 1e-300, 0.0]))
        assert decode(encode(m)).tau.tobytes() == m.tau.tobytes()
