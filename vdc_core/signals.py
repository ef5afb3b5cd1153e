"""The signals that cross subsystem boundaries: measurements and the P_p cutting point.

These are the in-process types; `services.messages` defines their wire form. All
arrays are float64. Wheel order fl, fr, bl, br. Spatial vectors [v; w] and [f; m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
