"""Wire messages <-> the control law's signals (vdc_core.signals), for the controller nodes."""

from __future__ import annotations

import numpy as np

from services.messages import PlantState, VelocityElementMsg
from vdc_core.robot_params import Q_PAPER0
from vdc_core.signals import ArmMeasurement, PlatformMeasurement, VelocityElement


def arm_measurement(s: PlantState) -> ArmMeasurement:
    return ArmMeasurement(q=s.q, dq=s.dq, phi=s.phi, dphi=s.dphi)


def platform_measurement(s: PlantState) -> PlatformMeasurement:
    return PlatformMeasurement(t=s.t, pose=s.pose, twist=s.twist, wheel_angle=s.wheel_angle,
                               wheel_rate=s.wheel_rate, q=s.q, dq=s.dq)


def velocity_msg(k: int, t: float, src: str, ve: VelocityElement) -> VelocityElementMsg:
    return VelocityElementMsg.make(k, t, src, V=ve.V, V_r=ve.V_r, dV_r=ve.dV_r, q_r=ve.q_r, dq_r=ve.dq_r,
                                   ddq_r=ve.ddq_r)


def velocity_element(m: VelocityElementMsg) -> VelocityElement:
    return VelocityElement(V=m.V, V_r=m.V_r, dV_r=m.dV_r, q_r=m.q_r, dq_r=m.dq_r, ddq_r=m.ddq_r)


def rest_state() -> PlantState:
    """A plausible state at rest at the paper's q0 (warm-up input only)."""
    q = np.array(Q_PAPER0, dtype=float)
    z3, z4, z7 = np.zeros(3), np.zeros(4), np.zeros(7)
    return PlantState.make(0, 0.0, "warmup", pose=z3, twist=z3, wheel_angle=z4, wheel_rate=z4, q=q, dq=z7, phi=q,
                           dphi=z7, tau_t=z7, ft_pp=np.zeros(6), ee_pose=np.array([0, 0, 0, 1.0, 0, 0, 0]))
