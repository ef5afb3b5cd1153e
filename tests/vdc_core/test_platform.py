"""The VDC platform force pass (eqs. 44-51) against rigid-body physics."""

from dataclasses import replace

import numpy as np

from vdc_core.mecanum import N_FREE, inverse_matrix
from vdc_core.model import PLATFORM_O_C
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


def test_eq_45_the_free_direction_carries_y_c_theta_c_and_the_balance_still_holds():
    """With theta_c_hat set, each contact force's free-direction component is Y_c theta_c =
    f_v chi_r + f_c sign(chi_r), chi_r the required contact-point velocity along the free
    direction from the required twists; the constraint part takes the rest, so eq. (50)'s
    balance is unchanged; and s_c = Y_c^T (chi_r - chi) drives the update (eq. 27)."""
    gains = replace(make_platform_params().gains, rho_c=2.0)
    params = make_platform_params(gains=gains)
    rng = np.random.default_rng(5)
    o_c = PLATFORM_O_C
    for _ in range(20):
        inp = _inputs(twist=rng.normal(size=3), wheel_angle=rng.uniform(-3, 3, 4), wheel_rate=rng.normal(size=4),
                      xi_r=rng.normal(size=3), dxi_r=rng.normal(size=3), omega_r=rng.normal(size=4),
                      domega_r=rng.normal(size=4), F_r_Pp=rng.normal(size=6) * 10)
        state = initial_platform_state(params)
        state.theta[o_c:] = rng.uniform(0.5, 10.0, 8)
        th_c = state.theta[o_c:].reshape(4, 2).copy()
        new, res = platform_step(params, state, inp)
        # chi from the contact point's velocity (v + w x c, Pc axes) of each wheel's twist
        # at Pc: body twist + spin axis times wheel rate
        def chi_of(xi, w):
            V = np.zeros((4, 6))
            V[:, [0, 1, 5]] = xi
            V += params.S * np.asarray(w)[:, None]
            v_c = V[:, :3] + np.cross(V[:, 3:], params.contacts)
            return np.einsum("ij,ij->i", v_c, N_FREE)
        chi_r, chi = chi_of(inp.xi_r, inp.omega_r), chi_of(inp.twist, inp.wheel_rate)
        np.testing.assert_allclose(res.chi, np.stack([chi_r, chi]), atol=1e-12)
        f_free = np.einsum("ij,ij->i", res.contact, N_FREE)
        np.testing.assert_allclose(f_free, th_c[:, 0] * chi_r + th_c[:, 1] * np.sign(chi_r), rtol=1e-12, atol=1e-12)
        rhs = res.F_Pc_r - res.F_star_r[0] - params.U_Pc_Pp @ inp.F_r_Pp
        np.testing.assert_allclose(res.F_A_r.sum(axis=0), rhs, atol=1e-9)
        e_c = chi_r - chi
        s_c = np.stack([chi_r * e_c, np.sign(chi_r) * e_c], -1)
        want = np.clip(th_c + gains.rho_c * s_c * params.dt, params.lower[o_c:].reshape(4, 2),
                       params.upper[o_c:].reshape(4, 2))
        np.testing.assert_allclose(new.theta[o_c:].reshape(4, 2), want, rtol=1e-12)


def test_theta_c_at_zero_leaves_the_contact_solution_as_it_was():
    """theta_c_hat = 0 (its start, and the default's forever: rho_c = 0): no force along any
    free direction, the contact forces lie along the rollers' axes and the normal."""
    params = make_platform_params()
    assert params.gains.rho_c == 0.0 and np.all(params.theta0[PLATFORM_O_C:] == 0.0)
    rng = np.random.default_rng(6)
    inp = _inputs(twist=rng.normal(size=3), xi_r=rng.normal(size=3), omega_r=rng.normal(size=4),
                  F_r_Pp=rng.normal(size=6) * 10)
    _, res = platform_step(params, initial_platform_state(params), inp)
    np.testing.assert_allclose(np.einsum("ij,ij->i", res.contact, N_FREE), 0.0, atol=1e-12)
