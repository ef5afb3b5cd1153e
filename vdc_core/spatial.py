"""Spatial vectors and the F/T transformation matrix ^A U_B of eq. (3).

Conventions: V = [v; w] (linear first), F = [f; m]. ^A U_B = [[R, 0], [skew(p) R, R]]
with R the rotation of B in A and p the origin of B in A, so ^A F = ^A U_B ^B F and
^B V = ^A U_B^T ^A V (eq. 3). All functions broadcast over leading axes.
"""

from __future__ import annotations

import numpy as np

_I1 = [1, 2, 0]
_I2 = [2, 0, 1]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (faster than np.cross for small batches)."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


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


def force_to_parent(R: np.ndarray, p: np.ndarray, F: np.ndarray) -> np.ndarray:
    """^A F = ^A U_B ^B F without forming U. R (..., 3, 3), p (..., 3), F (..., 6)."""
    f = np.einsum("...ij,...j->...i", R, F[..., :3])
    m = np.einsum("...ij,...j->...i", R, F[..., 3:]) + cross(p, f)
    return np.concatenate([f, m], axis=-1)


def velocity_to_child(R: np.ndarray, p: np.ndarray, V: np.ndarray) -> np.ndarray:
    """^B V = ^A U_B^T ^A V without forming U. R (..., 3, 3), p (..., 3), V (..., 6)."""
    v = V[..., :3] + cross(V[..., 3:], p)
    both = np.stack([v, V[..., 3:]], axis=-2)
    return np.einsum("...ji,...kj->...ki", R, both).reshape(V.shape)


def motion_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spatial motion cross product a x b for a = [v; w]: [w x v_b + v x w_b; w x w_b]."""
    v, w = a[..., :3], a[..., 3:]
    return np.concatenate([cross(w, b[..., :3]) + cross(v, b[..., 3:]), cross(w, b[..., 3:])], axis=-1)


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotations about z, shape (...,) -> (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def _levi_civita() -> np.ndarray:
    e = np.zeros((3, 3, 3))
    e[0, 1, 2] = e[1, 2, 0] = e[2, 0, 1] = 1.0
    e[0, 2, 1] = e[2, 1, 0] = e[1, 0, 2] = -1.0
    return e


_EPS = _levi_civita()
# skew(x).ravel() = x @ SKEW_BASIS: skew(x)[i, k] = eps[i, j, k] x_j.
SKEW_BASIS = np.transpose(_EPS, (1, 0, 2)).reshape(3, 9)


def _motion_cross_basis() -> np.ndarray:
    """E (36, 6) with motion_cross(a, b) = (a outer b).ravel() @ E."""
    E = np.zeros((6, 6, 6))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                c = _EPS[i, j, k]
                if c:
                    E[3 + j, k, i] += c  # w_a x v_b -> linear
                    E[j, 3 + k, i] += c  # v_a x w_b -> linear
                    E[3 + j, 3 + k, 3 + i] += c  # w_a x w_b -> angular
    return E.reshape(36, 6)


MOTION_CROSS_BASIS = _motion_cross_basis()
# Rows of ^A U_B that, applied to z = e_6, give the motion axis [p x a; a]: S = U[perm, 2].
AXIS_PERM = [3, 4, 5, 0, 1, 2]


def skew_batch(x: np.ndarray) -> np.ndarray:
    """skew of many vectors with one matmul: (N, 3) -> (N, 3, 3)."""
    return (x @ SKEW_BASIS).reshape(x.shape[:-1] + (3, 3))


def motion_cross_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """motion_cross over matching leading axes with one outer product and one matmul."""
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (36,)) @ MOTION_CROSS_BASIS


def U_batch(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """^A U_B for stacks R (N, 3, 3), p (N, 3): eq. (3)."""
    out = np.zeros(R.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = skew_batch(p) @ R
    return out
