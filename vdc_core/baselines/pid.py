"""PID per axis with a clamped integrator (anti-windup).

    u = Kp e + Ki integral(e) + Kd e_dot + m ddr

m ddr is an optional acceleration feedforward (m: nominal inertia per axis; 0 for the
arm's plain PID, 1 on the platform, whose input is an acceleration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PidParams:
    """Attributes (per axis, shape (n,)):
        kp: proportional gain [u/unit]; ki: integral gain [u/(unit s)]; kd: derivative
        gain [u/(unit/s)]; i_limit: bound of |Ki integral(e)| [u]; m_ff: feedforward
        inertia on ddr [u/(unit/s^2)].
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    i_limit: np.ndarray
    m_ff: np.ndarray


@dataclass
class PidState:
    """Attributes: i_term: Ki integral(e) [u], shape (n,) (start it at the holding torque
    for a bumpless start)."""

    i_term: np.ndarray


def pid_step(p: PidParams, s: PidState, e: np.ndarray, de: np.ndarray, ddr: np.ndarray,
             dt: float) -> tuple[PidState, np.ndarray]:
    """One tick: (new state, command u (n,)). dt: control period [s]."""
    i_term = np.clip(s.i_term + p.ki * e * dt, -p.i_limit, p.i_limit)
    u = p.kp * e + i_term + p.kd * de + p.m_ff * ddr
    return PidState(i_term), u
