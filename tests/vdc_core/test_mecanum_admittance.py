"""Mecanum kinematics (eq. 2), the traction map, and the admittance interface."""

import numpy as np

from vdc_core.admittance import AdmittanceConfig, admittance_step
from vdc_core.mecanum import constraint_matrix, forward_matrix, inverse_matrix, min_norm_traction, traction_map
from vdc_core.robot_params import PLATFORM


def test_forward_inverse_consistent():
    K, F = inverse_matrix(), forward_matrix()
    np.testing.assert_allclose(F @ K, np.eye(3), atol=1e-12)
    xi = np.array([0.3, -0.2, 0.4])
    np.testing.assert_allclose(F @ (K @ xi), xi, atol=1e-12)


def test_forward_matrix_is_robot_facts_formula():
    R, l = PLATFORM.wheel_radius, PLATFORM.l
    w = np.array([1.0, 2.0, -0.5, 0.7])  # fl fr bl br
    vx = R / 4 * w.sum()
    vy = R / 4 * (-w[0] + w[1] + w[2] - w[3])
    wz = R / (4 * l) * (-w[0] + w[1] - w[2] + w[3])
    np.testing.assert_allclose(forward_matrix() @ w, [vx, vy, wz], atol=1e-12)
    # the inverse row of fl: (vx - vy - l wz) / R
    xi = np.array([0.2, 0.1, 0.3])
    assert abs((inverse_matrix() @ xi)[0] - (xi[0] - xi[1] - l * xi[2]) / R) < 1e-12


def test_constraint_matrix_rotates_to_world():
    w = np.array([1.0, 1.0, 1.0, 1.0])  # pure forward motion
    out = constraint_matrix(np.pi / 2) @ w
    np.testing.assert_allclose(out, [0.0, PLATFORM.wheel_radius, 0.0], atol=1e-12)


def test_traction_is_power_consistent_and_minimum_norm():
    G = traction_map()
    rng = np.random.default_rng(0)
    xi, t = rng.normal(size=3), rng.normal(size=4)
    omega = inverse_matrix() @ xi
    # wheel torques R t deliver the wrench G t: power omega . (R t) = xi . (G t)
    assert abs(omega @ (PLATFORM.wheel_radius * t) - xi @ (G @ t)) < 1e-12
    W = rng.normal(size=3)
    t_min = min_norm_traction(W)
    np.testing.assert_allclose(G @ t_min, W, atol=1e-12)
    np.testing.assert_allclose(t_min, np.linalg.pinv(G) @ W, atol=1e-12)


def test_admittance_steady_state_and_step_response():
    cfg = AdmittanceConfig()
    M, D = cfg.params.inertia, cfg.params.damping
    v = np.zeros(4)
    tau = np.array([1.0, -2.0, 0.5, 0.0])
    for _ in range(20000):
        v = admittance_step(cfg, v, tau)
    np.testing.assert_allclose(v, tau / D, rtol=1e-9)  # M dv + D v = tau at rest
    v = np.zeros(4)
    for _ in range(300):
        v = admittance_step(cfg, v, tau)
    exact = tau / D * (1 - np.exp(-D / M * 0.3))
    np.testing.assert_allclose(v, exact, atol=2e-3 * np.abs(tau).max())  # backward Euler, O(dt)


def test_admittance_stable_for_huge_steps():
    cfg = AdmittanceConfig(dt=10.0)
    v = admittance_step(cfg, np.array([5.0, 5, 5, 5]), np.zeros(4))
    assert np.all(np.abs(v) < 5.0)


def test_admittance_step_is_numpys_arithmetic_bit_for_bit():
    """The compiled step gives np.clip((M v + dt tau) / (M + dt D), -v_limit, v_limit) exactly,
    also at the bounds, with NaN / inf / signed zeros, and at v_limit = 0 (numpy's path)."""
    from vdc_core.robot_params import AdmittanceParams

    rng = np.random.default_rng(1)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 15.0, -15.0, 5e-324, 1e308, -1e308])
    for lim in (15.0, 0.0, 1e-300, np.inf, 3.3):
        for M, D in ((0.75, 2.4), (1e-3, 0.0), (100.0, 1000.0)):
            cfg = AdmittanceConfig(params=AdmittanceParams(M, D), v_limit=lim)
            for i in range(400):
                v = rng.standard_normal(4) * rng.choice([1e-3, 1.0, 30.0, 1e6])
                tau = rng.standard_normal(4) * rng.choice([1e-3, 1.0, 100.0, 1e6])
                if i % 3 == 0:
                    v[rng.integers(4)], tau[rng.integers(4)] = rng.choice(special), rng.choice(special)
                if i % 10 == 0 and np.isfinite(lim):  # exactly at the bound
                    v, tau = np.full(4, lim * (M + cfg.dt * D) / M), np.zeros(4)
                with np.errstate(all="ignore"):
                    want = np.clip((M * v + cfg.dt * tau) / (M + cfg.dt * D), -lim, lim)
                    got = admittance_step(cfg, v, tau)
                assert got.tobytes() == want.tobytes(), (lim, M, D, v, tau)
