"""Whole ticks of the arm and the platform in plain numpy, written like the paper.

The 1 kHz steps run compiled kernels (`vdc_core.arm._arm_tick`,
`vdc_core.platform._platform_tick`; docs/decisions.md 12). These functions compute the
same outputs from the readable numpy definitions (`vdc_core.spatial`, `rigid_body`,
`adaptation`, `filters`), array by array, and `tests/vdc_core/test_reference_ticks.py`
compares the two on random inputs. They are slow (hundreds of numpy calls); use them to
read or to check the law, never to run it.

Both return a dict with one entry per `Out` field of ArmResult / PlatformResult.
"""

from __future__ import annotations

import numpy as np

from vdc_core.adaptation import projection_step
from vdc_core.arm import COULOMB_REST, ArmParams, ArmState
from vdc_core.filters import derivative_initial_state
from vdc_core.model import N_THETA
from vdc_core.platform import O_A, O_C, PlatformControllerParams, PlatformInputs, PlatformState, planar_twist
from vdc_core.rigid_body import regressor_explicit, required_net_force
from vdc_core.signals import ArmMeasurement, VelocityElement
from vdc_core.spatial import motion_cross


def _to_local(U: np.ndarray, X_root: np.ndarray) -> np.ndarray:
    """^B X = ^Pp U_B^T ^Pp X for motion vectors, per body (eq. 3)."""
    return np.einsum("bij,bi->bj", U, X_root)


def _to_root(U: np.ndarray, F_local: np.ndarray) -> np.ndarray:
    """^Pp F = ^Pp U_B ^B F for force vectors, per body (eq. 3)."""
    return np.einsum("bij,bj->bi", U, F_local)


