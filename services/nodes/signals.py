"""Wire messages <-> the control law's signals (vdc_core.signals), for the controller nodes.

Only sensor fields cross into a controller (docs/design.md §1.9): the arm gets theta, dtheta (the
joints' motor-side readings), tau_t and the motor current; the platform gets the wheel encoders, the
localisation fix and the link side estimated from theta and tau_t with the table's stiffness. The
exact state (``sim/truth``) never reaches a controller.
"""

from __future__ import annotations

import numpy as np

from services.messages import PlantState, VelocityElementMsg
from vdc_core.robot_params import Q_PAPER0
from vdc_core.signals import ArmSensors, PlatformSensors, VelocityElement


def arm_measurement(s: PlantState) -> ArmSensors:
    return ArmSensors(theta=s.theta, dtheta=s.dtheta, tau_t=s.tau_t, motor_current=s.motor_current)


def platform_measurement(s: PlantState) -> PlatformSensors:
    return PlatformSensors(t=s.t, wheel_angle=s.wheel_angle, pose=s.pose, pose_stamp=float(s.pose_stamp[0]),
                           q=s.q_est, dq=s.dtheta)


def velocity_msg(k: int, t: float, src: str, ve: VelocityElement) -> VelocityElementMsg:
    return VelocityElementMsg.make(k, t, src, V=ve.V, V_r=ve.V_r, dV_r=ve.dV_r, q_r=ve.q_r, dq_r=ve.dq_r,
                                   ddq_r=ve.ddq_r)


def velocity_element(m: VelocityElementMsg) -> VelocityElement:
    return VelocityElement(V=m.V, V_r=m.V_r, dV_r=m.dV_r, q_r=m.q_r, dq_r=m.dq_r, ddq_r=m.ddq_r)


def rest_state() -> PlantState:
    """A plausible state at rest at the paper's q0 (warm-up input only)."""
    q = np.array(Q_PAPER0, dtype=float)
    z3, z4, z7 = np.zeros(3), np.zeros(4), np.zeros(7)
    return PlantState.make(0, 0.0, "warmup", pose=z3, pose_stamp=-np.ones(1), wheel_angle=z4, wheel_rate=z4, theta=q,
                           dtheta=z7, tau_t=z7, motor_current=z7, ft_pp=np.zeros(6),
                           ee_pose=np.array([0, 0, 0, 1.0, 0, 0, 0]))
