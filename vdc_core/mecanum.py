"""Mecanum platform kinematics: the constraint matrix of eq. (2) and its inverse.

Wheel order fl, fr, bl, br; every wheel spins about body +y, positive = rolling
forward; l = l1 + l2 (docs/robot.md §2). Body twist xi = (vx, vy, wz) in Pc axes.

  forward (eq. 2, body axes):  xi = (R_w / 4) [[1, 1, 1, 1], [-1, 1, 1, -1],
                                              [-1/l, 1/l, -1/l, 1/l]] omega
  inverse:                      omega = K xi,  K = (1/R_w) [[1, -1, -l], [1, 1, l],
                                                            [1, 1, -l], [1, -1, l]]
  world rates:                  dq_p = J_x(theta) xi,  J_x = Rz(theta) (eq. 2)
"""

from __future__ import annotations

import numpy as np

from vdc_core.robot_params import PLATFORM, PlatformParams

# Sign of the ground-contact roller direction per wheel: the force a wheel can transmit
# lies along (1, s_i) in Pc axes (roller axes at -45, +45, +45, -45 degrees).
ROLLER_SIGN = np.array([-1.0, 1.0, 1.0, -1.0])
# Each contact's free direction (Pc axes): in the ground plane, perpendicular to the
# traction direction (1, ROLLER_SIGN_i), along which the contact roller spins freely.
N_FREE = np.stack([-ROLLER_SIGN, np.ones(4), np.zeros(4)], 1) / np.sqrt(2.0)


def inverse_matrix(pf: PlatformParams = PLATFORM) -> np.ndarray:
    """K (4, 3): wheel rates from the body twist (vx, vy, wz)."""
    l = pf.l
    return np.array([[1, -1, -l], [1, 1, l], [1, 1, -l], [1, -1, l]], dtype=float) / pf.wheel_radius


def forward_matrix(pf: PlatformParams = PLATFORM) -> np.ndarray:
    """Body-axes block of Psi in eq. (2), (3, 4): body twist from wheel rates."""
    l = pf.l
    return pf.wheel_radius / 4.0 * np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [-1 / l, 1 / l, -1 / l, 1 / l]])


def constraint_matrix(theta: float, pf: PlatformParams = PLATFORM) -> np.ndarray:
    """Psi(q_p) of eq. (2), (3, 4): world rates (dx, dy, dtheta) from wheel rates."""
    c, s = np.cos(theta), np.sin(theta)
    J_x = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return J_x @ forward_matrix(pf)


def traction_map(pf: PlatformParams = PLATFORM) -> np.ndarray:
    """G (3, 4): planar wrench (fx, fy, mz) at Pc of x-components t_i of the contact forces.

    Contact force of wheel i is t_i (1, s_i) (the roller-axis direction). G = R_w K^T,
    the transpose of the wheel kinematics (power balance omega^T tau = xi^T W).
    """
    return pf.wheel_radius * inverse_matrix(pf).T


def min_norm_traction(wrench_planar: np.ndarray, pf: PlatformParams = PLATFORM) -> np.ndarray:
    """Minimum-norm t (4,) with G t = (fx, fy, mz) (docs/design.md §1.5). G G^T is diagonal."""
    G = traction_map(pf)
    return G.T @ (wrench_planar / np.diag(G @ G.T))