def arm_tick_reference(params: ArmParams, state: ArmState, meas: ArmMeasurement, vel: VelocityElement,
                       U: np.ndarray, S: np.ndarray, adapt: bool = True, ticks: int = 1) -> dict[str, np.ndarray]:
    """One arm tick after kinematics (what `_arm_tick` computes).

    Args:
        params, state, meas, vel: as for `arm_step`.
        U: ^Pp U_Bi of links 1..n and the EE (n+1, 6, 6); S: joint axes in P_p coordinates
            (n, 6), both from `arm_kinematics`.
        adapt: False keeps every estimate.
        ticks: ticks since the previous step: the filter bank first steps through the ones
            not seen, on the straight line from its last input to this one.

    Returns:
        Every output of ArmResult's buffer, by field name.
    """
    n, lay, g = params.chain.n, params.layout, params.g6
    theta = state.theta
    th_body = theta[lay.body].reshape(n + 1, N_THETA)
    th_q, th_phi = theta[lay.q].reshape(n, 2), theta[lay.phi].reshape(n, 3)
    k_f, f_e = theta[lay.kf], theta[lay.e]
    k_vq, k_vphi, tau_lim = params.joint_gains
    dq, dq_r, ddq_r = meas.dq, vel.dq_r, vel.ddq_r
    ddq_meas, dV_Pp_meas = state.acc_meas[:n], state.acc_meas[n:]

    # eqs. (4), (36) in P_p coordinates: the twist of B_i is the base's plus the motion of
    # B_i relative to P_p, V_rel,i = sum_{j<=i} S_j dq_j.
    V_rel, Vr_rel = np.cumsum(S * dq[:, None], 0), np.cumsum(S * dq_r[:, None], 0)
    # The frames turn at the one-tick difference of q (dq_frame), whatever rate dq the law uses.
    dq_frame = dq if meas.dq_frame is None else meas.dq_frame
    W_rel = np.cumsum(S * dq_frame[:, None], 0)
    V_root, V_r_root = vel.V + V_rel, vel.V_r + Vr_rel
    # docs/design.md §1.3: required accelerations. The axis S_j moves with the proximal chain,
    # dS_j/dt = W_rel,j x S_j; in body i's frame d/dt ^Bi V_r = U^T (A_i - W_rel,i x V_r,i).
    S_dot = motion_cross(W_rel, S)
    A_r = np.cumsum(S * ddq_r[:, None] + S_dot * dq_r[:, None], 0)
    A_m = np.cumsum(S * ddq_meas[:, None] + S_dot * dq[:, None], 0)
    A_r_root = vel.dV_r - g + A_r - motion_cross(W_rel, V_r_root)  # gravity as -[g; 0] (RNEA trick)
    A_m_root = dV_Pp_meas - g + A_m - motion_cross(W_rel, V_root)
    ee = lambda X: np.vstack([X, X[-1:]])  # noqa: E731  the EE is rigidly attached to link n
    V_root, V_r_root, A_r_root, A_m_root = ee(V_root), ee(V_r_root), ee(A_r_root), ee(A_m_root)
    V, V_r = _to_local(U, V_root), _to_local(U, V_r_root)  # eq. (3)
    a_r, a_m = _to_local(U, A_r_root), _to_local(U, A_m_root)
    dV_r = a_r + _to_local(U, np.broadcast_to(g, (n + 1, 6)))
    e = V_r - V

    # eqs. (31), (32): required net forces and s = Y^T e; and the model's estimate of the
    # actual net force from the filtered measured accelerations (for the VPFs).
    F_star_r, s_body = required_net_force(a_r, V_r, V[:, 3:], th_body, params.K, e)
    F_star_hat = np.einsum("brc,bc->br", regressor_explicit(a_m, V, V[:, 3:]), th_body)

    # eqs. (25)-(26): the EE carries the contact-force estimate, ^C F_r = T f_e_hat with
    # C's axes = P_p's axes, i.e. R_ee^T f_e_hat in EE coordinates.
    R_ee = U[n, :3, :3]
    F_body_r = F_star_r.copy()
    F_body_r[n, :3] += R_ee.T @ f_e
    # eqs. (34), (37): the required force at cut B_i is the sum over the bodies distal to
    # it, in P_p coordinates (a reverse cumulative sum); eq. (11): F_r at P_p is cut B_1's.
    rsum = lambda X: np.cumsum(X[::-1], 0)[::-1]  # noqa: E731
    Fcut_r, Fcut_hat = rsum(_to_root(U, F_body_r)), rsum(_to_root(U, F_star_hat))

    # eq. (38): flexible joints. tau_td = Y_q theta_q + z^T ^Bi F_r + k_vq (dq_r - dq).
    e_q = dq_r - dq
    tau_F = np.einsum("ik,ik->i", S, Fcut_r[:n])
    tau_t_d = th_q[:, 0] * dq_r + th_q[:, 1] * np.sign(dq_r) + tau_F + k_vq * e_q
    u = tau_t_d / k_f  # phi_r - q_r
    # docs/design.md §1.4 / decision 5: filtered derivative of u, and the measured accelerations.
    bank = np.concatenate([u, dq, vel.V])
    x = state.x_d1 if state.started else derivative_initial_state(params.d1, bank)
    du_prev = state.du_prev if state.started else np.zeros(n)
    u_f = state.u_f.copy() if state.started else u.copy()  # the low-passed u: its filter at rest
    if state.started:
        last = x[-1]  # the difference stage's past input
        for j in range(1, ticks):
            x, y = params.d1.step(x, last + (bank - last) * (j / ticks))
            du_prev = y[:n]
            u_f = u_f + du_prev * params.dt
    x_f, y = params.d1.step(x, bank)
    du = y[:n]
    u_f = u_f + du * params.dt  # decision 48: phi_r - q_r differences to dphi_r - dq_r
    phi_r, dphi_r = u_f + vel.q_r, dq_r + du
    ddphi_r = ddq_r + (du - du_prev) / params.dt
    e_p = dphi_r - meas.dphi
    sg_p = np.sign(dphi_r)
    tau_law = tau_t_d + th_phi[:, 0] * ddphi_r + th_phi[:, 1] * dphi_r + th_phi[:, 2] * sg_p + k_vphi * e_p
    tau = np.clip(tau_law, -tau_lim, tau_lim)
    free = (np.abs(tau_law) <= tau_lim).astype(float)  # a saturated joint's own estimates do not learn
    moving = (np.abs(dq_r) > COULOMB_REST).astype(float)  # a joint at rest: its Coulomb estimates do not learn

    # eqs. (32), (39), (29): adaptation signals; Definition 2: the projection.
    s = np.concatenate([s_body.ravel(),
                        (np.stack([dq_r * e_q, np.sign(dq_r) * e_q * moving], -1) * free[:, None]).ravel(),
                        (np.stack([ddphi_r * e_p, dphi_r * e_p, sg_p * e_p * moving], -1) * free[:, None]).ravel(),
                        u_f * (e_p - e_q) * free, R_ee @ e[n, :3]])
    theta_new = projection_step(theta, s, params.rho, params.lower, params.upper, params.dt) if adapt else theta.copy()

    # eq. (52): VPFs, (V_r - V)^T (F_r - F) at every cut. B_i sees body i; T_i (i >= 2)
    # sees body i-1; T_EE sees link n; P_p sees the base.
    dV, dF = V_r_root - V_root, Fcut_r - Fcut_hat
    return {"tau": tau, "F_r_Pp": Fcut_r[0], "V": V, "V_r": V_r, "dV_r": dV_r, "F_star_r": F_star_r,
            "Fcut_r": Fcut_r, "Fcut_hat": Fcut_hat, "V_root": V_root, "V_r_root": V_r_root, "tau_t_d": tau_t_d,
            "phi_r": phi_r, "dphi_r": dphi_r, "ddphi_r": ddphi_r,
            "vpf_Pp": np.array([(vel.V_r - vel.V) @ dF[0]]), "vpf_B": np.einsum("ik,ik->i", dV[:n], dF[:n]),
            "vpf_T": np.einsum("ik,ik->i", dV[:n - 1], dF[1:n]), "vpf_TEE": np.array([dV[n] @ dF[n]]),
            "e": e, "theta": theta_new, "s": s, "acc_meas": y[n:], "x_f": x_f, "du_prev": du, "u_f": u_f}


