"""Compiled small-vector kernels shared by the arm and platform steps (numba).

A 1 kHz VDC step touches ~20 rigid bodies and joints; in numpy every 6-vector operation
costs ~1 us of call overhead (docs/design.md §2), which puts the arm step at ~100 us. The same
arithmetic compiled with numba costs a few microseconds. These helpers mirror
`vdc_core.spatial` and `vdc_core.rigid_body` exactly; the tests check them against the
numpy reference forms (which stay the readable definition).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vdc_core.rigid_body import N_THETA

JIT = dict(cache=True, nogil=True, error_model="numpy")


def readonly(a: np.ndarray) -> np.ndarray:
    """`a`, or a read-only view of it, for a kernel argument that is sometimes a message's
    read-only view and sometimes a fresh array: numba compiles one signature per
    writability, and the second cost every cold process ~4 s of compiling."""
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


@njit(inline="always", **JIT)  # numba-level inlining: a call here costs ~0.1 us
def seg(out, off, k):
    """Field k of a flat output buffer: out[off[k]:off[k + 1]] (buffers.BufferLayout.offsets)."""
    return out[off[k]:off[k + 1]]


@njit(**JIT)
def motion_cross_into(a, b, out):
    """out = a x b (spatial motion cross product), no allocation."""
    out[0] = a[4] * b[2] - a[5] * b[1] + a[1] * b[5] - a[2] * b[4]
    out[1] = a[5] * b[0] - a[3] * b[2] + a[2] * b[3] - a[0] * b[5]
    out[2] = a[3] * b[1] - a[4] * b[0] + a[0] * b[4] - a[1] * b[3]
    out[3] = a[4] * b[5] - a[5] * b[4]
    out[4] = a[5] * b[3] - a[3] * b[5]
    out[5] = a[3] * b[4] - a[4] * b[3]


@njit(**JIT)
def vec_times_U_into(x, U, out):
    """out = U^T x for x (6,), i.e. ^B V = ^A U_B^T ^A V (eq. 3), no allocation."""
    for j in range(6):
        acc = 0.0
        for i in range(6):
            acc += x[i] * U[i, j]
        out[j] = acc


@njit(**JIT)
def U_times_vec_add(U, f, out):
    """out += U f: ^A F = ^A U_B ^B F (eq. 3), accumulated."""
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += U[i, j] * f[j]
        out[i] += acc


@njit(**JIT)
def _lcol(y0, y1, y2, c):
    """Column c of L(y) (rigid_body._sym_apply): I y = L(y) [xx, xy, yy, xz, yz, zz]."""
    if c == 0:
        return y0, 0.0, 0.0
    if c == 1:
        return y1, y0, 0.0
    if c == 2:
        return 0.0, y1, 0.0
    if c == 3:
        return y2, 0.0, y0
    if c == 4:
        return 0.0, y2, y1
    return 0.0, 0.0, y2


@njit(**JIT)
def regressor_into(a, V_r, w, Y):
    """Y(a, V_r, w) (6, 10) of eq. (31) into Y; a = d/dt V_r - [g; 0].

    The closed forms of rigid_body.regressor_explicit, written out:
    u = a_v + w x v_r; Y[:3, 0] = u; Y[:3, 1:4] = [a_w] + w_r w^T - (w . w_r) 1;
    Y[3:, 1:4] = -[u]; Y[3:, 4 + c] = L_c(x) + (w x L_c(w_r) + w_r x L_c(w)) / 2 with
    x = a_w + (w x w_r) / 2.
    """
    w0, w1, w2 = w[0], w[1], w[2]
    r0, r1, r2 = V_r[3], V_r[4], V_r[5]
    u0 = a[0] + w1 * V_r[2] - w2 * V_r[1]
    u1 = a[1] + w2 * V_r[0] - w0 * V_r[2]
    u2 = a[2] + w0 * V_r[1] - w1 * V_r[0]
    ww = w0 * r0 + w1 * r1 + w2 * r2
    Y[0, 0], Y[1, 0], Y[2, 0] = u0, u1, u2
    Y[3, 0] = Y[4, 0] = Y[5, 0] = 0.0
    # skew(a_w) + w_r w^T - (w . w_r) I
    Y[0, 1], Y[0, 2], Y[0, 3] = r0 * w0 - ww, -a[5] + r0 * w1, a[4] + r0 * w2
    Y[1, 1], Y[1, 2], Y[1, 3] = a[5] + r1 * w0, r1 * w1 - ww, -a[3] + r1 * w2
    Y[2, 1], Y[2, 2], Y[2, 3] = -a[4] + r2 * w0, a[3] + r2 * w1, r2 * w2 - ww
    Y[3, 1], Y[3, 2], Y[3, 3] = 0.0, u2, -u1
    Y[4, 1], Y[4, 2], Y[4, 3] = -u2, 0.0, u0
    Y[5, 1], Y[5, 2], Y[5, 3] = u1, -u0, 0.0
    for r in range(3):
        Y[r, 4:] = 0.0
    x0 = a[3] + 0.5 * (w1 * r2 - w2 * r1)
    x1 = a[4] + 0.5 * (w2 * r0 - w0 * r2)
    x2 = a[5] + 0.5 * (w0 * r1 - w1 * r0)
    for c in range(6):
        l0, l1, l2 = _lcol(x0, x1, x2, c)
        p0, p1, p2 = _lcol(r0, r1, r2, c)
        q0, q1, q2 = _lcol(w0, w1, w2, c)
        Y[3, 4 + c] = l0 + 0.5 * ((w1 * p2 - w2 * p1) + (r1 * q2 - r2 * q1))
        Y[4, 4 + c] = l1 + 0.5 * ((w2 * p0 - w0 * p2) + (r2 * q0 - r0 * q2))
        Y[5, 4 + c] = l2 + 0.5 * ((w0 * p1 - w1 * p0) + (r0 * q1 - r1 * q0))


@njit(inline="always", **JIT)  # numba-level inlining: a call here costs ~0.1 us
def rigid_body_force_into(a, V_r, w, theta_b, K_b, e_b, Y, F_out, s_out):
    """One adaptive rigid body: F*_r = Y theta + K e (eq. 31), s = Y^T e (eq. 32).

    The numpy form is `rigid_body.required_net_force`.

    Args:
        a: d/dt V_r - [g; 0] (6,); V_r: required twist (6,); w: actual angular velocity (3,).
        theta_b: the body's estimates (10,); K_b: velocity feedback gains (6,);
        e_b: V_r - V (6,).
        Y: scratch (6, 10), left holding Y(a, V_r, w).
        F_out: F*_r (6,); s_out: s (10,), both written.
    """
    regressor_into(a, V_r, w, Y)
    for r in range(6):
        acc = K_b[r] * e_b[r]
        for c in range(N_THETA):
            acc += Y[r, c] * theta_b[c]
        F_out[r] = acc
    for c in range(N_THETA):
        acc = 0.0
        for r in range(6):
            acc += Y[r, c] * e_b[r]
        s_out[c] = acc


@njit(**JIT)
def rigid_body_forces(a, V_r, w, theta, e, F, s):
    """`rigid_body_force_into` without feedback (K = 0) for each row b of its arguments
    ((b, 6), (b, 6), (b, 3), (b, 10), (b, 6)): F_b = Y_b theta_b, the net force
    M a + C(w) V_r of the parameters theta_b (eq. 31), and s_b = Y_b^T e_b (eq. 32), with
    Y_b = Y(a_b, V_r_b, w_b). The stability checker's reference world (vdc_core.stability)."""
    Y = np.empty((6, N_THETA))
    K0 = np.zeros(6)
    for b in range(a.shape[0]):
        rigid_body_force_into(a[b], V_r[b], w[b], theta[b], K0, e[b], Y, F[b], s[b])


