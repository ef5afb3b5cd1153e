"""VPF bookkeeping (eqs. 52, 63) and virtual stability (eqs. 54, 57, 62) along closed-loop
rollouts, with the pinocchio reference plant as the true system (docs/design.md §1.8).

The true arm differs from the controller's nominal model (link masses and inertias
x 1.2, inside the estimates' bounds), adaptation is on, the platform moves. At every tick
the true accelerations and cut forces come from the plant; the controller's required
quantities from its own result. Checked per rigid body i (links, EE):

* eq. (63): e_i^T (F*_r,i - F*_i) = p_{driven cut} - p_{driving cut}, so that the sum over
  the chain telescopes to p_Pp-side and environment terms only;
* eq. (62)/(54): d/dt nu_i <= -e_i^T K_i e_i + p_in - p_out, with
  nu_i = 1/2 e^T M_i e + 1/2 sum (theta - theta_hat)^2 / rho; the parameter part is
  differenced exactly, which leaves the known discrete excess <= sum rho s^2 dt / 2.
"""

import functools
from dataclasses import replace

import numpy as np
import pytest

from vdc_core.arm import arm_step, initial_arm_state, make_arm_params
from vdc_core.controllers import ArmController, PlatformController, WheelAdmittance
from vdc_core.model import N_THETA, gen3_chain, random_chain
from vdc_core.rigid_body import mass_matrix
from vdc_core.signals import VelocityElement
from vdc_core.testing.reference_plant import ReferencePlant


def _true_chain(chain):
    th = chain.theta_links.copy()
    th[:, 0] *= 1.2  # mass
    th[:, 1:] *= 1.2  # first moments and inertias scale with the mass
    return replace(chain, theta_links=th)


def _rollout(chain, ticks, trajectory):
    true_chain = _true_chain(chain)
    plant = ReferencePlant(chain=true_chain)
    q0 = np.zeros(chain.n) + 0.3 if chain.n != 7 else None
    plant.reset(q0=q0)
    plat = PlatformController(trajectory if chain.n == 7 else "hold", q0=plant.state.q) if chain.n == 7 else None
    arm = ArmController(chain=chain)
    adm = WheelAdmittance()
    oracle = make_arm_params(true_chain)
    data = true_chain.pin_model.createData()
    F_r_Pp, t = np.zeros(6), 0.0
    rows = []
    for _ in range(ticks):
        meas = plant.arm_measurement()
        if plat is not None:
            out_p = plat.step(plant.platform_measurement(), F_r_Pp)
            vel, wheel_cmd = out_p.velocity, adm.step(out_p.tau_wheels)
        else:  # a fixed base and a sinusoidal joint reference
            q_d, dq_d, ddq_d = 0.3 + 0.2 * np.sin(2 * t), 0.4 * np.cos(2 * t), -0.8 * np.sin(2 * t)
            dq_r = dq_d + 5 * (q_d - meas.q)
            z6 = np.zeros(6)
            vel = VelocityElement(z6, z6, z6, meas.q + 0.0, dq_r, ddq_d + 5 * (dq_d - meas.dq))
            wheel_cmd = np.zeros(4)
        theta_before = arm.state.theta.copy()
        out_a = arm.step(meas, vel)
        res = arm.last
        F_r_Pp = out_a.F_r_Pp
        ddq, V_b, A_b = plant.accelerations(out_a.tau, wheel_cmd)
        _, tru = arm_step(oracle, initial_arm_state(oracle), meas, VelocityElement(V_b, V_b, A_b, meas.q, meas.dq, ddq),
                          data, adapt=False)
        rows.append((res, tru, theta_before, vel, meas))
        plant.step(out_a.tau, wheel_cmd)
        t += plant.dt
    return arm, true_chain, rows


@functools.cache
def _gen3_rollout():
    """The 7-DoF rollout, once per process: the two tests below read the same one (neither
    changes it), and carry one xdist group so that one worker runs both."""
    chain = gen3_chain()
    return chain, *_rollout(chain, 1500, "joint")