def platform_tick_reference(params: PlatformControllerParams, state: PlatformState, inp: PlatformInputs,
                            adapt: bool = True) -> dict[str, np.ndarray]:
    """One platform tick (what `_platform_tick` computes).

    Returns:
        Every output of PlatformResult's buffer, by field name.
    """
    theta, g = state.theta, params.g6
    th_b = theta[:5 * N_THETA].reshape(5, N_THETA)  # Pc, W_fl, W_fr, W_bl, W_br
    th_A = theta[O_A:O_C].reshape(4, 3)  # wheel joints: inertia, viscous, Coulomb
    th_c = theta[O_C:].reshape(4, 2)  # contacts: the rollers' viscous and Coulomb resistance
    V_Pc, V_r_Pc, dV_r_Pc = planar_twist(inp.twist), planar_twist(inp.xi_r), planar_twist(inp.dxi_r)
    w, w_r, dw_r = inp.wheel_rate, inp.omega_r, inp.domega_r

    # eqs. (12), (41), (49): ^Wi V = ^Pc U_Wi^T (^Pc V + S_i w_i), the wheel frame turning
    # with the wheel angle; required accelerations as for an arm joint (docs/design.md §1.3).
    c, s_ = np.cos(inp.wheel_angle), np.sin(inp.wheel_angle)
    U_W = c[:, None, None] * params.UW_c + s_[:, None, None] * params.UW_s + params.UW_1  # ^Pc U_Wi
    rel = params.S * w[:, None]
    v_r_root = V_r_Pc + params.S * w_r[:, None]
    a_root = dV_r_Pc - g + params.S * dw_r[:, None] - motion_cross(rel, v_r_root)
    V = np.vstack([V_Pc, _to_local(U_W, V_Pc + rel)])
    V_r = np.vstack([V_r_Pc, _to_local(U_W, v_r_root)])
    a_r = np.vstack([dV_r_Pc - g, _to_local(U_W, a_root)])
    e = V_r - V
    # eqs. (13), (42): the contact points' velocities along their free directions
    chi_r = np.einsum("ik,ik->i", params.free_wrench, v_r_root)
    chi = np.einsum("ik,ik->i", params.free_wrench, V_Pc + rel)

    # eqs. (31), (43): rigid bodies; s = Y^T e (eq. 32).
    F_star_r, s_body = required_net_force(a_r, V_r, V[:, 3:], th_b, params.K, e)
    # eq. (51): the virtual manipulator; eq. (50): the wheels' net wrench on the ground
    # at Pc, D = -(F*_Pc - F_Pc) - ^Pc U_Pp ^Pp F_r - sum_i ^Pc U_Wi ^Wi F*_r.
    F_Pc_r = -params.K_vm * e[0]
    F_W = _to_root(U_W, F_star_r[1:])
    D = -(F_star_r[0] - F_Pc_r) - params.U_Pc_Pp @ inp.F_r_Pp - F_W.sum(0)
    # eq. (45): C_i F_wg,r = T_c Y_c theta_c_hat + T_f phi_d. The free-direction forces come
    # from theta_c_hat; the constraint forces (docs/design.md §1.5, linear) carry the rest of D.
    sg_c = np.sign(chi_r)
    f_free = th_c[:, 0] * chi_r + th_c[:, 1] * sg_c
    W_free = f_free[:, None] * params.free_wrench
    D = D - W_free.sum(0)
    # eq. (44): ^Pc U_Ai ^Ai F_r = F_W + the contact's wrench.
    contact = (params.contact_force @ D).reshape(4, 3) + W_free[:, :3]
    F_A_r = F_W + (params.contact_wrench @ D).reshape(4, 6) + W_free

    # eq. (46): wheel joints, tau = Y_A theta_A + z^T ^Ai F_r + k_A (w_r - w); eq. (47): s_A.
    e_w = w_r - w
    sg = np.sign(w_r)
    tau = (th_A[:, 0] * dw_r + th_A[:, 1] * w_r + th_A[:, 2] * sg + np.einsum("ik,ik->i", params.S, F_A_r)
           + params.gains.k_A * e_w)
    e_c = chi_r - chi
    s = np.concatenate([s_body.ravel(), np.stack([dw_r * e_w, w_r * e_w, sg * e_w], -1).ravel(),
                        np.stack([chi_r * e_c, sg_c * e_c], -1).ravel()])  # eq. (45): s_c = Y_c^T (chi_r - chi)
    theta_new = projection_step(theta, s, params.rho, params.lower, params.upper, params.dt) if adapt else theta.copy()
    return {"tau": tau, "V": V, "V_r": V_r, "F_star_r": F_star_r, "F_A_r": F_A_r, "F_Pc_r": F_Pc_r,
            "contact": contact, "theta": theta_new, "chi": np.stack([chi_r, chi]),
            "vpf_Pc": np.array([e[0] @ F_Pc_r])}  # eq. (77): the actual force at Pc is zero
