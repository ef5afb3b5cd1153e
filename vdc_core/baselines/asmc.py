"""Adaptive sliding mode control per axis (the paper's ASMC comparison, decoupled form).

    s = e_dot + lam e                                  (sliding variable)
    u = m (ddr + lam e_dot) + K s + k_hat sat(s / phi) + b_hat
    k_hat_dot = gamma_k |s| - sigma_k k_hat,  k_hat in [0, k_max]   (switching gain)
    b_hat_dot = gamma_b s,                    |b_hat| <= b_max     (bias: gravity, friction)

m is a constant nominal inertia per axis; sat is the boundary-layer saturation (width
phi) that replaces sign(s) against chattering. The adaptations are projected onto their
bounds (the same projection idea as VDC's, eq. 60), so the estimates stay bounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AsmcParams:
    """Attributes (per axis, shape (n,) unless scalar):
        lam: sliding-surface slope [1/s]; K: s feedback [u/(unit/s)]; m: nominal inertia
        [u/(unit/s^2)]; phi: boundary layer [unit/s]; gamma_k: switching-gain rate; k_max:
        its bound [u]; sigma_k: leakage [1/s]; gamma_b: bias rate; b_max: bias bound [u].
    """

    lam: np.ndarray
    K: np.ndarray
    m: np.ndarray
    phi: np.ndarray
    gamma_k: np.ndarray
    k_max: np.ndarray
    sigma_k: float
    gamma_b: np.ndarray
    b_max: np.ndarray


@dataclass
class AsmcState:
    """Attributes: k_hat: switching gain [u]; b_hat: bias estimate [u]; shape (n,)."""

    k_hat: np.ndarray
    b_hat: np.ndarray


def sat(x: np.ndarray) -> np.ndarray:
    """Boundary-layer saturation, sat(x) = clip(x, -1, 1)."""
    return np.clip(x, -1.0, 1.0)


def asmc_step(p: AsmcParams, st: AsmcState, e: np.ndarray, de: np.ndarray, ddr: np.ndarray,
              dt: float) -> tuple[AsmcState, np.ndarray]:
    """One tick: (new state, command u (n,)). dt: control period [s]."""
    s = de + p.lam * e
    u = p.m * (ddr + p.lam * de) + p.K * s + st.k_hat * sat(s / p.phi) + st.b_hat
    k_hat = np.clip(st.k_hat + (p.gamma_k * np.abs(s) - p.sigma_k * st.k_hat) * dt, 0.0, p.k_max)
    b_hat = np.clip(st.b_hat + p.gamma_b * s * dt, -p.b_max, p.b_max)
    return AsmcState(k_hat, b_hat), u
