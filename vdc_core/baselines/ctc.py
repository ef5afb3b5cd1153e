"""Computed torque on the nominal rigid model (pinocchio) plus PD.

    tau = (M(q) + B) (ddr + Kd e_dot + Kp e) + C(q, dq) dq + g(q)      (arm)

M, C, g from pinocchio's RNEA on the controller's nominal table (the fixed-base chain
rooted at P_p, gravity along -z), B the nominal reflected rotor inertia; the joints are
taken as rigid (phi = q) and the platform's motion is ignored. On the platform the
nominal model is the wheel admittance itself (a double integrator after the inversion in
`vdc_core.baselines.controllers`), so computed torque there is u = ddr + Kd e_dot + Kp e.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class CtcParams:
    """Attributes (per axis, shape (n,)): kp [1/s^2], kd [1/s]: PD of the error dynamics
    e_ddot + Kd e_dot + Kp e = 0."""

    kp: np.ndarray
    kd: np.ndarray


def ctc_pd(p: CtcParams, e: np.ndarray, de: np.ndarray, ddr: np.ndarray) -> np.ndarray:
    """The commanded acceleration ddr + Kd e_dot + Kp e, shape (n,)."""
    return ddr + p.kd * de + p.kp * e


def ctc_arm_torque(model: pin.Model, data: pin.Data, rotor_inertia: np.ndarray, p: CtcParams, q: np.ndarray,
                   dq: np.ndarray, e: np.ndarray, de: np.ndarray, ddr: np.ndarray) -> np.ndarray:
    """Motor torques (n,) [N m]: RNEA(q, dq, a) + B a with a = ctc_pd(...)."""
    a = ctc_pd(p, e, de, ddr)
    return pin.rnea(model, data, q, dq, a) + rotor_inertia * a