@njit(**JIT)
def force_transform_inverse(U, out):
    """The inverse of each force transform U = [[R, 0], [X, R]] of a (b, 6, 6) stack (eq. 3:
    X = [p] R, R a rotation): [[R^T, 0], [-R^T X R^T, R^T]], exact to R's orthonormality
    (np.linalg.inv of the stack, without LAPACK's general solve)."""
    for b in range(U.shape[0]):
        for i in range(3):
            for j in range(3):
                rt = U[b, j, i]
                out[b, i, j] = rt
                out[b, 3 + i, 3 + j] = rt
                out[b, i, 3 + j] = 0.0
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    for m in range(3):
                        acc += U[b, k, i] * U[b, 3 + k, m] * U[b, j, m]
                out[b, 3 + i, j] = -acc


@njit(**JIT)
def cross_rows(a, b, out):
    """out[i] = a[i] x b[i] for rows of 3, in numpy's order of operations (np.cross: the
    same bits)."""
    for i in range(a.shape[0]):
        out[i, 0] = a[i, 1] * b[i, 2] - a[i, 2] * b[i, 1]
        out[i, 1] = a[i, 2] * b[i, 0] - a[i, 0] * b[i, 2]
        out[i, 2] = a[i, 0] * b[i, 1] - a[i, 1] * b[i, 0]


@njit(**JIT)
def motion_cross_rows(a, b, out):
    """out[i] = a[i] x b[i] (`motion_cross_into`) for rows of 6."""
    for i in range(a.shape[0]):
        motion_cross_into(a[i], b[i], out[i])


@njit(**JIT)
def clamp_step(theta, s, rho, lower, upper, dt):
    """Definition 2 in discrete time (adaptation.projection_step), in place."""
    for k in range(theta.shape[0]):
        v = theta[k] + rho[k] * dt * s[k]
        if v < lower[k]:
            v = lower[k]
        if v > upper[k]:
            v = upper[k]
        theta[k] = v


@njit(**JIT)
def filter_step(A, B, C, D, x, u, y):
    """Per-channel state-space filter: y = C x + D u, x <- A x + B u (x: (order, channels))."""
    order, ch = x.shape
    for c in range(ch):
        acc = D * u[c]
        for i in range(order):
            acc += C[i] * x[i, c]
        y[c] = acc
    xn = np.empty_like(x)
    for c in range(ch):
        for i in range(order):
            acc = B[i] * u[c]
            for j in range(order):
                acc += A[i, j] * x[j, c]
            xn[i, c] = acc
    x[:, :] = xn


@njit(**JIT)
def dls(J, damping):
    """Damped least-squares inverse J^T (J J^T + d^2 I)^-1 (r x n -> n x r) by Cholesky.

    The r x r system (r <= 6) is symmetric positive definite for d > 0; solving it here
    avoids numpy.linalg's per-call overhead (~20 us for a 6 x 6 solve).
    """
    r, n = J.shape
    A = np.empty((r, r))
    for i in range(r):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * J[j, k]
            A[i, j] = acc
            A[j, i] = acc
        A[i, i] += damping * damping
    L = np.zeros((r, r))  # A = L L^T
    for i in range(r):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = np.sqrt(acc) if i == j else acc / L[j, j]
    X = np.empty((r, n))  # A X = J, columnwise forward/back substitution
    y = np.empty(r)
    for c in range(n):
        for i in range(r):
            acc = J[i, c]
            for k in range(i):
                acc -= L[i, k] * y[k]
            y[i] = acc / L[i, i]
        for i in range(r - 1, -1, -1):
            acc = y[i]
            for k in range(i + 1, r):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    return X.T.copy()
