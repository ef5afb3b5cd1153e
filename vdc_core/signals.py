"""The signals that cross subsystem boundaries: measurements and the P_p cutting point.

These are the in-process types; `services.messages` defines their wire form. All
arrays are float64. Wheel order fl, fr, bl, br. Spatial vectors [v; w] and [f; m].
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Annotated, get_args, get_origin, get_type_hints

import numpy as np

from vdc_core.estimation import NOMINAL_K_F, link_side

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


Vec1 = Annotated[np.ndarray, (1,)]


@dataclass
class RobotState:
    """What the robot's sensors give at one tick (the plant's or a bridge's state record).

    Only what a Kinova Gen3 on a Clearpath Ridgeback measures (docs/design.md §1.9, docs/decisions.md
    "Sensing"); the controllers estimate the rest (`vdc_core.estimation`). The plant's
    exact state, for scoring only, is `TrueState` on a separate stream.

    Attributes:
        tick: control tick number (0 after reset); t: tick * 1 ms [s].
        pose: the latest external localisation fix (x, y, yaw) of Pc in the world
            [m, m, rad], held between fixes; the start pose when there is none.
        pose_stamp: time at which `pose` was measured [s] (-1: no fix yet / no localisation).
        wheel_angle: wheel encoder angles [rad] (0 at reset, quantised to counts); fl, fr, bl, br.
        wheel_rate: the drives' rate, encoder angle differenced over one tick [rad/s].
        theta: Gen3 joint positions as the robot reports them (Kortex `position`) [rad]: the
            motor-side (rotor) encoder in link-side units, set equal to the link angle when
            the actuator initialised (the plant's reset), so theta = phi - (phi_0 - q_0): it
            differs from the link angle q by the spring's torsion since then
            (docs/robot.md §5; the controllers estimate q, vdc_core.estimation).
        dtheta: its rate, the position differenced over one tick [rad/s].
        tau_t: joint torque sensors, k_f (phi - q) plus offset and noise [N m].
        motor_current: motor currents [A] (applied motor torque / MOTOR_TORQUE_CONSTANT).
        ft_pp: wrench [f; m] that the platform applies to the arm at P_p, P_p axes [N, N m]
            (a base F/T sensor; read by no controller, VPF telemetry only).
        ee_pose: EE position in the world [m] and quaternion (w, x, y, z), exact: monitoring
            for displays, read by no controller; paper coordinates = world -
            PAPER_FRAME_OFFSET (docs/robot.md §3).
    """

    tick: int
    t: float
    pose: Vec3
    pose_stamp: Vec1
    wheel_angle: Vec4
    wheel_rate: Vec4
    theta: Vec7
    dtheta: Vec7
    tau_t: Vec7
    motor_current: Vec7
    ft_pp: Vec6
    ee_pose: Vec7

    @property
    def phi(self) -> np.ndarray:
        """The motor side, as measured: theta (its constant offset from the true phi, the
        torsion at reset, does not matter to the hold law, which holds where it latched)."""
        return np.asarray(self.theta)

    @property
    def dphi(self) -> np.ndarray:
        """The motor-side rate, as measured: dtheta."""
        return np.asarray(self.dtheta)

    @property
    def q_est(self) -> np.ndarray:
        """The link side estimated with the table's stiffness, theta - tau_t / k_f
        (vdc_core.estimation.link_side): the arm controller's, the platform's task level's and
        the displays' link angle."""
        return link_side(np.asarray(self.theta), np.asarray(self.tau_t), NOMINAL_K_F)


@dataclass
class TrueState:
    """The plant's exact state at one tick: for scoring and oracles only.

    Published on its own stream (``sim/truth``) by the simulated plant alone; no
    controller reads it (docs/design.md §1.9). A real robot has none.

    Attributes:
        tick, t: as RobotState.
        pose: (x, y, yaw) of Pc in the world [m, m, rad].
        twist: (vx, vy, wz) of Pc in Pc axes [m/s, m/s, rad/s].
        wheel_angle, wheel_rate: wheel spin angle since reset [rad] and rate [rad/s].
        q, dq: link side [rad], [rad/s]; phi, dphi: motor side (link-side units).
        tau_t: spring torques k_f (phi - q) [N m].
        ee_pose: EE position in the world [m] and quaternion (w, x, y, z).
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
    ee_pose: Vec7


ROBOT_STATE_ARRAYS = array_fields(RobotState)  # name -> shape, in declaration order
TRUE_STATE_ARRAYS = array_fields(TrueState)


@dataclass
class ArmMeasurement:
    """What the arm controller reads from the plant (or robot) at one tick.

    Attributes:
        q, dq: link-side joint positions [rad] and rates [rad/s], shape (n,).
        phi, dphi: motor-side positions and rates (link-side units), shape (n,).
        dq_frame: the rate the joint frames turned at over the last tick, the one-tick
            difference of q (None: dq). The law differentiates its body-frame twists with
            it, so that d/dt V_r is the exact derivative of the V_r it uses (decision 28)
            while dq itself may be a smoothed rate (decision 36).
    """

    q: np.ndarray
    dq: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    dq_frame: np.ndarray | None = None


@dataclass
class ArmSensors:
    """What a Gen3 gives the arm controller at one tick (the controller estimates q, dq).

    Attributes:
        theta, dtheta: joint positions [rad] and rates [rad/s] as the robot reports them,
            motor side (RobotState.theta), shape (n,).
        tau_t: joint torque sensors [N m], shape (n,).
        motor_current: motor currents [A], shape (n,) (None: not wired).
    """

    theta: np.ndarray
    dtheta: np.ndarray
    tau_t: np.ndarray
    motor_current: np.ndarray | None = None


@dataclass
class PlatformSensors:
    """What the platform controller reads at one tick (it estimates pose and twist).

    Attributes:
        t: time [s].
        wheel_angle: wheel encoder angles [rad], shape (4,).
        pose: latest localisation fix (x, y, yaw) [m, m, rad]; pose_stamp: its time [s]
            (-1: none).
        q, dq: arm link-side joints (the task level needs them for J), shape (n,): estimated
            from the robot's motor-side readings (RobotState.q_est; dq: dtheta).
    """

    t: float
    wheel_angle: np.ndarray
    pose: np.ndarray
    pose_stamp: float
    q: np.ndarray
    dq: np.ndarray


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
    """The velocity element at P_p, platform -> arm (docs/design.md §3).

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
