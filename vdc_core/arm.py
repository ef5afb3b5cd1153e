"""The VDC arm: EE, n links and n flexible joints (Section III-A/B, eqs. 4, 20-40).

One tick, `arm_step(params, state, meas, vel) -> (state, result)`:

1. Forward velocity pass (eqs. 4, 36, with the platform's twist at P_p, DESIGN 4.1).
   Written in closed form over the chain instead of recursively: with S_j the axis of
   joint j in P_p coordinates, the twist of body i in P_p coordinates is
   V_Pp + sum_{j<=i} S_j dq_j (a cumulative sum), and ^Bi V = ^Pp U_Bi^T (.) (eq. 3).
   This is the same recursion as (4b)-(4c), evaluated for all bodies at once.
2. Required accelerations (DESIGN 4.3): d/dt(^Bi V_r) = ^Pp U_Bi^T A_i - (^Bi V_rel,i) x V_r,
   A_i = dV_r,Pp + sum_{j<=i} (S_j ddq_rj + (V_rel,j x S_j) dq_rj), V_rel = motion of B_i
   relative to P_p. Gravity enters as -[g; 0] at the root (RNEA trick, rigid_body.py).
3. Rigid bodies (eq. 31): F*_r = Y theta_hat + K (V_r - V) for every link and the EE.
4. Backward force pass (eqs. 34, 37, 11): the required force at cut B_i is the sum of
   the required net forces of all bodies distal to it (a reverse cumulative sum in P_p
   coordinates), plus the EE contact force estimate ^C F_r = T f_e_hat (eqs. 25-26).
5. Flexible joints (eqs. 38-40) and adaptation of every estimate (Definition 2).
6. VPFs at every cutting point (eq. 52) with the actual forces estimated from the
   model and the filtered measured accelerations (telemetry; oracles use true forces).

Cost is linear in n: every operation is a cumulative sum or a batched product over the
bodies (Section IV-E).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from vdc_core.adaptation import projection_step
from vdc_core.filters import LinearFilter, derivative_initial_state, filtered_derivative
from vdc_core.gains import ArmGains
from vdc_core.model import N_THETA, ChainModel
from vdc_core.rigid_body import regressor_from_z
from vdc_core.signals import ArmMeasurement, VelocityElement
from vdc_core.spatial import motion_cross_batch

N_E = 3  # contact-force estimate f_e_hat: a constant force in P_p axes (Y_e = I_3)


@dataclass(frozen=True)
class ThetaLayout:
    """Slices of the flat estimate vector: links+EE (n+1, 10), q friction (n, 2),
    motor side (n, 3), stiffness (n,), contact force (3,)."""

    n: int

    @property
    def body(self) -> slice:
        return slice(0, (self.n + 1) * N_THETA)

    @property
    def q(self) -> slice:
        s = self.body.stop
        return slice(s, s + 2 * self.n)

    @property
    def phi(self) -> slice:
        s = self.q.stop
        return slice(s, s + 3 * self.n)

    @property
    def kf(self) -> slice:
        s = self.phi.stop
        return slice(s, s + self.n)

    @property
    def e(self) -> slice:
        s = self.kf.stop
        return slice(s, s + N_E)

    @property
    def size(self) -> int:
        return self.e.stop


@dataclass(frozen=True)
class ArmParams:
    """Everything constant of the arm controller.

    Attributes:
        chain: the kinematic/inertial model.
        gains: control and adaptation gains.
        dt: control period [s].
        theta0, rho, lower, upper: initial estimates, update gains and bounds, flat.
        K: velocity feedback per body (n+1, 6): links then EE.
        d1: filtered first differentiator (Butterworth, Section V-A).
    """

    chain: ChainModel
    gains: ArmGains
    dt: float
    layout: ThetaLayout
    theta0: np.ndarray
    rho: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    K: np.ndarray
    d1: LinearFilter
    U_last_ee: np.ndarray
    slices: dict[str, slice]
    g6: np.ndarray


@dataclass
class ArmState:
    """Evolving state: estimates and filter states.

    Attributes:
        theta: flat estimates (see ThetaLayout).
        x_d1: first-derivative filter state over [tau_td/k_f (n), dq (n), V_Pp (6)].
        du_prev: last filtered d/dt(tau_td/k_f) (n,), for the second derivative.
        acc_meas: last filtered [ddq (n); dV_Pp (6)] (measured accelerations).
        started: False until the first tick initialises the filters at rest.
    """

    theta: np.ndarray
    x_d1: np.ndarray
    du_prev: np.ndarray
    acc_meas: np.ndarray
    started: bool = False


@dataclass(slots=True)
class ArmResult:
    """Outputs and intermediate quantities of one tick (for the nodes, telemetry, oracles).

    Per-body arrays have n+1 rows (links 1..n, then the EE); local = body frame.
    Root arrays are in P_p coordinates at P_p's origin.
    """

    tau: np.ndarray  # motor torques, saturated (n,)
    F_r_Pp: np.ndarray  # ^Pp F_r, eq. (11) (6,)
    V: np.ndarray  # ^Bi V local (n+1, 6)
    V_r: np.ndarray  # ^Bi V_r local (n+1, 6)
    dV_r: np.ndarray  # d/dt ^Bi V_r local, without gravity (n+1, 6)
    F_star_r: np.ndarray  # required net forces local (n+1, 6)
    Fcut_r: np.ndarray  # required force at cuts B_1..B_n, T_EE, root coords (n+1, 6)
    Fcut_hat: np.ndarray  # estimated actual force at the same cuts (n+1, 6)
    V_root: np.ndarray  # body twists, root coords (n+1, 6)
    V_r_root: np.ndarray  # required body twists, root coords (n+1, 6)
    U: np.ndarray  # ^Pp U_Bi (n+1, 6, 6)
    tau_t_d: np.ndarray  # desired spring torques (n,)
    phi_r: np.ndarray
    dphi_r: np.ndarray
    ddphi_r: np.ndarray
    f_e_hat: np.ndarray  # contact-force estimate (3,)
    vpf: dict[str, np.ndarray]  # VPF per cutting point, eq. (52)
    e: np.ndarray  # V_r - V per body, local (n+1, 6)
    theta: np.ndarray  # estimates after this tick's update, flat
    s: np.ndarray  # adaptation signals, flat


def _bounds_around(nominal: np.ndarray, rel: float, absolute: float) -> tuple[np.ndarray, np.ndarray]:
    span = rel * np.abs(nominal) + absolute
    return nominal - span, nominal + span


def make_arm_params(chain: ChainModel, gains: ArmGains | None = None, dt: float = 1e-3,
                    ee_mass_max: float = 3.0) -> ArmParams:
    """Assemble the arm controller's constants.

    Bounds: link parameters within +-50 % of nominal (plus a small absolute margin);
    EE mass in [0, ee_mass_max] kg with its moments bounded accordingly; friction in
    [0, 3x nominal + margin]; rotor inertia in [0.5, 2] x nominal; stiffness in
    [0.5, 1.5] x nominal; contact force within +-50 N.
    """
    n = chain.n
    g = gains or ArmGains.for_dof(n)
    lay = ThetaLayout(n)
    th_body = np.vstack([chain.theta_links, chain.theta_ee])
    lo_b, hi_b = _bounds_around(th_body, 0.5, 1e-3)
    lo_b[-1], hi_b[-1] = _ee_bounds(ee_mass_max)
    th_body[-1] = np.clip(th_body[-1], lo_b[-1], hi_b[-1])
    th_q = np.stack([chain.f_vq, chain.f_cq], -1)
    th_phi = np.stack([chain.rotor_inertia, chain.f_vphi, chain.f_cphi], -1)
    theta0 = np.concatenate([th_body.ravel(), th_q.ravel(), th_phi.ravel(), chain.k_f, np.zeros(N_E)])
    lower = np.concatenate([lo_b.ravel(), np.zeros(2 * n),
                            np.stack([0.5 * chain.rotor_inertia, 0 * chain.f_vphi, 0 * chain.f_cphi], -1).ravel(),
                            0.5 * chain.k_f, -50.0 * np.ones(N_E)])
    upper = np.concatenate([hi_b.ravel(), (3 * th_q + 1.0).ravel(),
                            np.stack([2 * chain.rotor_inertia, 3 * chain.f_vphi + 1, 3 * chain.f_cphi + 1], -1).ravel(),
                            1.5 * chain.k_f, 50.0 * np.ones(N_E)])
    rho_body = np.full((n + 1, N_THETA), g.rho_link)
    rho_body[-1] = g.rho_ee
    rho = np.concatenate([rho_body.ravel(), np.full(2 * n, g.rho_q), np.full(3 * n, g.rho_phi),
                          np.full(n, g.rho_kf), np.full(N_E, g.rho_e)])
    K = np.vstack([np.repeat(np.asarray(g.K_B, float)[:, None], 6, 1), np.asarray(g.K_EE, float)[None, :]])
    return ArmParams(chain=chain, gains=g, dt=dt, layout=lay, theta0=theta0, rho=rho, lower=lower, upper=upper,
                     K=K, d1=filtered_derivative(g.lp_cutoff_hz, dt, 4, 1), U_last_ee=pin.SE3(chain.R_last_ee, chain.p_last_ee).dualAction.copy(),
                     slices={k: getattr(lay, k) for k in ("body", "q", "phi", "kf", "e")},
                     g6=np.concatenate([chain.gravity_root, np.zeros(3)]))


def _ee_bounds(m_max: float) -> tuple[np.ndarray, np.ndarray]:
    """EE body: mass in [0, m_max], first moments within m_max x 0.2 m, inertias small."""
    lo = np.array([0.0, *(-0.2 * m_max,) * 3, 0.0, -0.05, 0.0, -0.05, -0.05, 0.0])
    hi = np.array([m_max, *(0.2 * m_max,) * 3, 0.2, 0.05, 0.2, 0.05, 0.05, 0.2])
    return lo, hi


def initial_arm_state(params: ArmParams) -> ArmState:
    """Estimates at their nominal values; filters initialised on the first tick."""
    n = params.chain.n
    return ArmState(theta=params.theta0.copy(), x_d1=np.zeros((params.d1.order, 2 * n + 6)),
                    du_prev=np.zeros(n), acc_meas=np.zeros(n + 6))


def arm_kinematics(params: ArmParams, q: np.ndarray, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
    """^Pp U_Bi (eq. 3) of links 1..n and the EE, (n+1, 6, 6), and the joint axes S (n, 6).

    pinocchio's `SE3.dualAction` is exactly the paper's U: the force transform
    [[R, 0], [skew(p) R, R]] of the placement (R, p) of B_i in P_p. The columns of the
    fixed-base Jacobian are the joint axes [p x a; a] in P_p coordinates.
    """
    pin.computeJointJacobians(params.chain.pin_model, data, q)
    n = params.chain.n
    U = np.empty((n + 1, 6, 6))
    oMi = data.oMi
    for i in range(n):
        U[i] = oMi[i + 1].dualAction
    U[n] = U[n - 1] @ params.U_last_ee
    return U, data.J.reshape(6, n).T  # (eigenpy returns a (6,) vector when n = 1)


def arm_step(params: ArmParams, state: ArmState, meas: ArmMeasurement, vel: VelocityElement,
             data: pin.Data, adapt: bool = True) -> tuple[ArmState, ArmResult]:
    """One control tick of the VDC arm.

    Args:
        params: constants (make_arm_params).
        state: estimates and filter states.
        meas: q, dq, phi, dphi, shape (n,) each.
        vel: the velocity element at P_p (twists in P_p axes) with q_r, dq_r, ddq_r.
        data: pinocchio scratch data of params.chain.pin_model.
        adapt: False freezes every estimate (oracle tests).

    Returns:
        The new state and the tick's result (motor torques, force element at P_p, ...).
    """
    ch, dt = params.chain, params.dt
    n = ch.n
    q, dq, phi, dphi = meas.q, meas.dq, meas.phi, meas.dphi
    q_r, dq_r, ddq_r = vel.q_r, vel.dq_r, vel.ddq_r
    th = state.theta
    sl = params.slices

    # --- kinematics: U of every body in P_p (eq. 3) and the joint axes S_j ------------
    U, S = arm_kinematics(params, q, data)  # ^Pp U_Bi (n+1, 6, 6); joint axes (n, 6)

    # Filter states are initialised at rest on the first tick. The measured accelerations
    # [ddq; dV_Pp] (telemetry: actual-force estimate) are last tick's filter output, a delay
    # of 1 ms behind a 3 Hz low-pass.
    if not state.started:
        x_d1 = derivative_initial_state(params.d1, np.concatenate([np.zeros(n), dq, vel.V]))
        acc_meas = np.zeros(n + 6)
    else:
        x_d1, acc_meas = state.x_d1, state.acc_meas

    # --- eqs. (4), (36): twists; DESIGN 4.3: required accelerations ----------------
    # Root (P_p) coordinates first; one transform to the body frames at the end. The
    # local correction -(V_rel x V_r) is applied in root coordinates, where it reads the
    # same (the motion cross product commutes with U^T).
    rates = np.empty((n, 4))
    rates[:, 0], rates[:, 1], rates[:, 2], rates[:, 3] = dq, dq_r, ddq_r, acc_meas[:n]
    cum = np.add.accumulate(S[:, None, :] * rates[:, :2, None], axis=0)  # (n, 2, 6)
    V_rel = cum[:, 0]  # motion of B_i relative to P_p
    root = np.empty((n + 1, 4, 6))  # V, V_r, a_r, a_meas per body
    root[:n, :2] = np.array((vel.V, vel.V_r)) + cum
    pairs = np.empty((n, 3, 6))
    pairs[:, 0], pairs[:, 1:] = S, root[:n, 1::-1]
    crosses = motion_cross_batch(V_rel[:, None, :], pairs)  # V_rel x [S, V_r, V]
    acc = np.add.accumulate(S[:, None, :] * rates[:, 2:, None] + crosses[:, :1] * rates[:, 1::-1, None], axis=0)
    root[:n, 2:] = np.array((vel.dV_r - params.g6, acc_meas[n:] - params.g6)) + acc - crosses[:, 1:]
    root[n] = root[n - 1]  # the EE is rigidly attached to link n
    loc = root @ U  # eq. (3): ^B V = ^Pp U_B^T ^Pp V, all four stacks at once
    V, V_r = loc[:, 0], loc[:, 1]
    acc_loc = loc[:, 2:]  # d/dt(V_r) - g and the measured counterpart, body frames
    e = V_r - V

    # --- eq. (31): rigid bodies, batched with the actual-force estimate and M e -----
    th_body = th[sl["body"]].reshape(n + 1, N_THETA)
    m = n + 1
    # Two regressors per body, one matmul: Y(a_r, V_r, w) (eq. 31) and Y(a_meas, V, w)
    # (the actual-force estimate for the VPFs).
    z = np.empty((m, 2, 24))
    z[:, :, :6] = acc_loc
    z[:, :, 6:] = (V[:, None, 3:, None] * loc[:, 1::-1, None, :]).reshape(m, 2, 18)
    Y_all = regressor_from_z(z)  # (m, 2, 6, 10)
    YT = (Y_all @ th_body[:, None, :, None])[..., 0].transpose(1, 0, 2)  # (2, m, 6)
    Y = Y_all[:, 0]
    F_star_r = YT[0] + params.K * e
    f_e_hat = th[sl["e"]]

    # --- eqs. (34), (37), (11): backward pass in root coordinates -------------------
    F_loc = np.empty((m, 6, 2))  # required, estimated actual
    F_loc[:, :, 0], F_loc[:, :, 1] = F_star_r, YT[1]
    R_ee = U[n, :3, :3]
    F_loc[n, :3, 0] += f_e_hat @ R_ee  # eq. (25): ^C F_r = T f_e_hat at the EE (C axes = P_p)
    F_root = U @ F_loc
    Fcut = np.add.accumulate(F_root[::-1], axis=0)[::-1]  # cuts B_1..B_n, T_EE: (m, 6, 2)
    tau_F = (S[:, None, :] @ Fcut[:n, :, :1])[:, 0, 0]  # z^T ^Bi F_r = S_i . F (power pairing)

    # --- eq. (38): flexible joints ---------------------------------------------------
    th_q = th[sl["q"]].reshape(n, 2)
    th_phi = th[sl["phi"]].reshape(n, 3)
    kf_hat = th[sl["kf"]]
    Y_q = np.empty((n, 2))
    Y_q[:, 0], Y_q[:, 1] = dq_r, np.sign(dq_r)
    e_q = dq_r - dq
    tau_td = np.add.reduce(Y_q * th_q, axis=1) + tau_F + params.gains.k_vq * e_q
    u = tau_td / kf_hat  # phi_r - q_r (DESIGN 4.4)
    if not state.started:
        x_d1[:, :n] = derivative_initial_state(params.d1, u)
        du_prev = np.zeros(n)
    else:
        du_prev = state.du_prev
    x_d1_new, d1_out = params.d1.step(x_d1, np.concatenate([u, dq, vel.V]))  # [du, ddq, dV_Pp]
    du = d1_out[:n]
    # The filtered 2nd derivative is the difference of the filtered 1st derivative: the
    # same transfer function ((1 - z^-1)/dt)^2 H_lp(z), one filter less.
    ddu = (du - du_prev) / dt
    phi_r = u + q_r
    dphi_r = dq_r + du
    ddphi_r = ddq_r + ddu
    Y_phi = np.empty((n, 3))
    Y_phi[:, 0], Y_phi[:, 1], Y_phi[:, 2] = ddphi_r, dphi_r, np.sign(dphi_r)
    e_phi = dphi_r - dphi
    tau = tau_td + np.add.reduce(Y_phi * th_phi, axis=1) + params.gains.k_vphi * e_phi
    tau = np.minimum(np.maximum(tau, -ch.tau_limit), ch.tau_limit)  # Gen3 limits

    # --- eqs. (29), (32), (39): adaptation signals; Definition 2 --------------------
    s = np.empty(params.layout.size)
    s[sl["body"]] = (e[:, None, :] @ Y).ravel()  # eq. (32): Y^T (V_r - V) per body
    s[sl["q"]] = (Y_q * e_q[:, None]).ravel()
    s[sl["phi"]] = (Y_phi * e_phi[:, None]).ravel()
    s[sl["kf"]] = u * (e_phi - e_q)
    s[sl["e"]] = R_ee @ e[n, :3]  # eq. (29): EE linear velocity error in C (= P_p) axes
    theta_new = projection_step(th, s, params.rho, params.lower, params.upper, dt) if adapt else th

    # --- eq. (52): VPFs at every cutting point; accompanying functions ---------------
    dV_body = root[:, 1] - root[:, 0]  # V_r - V per body, root coords (P_p)
    dF = Fcut[:, :, 0] - Fcut[:, :, 1]  # F_r - F_hat per cut
    # Cut B_i sees body i's velocity, T_i (i >= 2) the proximal body i-1's, T_EE link n's.
    p_B = np.add.reduce(dV_body * dF, axis=1)
    vpf = {"Pp": (vel.V_r - vel.V) @ dF[0], "B": p_B[:n],
           "T": np.add.reduce(dV_body[: n - 1] * dF[1:n], axis=1), "TEE": p_B[n]}

    new_state = ArmState(theta=theta_new, x_d1=x_d1_new, du_prev=du, acc_meas=d1_out[n:], started=True)
    result = ArmResult(tau=tau, F_r_Pp=Fcut[0, :, 0].copy(), V=V, V_r=V_r, dV_r=acc_loc[:, 0] + params.g6 @ U, e=e, theta=theta_new,
        F_star_r=F_star_r, Fcut_r=Fcut[:, :, 0], Fcut_hat=Fcut[:, :, 1], V_root=root[:, 0], V_r_root=root[:, 1],
        U=U, tau_t_d=tau_td, phi_r=phi_r, dphi_r=dphi_r, ddphi_r=ddphi_r, f_e_hat=f_e_hat,
        vpf=vpf, s=s)
    return new_state, result
