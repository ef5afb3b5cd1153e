"""The signals that cross subsystem boundaries: measurements and the P_p cutting point.

These are the in-process types; `services.messages` defines their wire form. All
arrays are float64. Wheel order fl, fr, bl, br. Spatial vectors [v; w] and [f; m].
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Annotated, get_args, get_origin, get_type_hints

import numpy as np

# Arrays with their shape in the type: one declaration that the plant, its noise model
# and the wire message (services.messages.PlantState) all derive their layout from.
Vec3 = Annotated[np.ndarray, (3,)]
Vec4 = Annotated[np.ndarray, (4,)]
Vec6 = Annotated[np.ndarray, (6,)]
Vec7 = Annotated[np.ndarray, (7,)]


def array_fields(cls: type) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every `Annotated[np.ndarray, shape]` field of a dataclass, in order."""
    hints = get_type_hints(cls, include_extras=True)
    out = {}
    for f in fields(cls):
        h = hints[f.name]
        if get_origin(h) is Annotated and get_args(h)[0] is np.ndarray:
            out[f.name] = tuple(get_args(h)[1])
    return out


@dataclass
class RobotState:
    """What the robot's sensors give at one tick (the plant's or a bridge's state record).

    Attributes:
        tick: control tick number (0 after reset); t: tick * 1 ms [s].
        pose: (x, y, yaw) of Pc in the world [m, m, rad].
        twist: (vx, vy, wz) of Pc in Pc axes [m/s, m/s, rad/s].
        wheel_angle: encoder angles [rad] (0 at reset); wheel_rate [rad/s]; fl, fr, bl, br.
        q, dq: link-side joints [rad], [rad/s].
        phi, dphi: motor-side joints (link-side units).
        tau_t: joint torque sensors k_f (phi - q) [N m].
        ft_pp: wrench [f; m] that the platform applies to the arm at P_p, P_p axes [N, N m].
        ee_pose: EE position in the world [m] and quaternion (w, x, y, z); paper
            coordinates = world - PAPER_FRAME_OFFSET (ROBOT_FACTS 3).
    """

    tick: int
    t: float
    pose: Vec3
    twist: Vec3
    wheel_angle: Vec4
    wheel_rate: Vec4
    q: Vec7
    dq: Vec7
    phi: Vec7
    dphi: Vec7
    tau_t: Vec7
    ft_pp: Vec6
    ee_pose: Vec7


ROBOT_STATE_ARRAYS = array_fields(RobotState)  # name -> shape, in declaration order


@dataclass
class ArmMeasurement:
    """What the arm controller reads from the plant (or robot) at one tick.

    Attributes:
        q, dq: link-side joint positions [rad] and rates [rad/s], shape (n,).
        phi, dphi: motor-side positions and rates (link-side units), shape (n,).
    """

    q: np.ndarray
    dq: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray


@dataclass
class PlatformMeasurement:
    """What the platform controller (and task level) reads at one tick.

    Attributes:
        t: time [s].
        pose: platform pose (x, y, yaw) of Pc in the world [m, m, rad], shape (3,).
        twist: platform twist (vx, vy, wz) in Pc axes [m/s, m/s, rad/s], shape (3,).
        wheel_angle: wheel spin angles [rad], shape (4,).
        wheel_rate: wheel spin rates [rad/s], shape (4,).
        q, dq: arm link-side joints (the task level needs them for J), shape (n,).
    """

    t: float
    pose: np.ndarray
    twist: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray
    q: np.ndarray
    dq: np.ndarray


@dataclass
class VelocityElement:
    """The velocity element at P_p, platform -> arm (DESIGN 5).

    Attributes:
        V: actual twist of P_p in P_p axes, shape (6,).
        V_r: required twist of P_p, shape (6,).
        dV_r: time derivative of V_r's P_p-frame coordinates, shape (6,).
        q_r, dq_r, ddq_r: required arm joint positions, rates, accelerations (n,).
    """

    V: np.ndarray
    V_r: np.ndarray
    dV_r: np.ndarray
    q_r: np.ndarray
    dq_r: np.ndarray
    ddq_r: np.ndarray


@dataclass
class ArmOutput:
    """Arm controller output: motor torques and the force element at P_p.

    Attributes:
        tau: motor torque commands, saturated [N m], shape (n,).
        F_r_Pp: required force from the platform onto the arm at P_p (eq. 11), (6,).
        telemetry: named arrays for logging and the dashboard.
    """

    tau: np.ndarray
    F_r_Pp: np.ndarray
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class PlatformOutput:
    """Platform controller output.

    Attributes:
        velocity: the velocity element at P_p for the arm.
        tau_wheels: required wheel torques tau_mp (eq. 46) [N m], shape (4,).
        telemetry: named arrays for logging and the dashboard.
    """

    velocity: VelocityElement
    tau_wheels: np.ndarray
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class PlantCommand:
    """One control tick's actuator commands, what the plant or a robot bridge applies.

    Attributes:
        tau_arm: motor torques [N m], shape (7,); saturated to the Gen3 limits by the plant.
        wheel_velocity: wheel spin-rate commands [rad/s], shape (4,), fl, fr, bl, br.
    """

    tau_arm: np.ndarray
    wheel_velocity: np.ndarray
