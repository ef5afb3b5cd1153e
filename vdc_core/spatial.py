"""Spatial vectors and the F/T transformation matrix ^A U_B of eq. (3).

Conventions: V = [v; w] (linear first), F = [f; m]. ^A U_B = [[R, 0], [skew(p) R, R]]
with R the rotation of B in A and p the origin of B in A, so ^A F = ^A U_B ^B F and
^B V = ^A U_B^T ^A V (eq. 3). pinocchio's `SE3(R, p).dualAction` is this matrix.

These numpy forms are the readable definitions; the 1 kHz steps use their compiled
twins in `vdc_core.jit`, checked against these in the tests.
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis."""
    return np.cross(a, b)


def skew(x: np.ndarray) -> np.ndarray:
    """skew(x) y = x x y. Shape (..., 3) -> (..., 3, 3)."""
    x = np.asarray(x, dtype=float)
    s = np.zeros(x.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -x[..., 2], x[..., 1]
    s[..., 1, 0], s[..., 1, 2] = x[..., 2], -x[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -x[..., 1], x[..., 0]
    return s


def U(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """^A U_B of eq. (3) from R = ^A R_B (..., 3, 3) and p = origin of B in A (..., 3)."""
    out = np.zeros(R.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = skew(p) @ R
    return out


def motion_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spatial motion cross product a x b for a = [v; w]: [w x v_b + v x w_b; w x w_b]."""
    v, w = a[..., :3], a[..., 3:]
    return np.concatenate([cross(w, b[..., :3]) + cross(v, b[..., 3:]), cross(w, b[..., 3:])], axis=-1)
