"""The admittance wheel interface of Section V-A (docs/design.md §1.6).

  M_mp dv/dt + D_mp v = tau_mp,   integrated implicitly (backward Euler):
  v_next = (M v + dt tau) / (M + dt D)

Output: the wheel velocity commands for the velocity-controlled drives. Unconditionally
stable for any dt > 0, M, D > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from vdc_core.jit import JIT
from vdc_core.robot_params import ADMITTANCE, AdmittanceParams


@dataclass(frozen=True)
class AdmittanceConfig:
    """Attributes: params (M_mp, D_mp per wheel), dt [s], v_limit [rad/s] saturation."""

    params: AdmittanceParams = ADMITTANCE
    dt: float = 1e-3
    v_limit: float = 15.0  # ~1.1 m/s at R_w = 0.0759 m, the Ridgeback's top speed class


def admittance_step(cfg: AdmittanceConfig, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """One implicit step of M dv + D v = tau; returns the new velocity command (4,)."""
    M, D, dt = cfg.params.inertia, cfg.params.damping, cfg.dt
    v, tau = np.asarray(v, dtype=float), np.asarray(tau, dtype=float)
    if v.ndim == 1 and v.shape == tau.shape and cfg.v_limit > 0.0:  # compiled: ~1 us (numpy ~6)
        out = np.empty(v.shape)
        if _admittance_into(v, tau, float(M), float(D), float(dt), float(cfg.v_limit), out):
            return out
    v_next = (M * v + dt * tau) / (M + dt * D)
    return np.clip(v_next, -cfg.v_limit, cfg.v_limit)


@njit(**JIT)
def _admittance_into(v, tau, M, D, dt, v_limit, out) -> bool:
    """out = np.clip((M v + dt tau) / (M + dt D), -v_limit, v_limit), in numpy's order of
    operations, for v_limit > 0; False (out unfinished) at a NaN. Every clip there is
    unambiguous: a value strictly inside passes, one beyond a bound is the bound, and one
    equal to a nonzero bound has the bound's bits (numpy's clip differs from the plain
    comparisons only for NaN and between +0 and -0, at v_limit = 0)."""
    den = M + dt * D
    lo, hi = -v_limit, v_limit
    for i in range(v.size):
        x = (M * v[i] + dt * tau[i]) / den
        if math.isnan(x):
            return False
        out[i] = lo if x < lo else (hi if x > hi else x)
    return True