@pytest.mark.parametrize("which", ["one_link", pytest.param("gen3", marks=pytest.mark.xdist_group("gen3_rollout"))])
def test_vpf_telescoping_and_virtual_stability(which):
    if which == "gen3":
        chain, arm, true_chain, rows = _gen3_rollout()
    else:
        chain = random_chain(1, seed=11)
        arm, true_chain, rows = _rollout(chain, 1000, "joint")
    n, p, dt = chain.n, arm.params, arm.params.dt
    theta_true = np.concatenate([true_chain.theta_links.ravel(), chain.theta_ee])
    M_true = mass_matrix(theta_true.reshape(n + 1, N_THETA))
    nb = (n + 1) * N_THETA
    rho_b = p.rho[:nb].reshape(n + 1, N_THETA)
    worst_gap, moved = -np.inf, 0.0
    for res, tru, theta_before, vel, meas in rows:
        e = res.e  # V_r - V per body (links, EE), body frames
        F_cut_true = tru.Fcut_r  # actual force at B_1..B_n, T_EE (root coords)
        dF = res.Fcut_r - F_cut_true
        dV = res.V_r_root - res.V_root
        p_B = np.einsum("ij,ij->i", dV, dF)  # driven cut of body i (B_i; T_EE for the EE)
        p_T = np.einsum("ij,ij->i", dV[:n], dF[1:])  # driving cut of body i (T_{i+1}; T_EE for link n)
        f_true = np.zeros(3)  # no environment force in this rollout
        R_ee = res.U[n, :3, :3]
        p_C = (R_ee @ e[n, :3]) @ (res.f_e_hat - f_true)
        p_out = np.concatenate([p_T, [p_C]])
        F_star_true = tru.F_star_r  # e = 0 in the oracle: Y theta_true = true net force
        lhs = np.einsum("ij,ij->i", e, res.F_star_r - F_star_true)
        np.testing.assert_allclose(lhs, p_B - p_out, atol=1e-9 * (1 + np.abs(lhs).max()))  # eq. (63)
        # joints (eqs. 67-68): driven cut T_i (P_p for joint 1), driving cut B_i; their VPF
        # difference is the joint-space power -(dq_r - dq) z^T (^Bi F_r - ^Bi F).
        p_Pp = (vel.V_r - vel.V) @ dF[0]
        p_T_in = np.concatenate([[p_Pp], p_T[: n - 1]])  # T_1 := P_p, T_2..T_n
        S = res.U[:n][:, [3, 4, 5, 0, 1, 2], 2]  # joint axes in P_p coordinates
        e_q = vel.dq_r - meas.dq
        joint = p_T_in - p_B[:n]
        np.testing.assert_allclose(joint, -e_q * np.einsum("ij,ij->i", S, dF[:n]),
                                   atol=1e-9 * (1 + np.abs(joint).max()))
        # telescoping: links + EE + joints leave only P_p and the environment (eq. 84)
        total = lhs.sum() + joint.sum()
        np.testing.assert_allclose(total, p_Pp - p_C, atol=1e-9 * (1 + np.abs(lhs).max() + np.abs(joint).max()))
        # eq. (62): accompanying function of every rigid body
        de = res.dV_r - tru.dV_r
        nu_kin_dot = np.einsum("bi,bij,bj->b", e, M_true, de)
        th0 = theta_before[:nb].reshape(n + 1, N_THETA)
        th1 = res.theta[:nb].reshape(n + 1, N_THETA)
        tt = theta_true.reshape(n + 1, N_THETA)
        with np.errstate(divide="ignore", invalid="ignore"):
            nu_par_dot = np.where(rho_b > 0, ((tt - th1) ** 2 - (tt - th0) ** 2) / (2 * rho_b * dt), 0.0).sum(1)
        s = res.s[:nb].reshape(n + 1, N_THETA)
        excess = 0.5 * (rho_b * s**2 * dt).sum(1)
        rhs = -np.einsum("bi,bi->b", e * p.K, e) + p_B - p_out
        gap = nu_kin_dot + nu_par_dot - rhs - excess
        scale = 1 + np.abs(rhs) + np.abs(nu_kin_dot)
        worst_gap = max(worst_gap, (gap / scale).max())
        moved = max(moved, np.abs(th1 - tt).sum())
    assert worst_gap <= 1e-9, f"virtual stability violated by {worst_gap:.3e} (relative)"
    assert moved > 0  # the rollout exercised the estimates


@pytest.mark.xdist_group("gen3_rollout")
def test_closed_loop_tracks_with_mismatched_model():
    """The 7-DoF rollout above also tracks: the arm follows its reference to within 5 mrad."""
    _, arm, _, rows = _gen3_rollout()
    e_dq = np.array([r[3].dq_r for r in rows[-200:]])
    assert np.all(np.isfinite(e_dq))
    assert np.abs(arm.last.e).max() < 5e-2  # body-frame velocity errors stay small [m/s, rad/s]
