"""The project's decoded messages as format-neutral items for the ecosystem encoders.

`Converter.convert(suffix, message, t_ns)` takes one message of a run as it crossed a
cut (services.messages, the key suffix it came on, e.g. ``plant/state``) and returns the
items it gives, each stamped with `t_ns` (the recording's log time, so a viewer finds
every transform at the time it plays the message):

- `Record`: the message itself (every message; the Foxglove encoder writes it as JSON).
- `Joints`: the arm's and the wheels' joint states, URDF joint names.
- `Frames`: the URDF's transforms (services.ecosystem.frames), at most `tf_hz` per
  second of the run's own clock (0: every state).
- `Odometry`: Pc's exact pose and twist, with `Frames` (from the exact state only: the
  measured state has no twist).
- `PlatformTwist`: the platform's required twist V_r (``vcp/Pp/velocity``) moved from
  P_p to Pc, in platform axes: what the platform controller asks of the platform.
- `Description`: the URDF, once, before anything else.

Which state poses the robot (`source`): "auto" takes the exact state (``sim/truth``) from
the first one seen on, and the measured ``plant/state`` while none has come; a measured
state is held one state back so that a truth of the same tick replaces it. "truth" or
"state" take only that stream. With the measured state the platform stands where its
localisation fix says (`RobotState.pose`, the start pose without localisation).

The converter holds at most one message (the measured state held back) and does no I/O: a
recorder and a live server can both feed it. One converter per stream of messages; not
thread-safe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from services.ecosystem import DEFAULT_TF_HZ, SOURCES
from services.ecosystem.frames import ARM_JOINTS, ROOT_LINK, WHEEL_JOINTS, WORLD, RobotFrames, Transform
from services.keys import STATE, TRUTH
from services.messages import Message, PlantState, PlantTruth, VelocityElementMsg
from vdc_core.robot_params import ROBOT

PLATFORM_FRAME = "platform"  # Pc: the URDF link the platform's twists are given in
_P_PP = tuple(float(x) for x in ROBOT.platform.arm_mount)  # P_p in Pc [m]; P_p's axes are Pc's (vdc_core.model)


@dataclass(frozen=True)
class Item:
    stamp_ns: int


@dataclass(frozen=True)
class Record(Item):
    """A project message as it was (`suffix`: its key below ``wmm/<robot>/``)."""

    suffix: str
    message: Message


@dataclass(frozen=True)
class Joints(Item):
    """Joint states: arm joints (q [rad], dq [rad/s], tau_t [N m]) then wheels (angle,
    rate; no effort: None). `source`: the stream they came from."""

    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float | None, ...]
    source: str


@dataclass(frozen=True)
class Frames(Item):
    transforms: list[Transform]
    source: str


@dataclass(frozen=True)
class Odometry(Item):
    """Pose of `child_frame_id` in `frame_id` (position [m], quaternion x, y, z, w) and its
    twist in `child_frame_id` axes (linear [m/s], angular [rad/s])."""

    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    linear: tuple[float, float, float]
    angular: tuple[float, float, float]


@dataclass(frozen=True)
class PlatformTwist(Item):
    """The platform's required twist at Pc in `frame_id` axes (linear [m/s], angular [rad/s])."""

    frame_id: str
    linear: tuple[float, float, float]
    angular: tuple[float, float, float]


@dataclass(frozen=True)
class Description(Item):
    urdf: str


def _floats(a: Any) -> tuple[float, ...]:
    return tuple(np.asarray(a, dtype=float).ravel().tolist())


def platform_twist_at_pc(V: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A twist [v; w] of P_p in P_p axes as the twist of Pc (platform axes): v - w x r_PcPp."""
    vx, vy, vz, wx, wy, wz = _floats(V)
    rx, ry, rz = _P_PP
    return (vx - (wy * rz - wz * ry), vy - (wz * rx - wx * rz), vz - (wx * ry - wy * rx)), (wx, wy, wz)


class Converter:
    """Project messages -> items (module docstring).

    Args:
        frames: the frame tree (default: `wmm urdf`'s).
        tf_hz: the most `Frames` (and `Odometry`) per second of run time (0: every state).
        source: "auto" | "truth" | "state": which state poses the robot.

    Attributes:
        used: the stream that posed the robot last ("" until one did).
    """

    def __init__(self, frames: RobotFrames | None = None, tf_hz: float = DEFAULT_TF_HZ,
                 source: str = "auto") -> None:
        if source not in SOURCES:
            raise ValueError(f"unknown source {source!r}; valid: {', '.join(SOURCES)}")
        if not tf_hz >= 0:
            raise ValueError(f"tf_hz must be >= 0, got {tf_hz}")
        self.frames = RobotFrames() if frames is None else frames
        self.tf_hz, self.source = float(tf_hz), source
        self.truth_seen = False
        self.used = ""
        self._pending: tuple[Any, int] | None = None
        self._last_tf_t: float | None = None
        self._described = False

    def convert(self, suffix: str, msg: Message, t_ns: int) -> list[Item]:
        out: list[Item] = []
        if not self._described:
            self._described = True
            out.append(Description(t_ns, self.frames.urdf))
        out.append(Record(t_ns, suffix, msg))
        if isinstance(msg, PlantTruth) and self.source in ("auto", "truth"):
            self.truth_seen = True
            self._pending = None  # a measured state of this tick waiting: the exact one replaces it
            out += self._pose(msg, t_ns, TRUTH)
        elif isinstance(msg, PlantState):
            if self.source == "state":
                out += self._pose(msg, t_ns, STATE)
            elif self.source == "auto" and not self.truth_seen:
                out += self.flush()
                self._pending = (msg, t_ns)
        elif isinstance(msg, VelocityElementMsg):
            lin, ang = platform_twist_at_pc(msg.V_r)
            out.append(PlatformTwist(t_ns, PLATFORM_FRAME, lin, ang))
        return out

    def flush(self) -> list[Item]:
        """The measured state still held back (none: [])."""
        if self._pending is None:
            return []
        msg, t_ns = self._pending
        self._pending = None
        return self._pose(msg, t_ns, STATE)

    def _due(self, t: float) -> bool:
        last = self._last_tf_t
        if self.tf_hz == 0 or last is None or t < last or t - last >= (1.0 - 1e-6) / self.tf_hz:
            self._last_tf_t = t
            return True
        return False

    def _pose(self, s: Any, t_ns: int, source: str) -> list[Item]:
        self.used = source
        # the sensors' state has the motor side: its link side estimated with the table's k_f
        link_q = s.q if isinstance(s, PlantTruth) else s.q_est
        q, dq = _floats(link_q), _floats(s.dq if isinstance(s, PlantTruth) else s.dtheta)
        out: list[Item] = [Joints(
            t_ns, ARM_JOINTS + WHEEL_JOINTS, q + _floats(s.wheel_angle), dq + _floats(s.wheel_rate),
            _floats(s.tau_t) + (None,) * len(WHEEL_JOINTS), source)]
        if self._due(float(s.t)):
            tfs = self.frames.transforms(s.pose, link_q, s.wheel_angle)
            out.append(Frames(t_ns, tfs, source))
            if isinstance(s, PlantTruth):
                root = tfs[0]
                assert (root.parent, root.child) == (WORLD, ROOT_LINK)
                vx, vy, wz = _floats(s.twist)  # type: ignore[attr-defined]
                out.append(Odometry(t_ns, WORLD, ROOT_LINK, root.translation, root.rotation, (vx, vy, 0.0),
                                    (0.0, 0.0, wz)))
        return out
