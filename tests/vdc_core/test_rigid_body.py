"""Rigid-body regressor (eq. 31) against its own closed forms and pinocchio's bodyRegressor."""

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from vdc_core.jit import motion_cross_into, regressor_into
from vdc_core.model import dynamic_parameters
from vdc_core.rigid_body import coriolis_matrix, gravity_term, mass_matrix, regressor_explicit
from vdc_core.spatial import motion_cross

seeds = st.integers(0, 2**32 - 1)


def _random_body(rng):
    I_c = rng.normal(size=(3, 3))
    inertia = pin.Inertia(rng.uniform(0.1, 5), rng.normal(scale=0.2, size=3), I_c @ I_c.T + 0.01 * np.eye(3))
    return inertia, dynamic_parameters(inertia)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_regressor_equals_M_C_G(seed):
    rng = np.random.default_rng(seed)
    _, theta = _random_body(rng)
    dV_r, V_r, w, g = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
    a = dV_r - np.concatenate([g, np.zeros(3)])
    lhs = regressor_explicit(a, V_r, w) @ theta
    rhs = mass_matrix(theta) @ dV_r + coriolis_matrix(theta, w) @ V_r + gravity_term(theta, g)
    np.testing.assert_allclose(lhs, rhs, atol=1e-10)
    # the compiled form used by the 1 kHz steps is the same function
    Y = np.empty((6, 10))
    regressor_into(a, V_r, w, Y)
    np.testing.assert_allclose(Y, regressor_explicit(a, V_r, w), atol=1e-12)
    out = np.empty(6)
    motion_cross_into(dV_r, V_r, out)
    np.testing.assert_allclose(out, motion_cross(dV_r, V_r), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_coriolis_is_skew_symmetric(seed):
    rng = np.random.default_rng(seed)
    _, theta = _random_body(rng)
    C = coriolis_matrix(theta, rng.normal(size=3))
    np.testing.assert_allclose(C + C.T, 0.0, atol=1e-12)
    x = rng.normal(size=6)
    assert abs(x @ C @ x) < 1e-10


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_newton_euler_with_gravity_matches_pinocchio_body_regressor(seed):
    rng = np.random.default_rng(seed)
    _, theta = _random_body(rng)
    V, dV, g = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
    a = dV - np.concatenate([g, np.zeros(3)])
    Y = regressor_explicit(a, V, V[3:])  # V_r = V
    Y_pin = pin.bodyRegressor(pin.Motion(V), pin.Motion(a))
    np.testing.assert_allclose(Y, Y_pin, atol=1e-10)
    np.testing.assert_allclose(Y @ theta, Y_pin @ theta, atol=1e-10)


def test_mass_matrix_matches_pinocchio_spatial_inertia():
    rng = np.random.default_rng(3)
    inertia, theta = _random_body(rng)
    np.testing.assert_allclose(mass_matrix(theta), inertia.matrix(), atol=1e-12)


def test_U_of_eq_3_is_pinocchio_dual_action_and_transforms_consistently():
    from vdc_core.spatial import U

    M = pin.SE3.Random()
    U_AB = U(M.rotation, M.translation)
    np.testing.assert_allclose(U_AB, M.dualAction, atol=1e-12)  # the matrix the arm kernel reads
    V_A, F_B = np.random.default_rng(1).normal(size=(2, 6))
    # power is frame-invariant: (^B V)^T ^B F = (^A V)^T ^A F with ^B V = U^T ^A V, ^A F = U ^B F
    assert abs((U_AB.T @ V_A) @ F_B - V_A @ (U_AB @ F_B)) < 1e-12
    np.testing.assert_allclose(U_AB.T @ V_A, M.actInv(pin.Motion(V_A)).vector, atol=1e-12)
