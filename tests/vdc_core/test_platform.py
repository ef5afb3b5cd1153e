"""The VDC platform force pass (eqs. 44-51) against rigid-body physics."""

from dataclasses import replace

import numpy as np

from vdc_core.mecanum import inverse_matrix
from vdc_core.platform import PlatformInputs, initial_platform_state, make_platform_params, platform_step
from vdc_core.robot_params import GRAVITY, ROBOT


def _inputs(**kw):
    z3, z4 = np.zeros(3), np.zeros(4)
    base = dict(twist=z3, wheel_angle=z4, wheel_rate=z4, xi_r=z3, dxi_r=z3, omega_r=z4, domega_r=z4,
                F_r_Pp=np.zeros(6))
    base.update(kw)
    return PlatformInputs(**base)


def test_static_platform_needs_no_wheel_torque_and_carries_its_weight():
    params = make_platform_params()
    arm_weight = np.array([0.0, 0.0, 8.19 * GRAVITY, 0.3, -1.2, 0.0])  # arm hanging on P_p
    _, res = platform_step(params, initial_platform_state(params), _inputs(F_r_Pp=arm_weight), adapt=False)
    np.testing.assert_allclose(res.tau, 0.0, atol=1e-9)
    m = params.theta0[0] + 4 * params.theta0[10]  # body + wheels
    # wheels push the ground down with the whole weight
    np.testing.assert_allclose(res.contact[:, 2].sum(), -(m * GRAVITY + arm_weight[2]), rtol=1e-9)
    np.testing.assert_allclose(res.contact[:, :2], 0.0, atol=1e-9)


def test_force_balance_of_eq_50_holds_for_random_inputs():
    params = make_platform_params()
    rng = np.random.default_rng(2)
    for _ in range(20):
        inp = _inputs(twist=rng.normal(size=3), wheel_angle=rng.uniform(-3, 3, 4), wheel_rate=rng.normal(size=4),
                      xi_r=rng.normal(size=3), dxi_r=rng.normal(size=3), omega_r=rng.normal(size=4),
                      domega_r=rng.normal(size=4), F_r_Pp=rng.normal(size=6) * 10)
        _, res = platform_step(params, initial_platform_state(params), inp, adapt=False)
        # sum_i ^Pc U_Ai ^Ai F_r = ^Pc F_r - ^Pc F*_r - ^Pc U_Pp ^Pp F_r  (eqs. 50-51)
        rhs = res.F_Pc_r - res.F_star_r[0] - params.U_Pc_Pp @ inp.F_r_Pp
        np.testing.assert_allclose(res.F_A_r.sum(axis=0), rhs, atol=1e-9)
        # each contact force lies along its roller axis in the ground plane (1, s_i)
        np.testing.assert_allclose(res.contact[:, 1], np.array([-1, 1, 1, -1]) * res.contact[:, 0], atol=1e-12)


def test_forward_acceleration_torque_is_mecanum_rigid_body_physics():
    """tau_i = (R^2 m_total / 4 + I_spin + M_mp) dw/dt for pure forward acceleration."""
    params = make_platform_params()
    params = replace(params, K=0 * params.K)
    a = 0.3  # m/s^2
    K = inverse_matrix()
    xi_dot = np.array([a, 0.0, 0.0])
    _, res = platform_step(params, initial_platform_state(params),
                           _inputs(dxi_r=xi_dot, domega_r=K @ xi_dot), adapt=False)
    pf, R = ROBOT.platform, ROBOT.platform.wheel_radius
    m_total = params.theta0[0] + 4 * pf.wheel_mass
    expected = (R**2 * m_total / 4 + pf.wheel_spin_inertia + ROBOT.admittance.inertia) * a / R
    # 1e-5: the Gen3 base COM sits 0.17 mm off the centre line, which adds a yaw moment of
    # m c_y a that the wheels share left/right (a 7e-7 relative split).
    np.testing.assert_allclose(res.tau, expected, rtol=1e-5)
    assert abs(res.tau.mean() - expected) < 1e-9 * expected  # the yaw part cancels in the mean


def test_yaw_acceleration_torque_signs_follow_the_wheel_kinematics():
    params = make_platform_params()
    xi_dot = np.array([0.0, 0.0, 0.5])
    K = inverse_matrix()
    _, res = platform_step(params, initial_platform_state(params), _inputs(dxi_r=xi_dot, domega_r=K @ xi_dot),
                           adapt=False)
    np.testing.assert_array_equal(np.sign(res.tau), np.sign(K @ xi_dot))  # fl, bl back; fr, br forward
