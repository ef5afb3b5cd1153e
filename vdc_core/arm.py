"""The VDC arm: EE, n links and n flexible joints (Section III-A/B, eqs. 4, 20-40).

One tick, `arm_step(params, state, meas, vel) -> (state, result)`:

1. Forward velocity pass (eqs. 4, 36, with the platform's twist at P_p, docs/design.md §1.1).
   Written in closed form over the chain instead of recursively: with S_j the axis of
   joint j in P_p coordinates, the twist of body i in P_p coordinates is
   V_Pp + sum_{j<=i} S_j dq_j (a cumulative sum), and ^Bi V = ^Pp U_Bi^T (.) (eq. 3).
   This is the same recursion as (4b)-(4c), evaluated for all bodies at once.
2. Required accelerations (docs/design.md §1.3): d/dt(^Bi V_r) = ^Pp U_Bi^T A_i - (^Bi V_rel,i) x V_r,
   A_i = dV_r,Pp + sum_{j<=i} (S_j ddq_rj + (V_rel,j x S_j) dq_rj), V_rel = motion of B_i
   relative to P_p. Gravity enters as -[g; 0] at the root (RNEA trick, rigid_body.py).
3. Rigid bodies (eq. 31): F*_r = Y theta_hat + K (V_r - V) for every link and the EE.
4. Backward force pass (eqs. 34, 37, 11): the required force at cut B_i is the sum of
   the required net forces of all bodies distal to it (a reverse cumulative sum in P_p
   coordinates), plus the EE contact force estimate ^C F_r = T f_e_hat (eqs. 25-26).
5. Flexible joints (eqs. 38-40) and adaptation of every estimate (Definition 2).
6. VPFs at every cutting point (eq. 52) with the actual forces estimated from the
   model and the filtered measured accelerations (telemetry; oracles use true forces).

Cost is linear in n: one pass down and one pass up the chain, plus per-body and
per-joint work (Section IV-E). Everything after pinocchio's kinematics runs in one
compiled kernel (`_arm_tick`, numba; docs/decisions.md 12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from vdc_core.buffers import BufferLayout, Out, field_index
from vdc_core.filters import LinearFilter, filtered_derivative
from vdc_core.gains import ArmGains
from vdc_core.jit import (
    JIT,
    U_times_vec_add,
    clamp_step,
    filter_step,
    motion_cross_into,
    regressor_into,
    seg,
    vec_times_U_into,
)
from vdc_core.model import N_THETA, ChainModel
from vdc_core.signals import ArmMeasurement, VelocityElement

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
        out_layout: the kernel's output buffer (fields of ArmResult).
        state_views: buffer slices of theta, x_f, du_prev, u_f, acc_meas (the next state).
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
    joint_gains: np.ndarray
    out_layout: BufferLayout
    state_views: tuple[slice, slice, slice, slice, slice]


@dataclass
class ArmState:
    """Evolving state: estimates and filter states.

    Attributes:
        theta: flat estimates (see ThetaLayout).
        x_d1: first-derivative filter state over [tau_td/k_f (n), dq (n), V_Pp (6)].
        du_prev: last filtered d/dt(tau_td/k_f) (n,), for the second derivative.
        u_f: the low-passed tau_td/k_f (n,), phi_r - q_r: the sum of du dt from the filters'
            rest, so that phi_r differences to dphi_r (docs/decisions.md 48).
        acc_meas: last filtered [ddq (n); dV_Pp (6)] (measured accelerations).
        started: False until the first tick initialises the filters at rest.
    """

    theta: np.ndarray
    x_d1: np.ndarray
    du_prev: np.ndarray
    u_f: np.ndarray
    acc_meas: np.ndarray
    started: bool = False


# How far a link's centre of mass may sit from the table's, per axis [m] [D]: cables,
# connectors and slip rings move it by a few centimetres (scenarios/realistic.toml: up to
# 0.02 m); it sets the first moments' bounds, hence their update gain (decision 30).
COM_MARGIN = 0.03
# Below this reference rate a joint counts as at rest and its two Coulomb estimates (link
# and motor side) do not learn [rad/s] [D]: at rest dq_r is lambda_q times the angle noise
# (realistic: |dq_r| 1.2e-4 median, 3.6e-4 at the 99th percentile), so the regressor
# sgn(dq_r) is the noise's sign and the signal's mean is biased by it (docs/decisions.md 39).
COULOMB_REST = 2e-3
# The stiffness estimate's start and lower bound, times the table's k_f [D] (docs/decisions.md
# 43). The torque is sensed, so the law's deflection is tau_t / k_f_hat, and k_f_hat mainly
# scales eq. (38)'s motor loop: its gain on the torque error goes as k_f / k_f_hat. Far above
# the spring's true stiffness that loop loses its damping (at 1.68x the spring the run left
# Table III, at 1.34x it held); far below it the command gets noisy. The start is the softest
# slope of a harmonic drive's curve, K1 = 0.34 / 0.57 of the rated K3 (Harmonic Drive CSF /
# CSG catalogue, RSF-14B 1:50; docs/robot.md §1.4): within 1.34x of a spring 25 % softer than
# that (issue 24's k_f x 0.75). The lower bound: frozen at 0.3, joint 2's command carried 7 %
# of its rating above 50 Hz on `realistic` (the 5 % budget's edge).
KF_START = 0.34 / 0.57
KF_LOWER = 0.3


def _bounds_around(nominal: np.ndarray, rel: float, absolute: float) -> tuple[np.ndarray, np.ndarray]:
    span = rel * np.abs(nominal) + absolute
    return nominal - span, nominal + span


def make_arm_params(chain: ChainModel, gains: ArmGains | None = None, dt: float = 1e-3,
                    ee_mass_max: float = 3.0) -> ArmParams:
    """Assemble the arm controller's constants.

    Bounds: link parameters within +-50 % of nominal (plus a small absolute margin), the
    first moments m c also within 1.5 m COM_MARGIN (a centre of mass displaced by up to
    COM_MARGIN on each axis, at any mass in the +-50 %); EE mass in [0, ee_mass_max] kg with
    its moments bounded accordingly; friction in [0, 3x nominal + margin]; rotor inertia in
    [0.5, 2] x nominal; stiffness in [0.5, 1.5] x nominal; contact force within +-50 N.
    """
    n = chain.n
    g = gains or ArmGains.for_dof(n)
    lay = ThetaLayout(n)
    th_body = np.vstack([chain.theta_links, chain.theta_ee])
    lo_b, hi_b = _bounds_around(th_body, 0.5, 1e-3)
    # m' c' - m c = a m c + m (1 + a) dc for a mass m' = (1 + a) m and a COM moved by dc: the
    # +-50 % covers the first term only, and a first moment whose nominal is ~0 had +-1e-3
    # kg m, which excluded realistic's own links (docs/decisions.md 39).
    mc_span = 1.5 * th_body[:-1, :1] * COM_MARGIN
    lo_b[:-1, 1:4] -= mc_span
    hi_b[:-1, 1:4] += mc_span
    lo_b[-1], hi_b[-1] = _ee_bounds(ee_mass_max)
    th_body[-1] = np.clip(th_body[-1], lo_b[-1], hi_b[-1])
    th_q = np.stack([chain.f_vq, chain.f_cq], -1)
    th_phi = np.stack([chain.rotor_inertia, chain.f_vphi, chain.f_cphi], -1)
    theta0 = np.concatenate([th_body.ravel(), th_q.ravel(), th_phi.ravel(), KF_START * chain.k_f, np.zeros(N_E)])
    lower = np.concatenate([lo_b.ravel(), np.zeros(2 * n),
                            np.stack([0.5 * chain.rotor_inertia, 0 * chain.f_vphi, 0 * chain.f_cphi], -1).ravel(),
                            KF_LOWER * chain.k_f, -50.0 * np.ones(N_E)])
    upper = np.concatenate([hi_b.ravel(), (3 * th_q + 1.0).ravel(),
                            np.stack([2 * chain.rotor_inertia, 3 * chain.f_vphi + 1, 3 * chain.f_cphi + 1], -1).ravel(),
                            1.5 * chain.k_f, 50.0 * np.ones(N_E)])
    rho_body = np.full((n + 1, N_THETA), g.rho_link)
    rho_body[-1] = g.rho_ee
    rho_phi = np.tile([g.rho_rotor, g.rho_phi, g.rho_phi], n)  # B, f_vphi, f_cphi per joint
    rho = np.concatenate([rho_body.ravel(), np.full(2 * n, g.rho_q), rho_phi, np.full(n, g.rho_kf),
                          np.full(N_E, g.rho_e)])
    # Per parameter, the group's gain times the square of its bound half-width (a prior
    # variance): every estimate crosses its own admissible range on the group's time
    # scale, whatever its units (docs/decisions.md, "Adaptation gains").
    rho = rho * (0.5 * (upper - lower)) ** 2
    K = np.vstack([np.repeat(np.asarray(g.K_B, float)[:, None], 6, 1), np.asarray(g.K_EE, float)[None, :]])
    d1 = filtered_derivative(g.lp_cutoff_hz, dt, 4, 1)
    layout = arm_output_layout(n, lay.size, d1.order)
    return ArmParams(chain=chain, gains=g, dt=dt, layout=lay, theta0=theta0, rho=rho, lower=lower, upper=upper,
                     K=K, d1=d1,
                     U_last_ee=pin.SE3(chain.R_last_ee, chain.p_last_ee).dualAction.copy(),
                     slices={k: getattr(lay, k) for k in ("body", "q", "phi", "kf", "e")},
                     g6=np.concatenate([chain.gravity_root, np.zeros(3)]),
                     joint_gains=np.array((g.k_vq, g.k_vphi, chain.tau_limit), dtype=float),
                     out_layout=layout,
                     state_views=tuple(layout.slice(k) for k in ("theta", "x_f", "du_prev", "u_f", "acc_meas")))


def _ee_bounds(m_max: float) -> tuple[np.ndarray, np.ndarray]:
    """EE body: mass in [0, m_max], first moments within m_max x 0.2 m, inertias small."""
    lo = np.array([0.0, *(-0.2 * m_max,) * 3, 0.0, -0.05, 0.0, -0.05, -0.05, 0.0])
    hi = np.array([m_max, *(0.2 * m_max,) * 3, 0.2, 0.05, 0.2, 0.05, 0.05, 0.2])
    return lo, hi


def initial_arm_state(params: ArmParams) -> ArmState:
    """Estimates at their nominal values; filters initialised on the first tick."""
    n = params.chain.n
    return ArmState(theta=params.theta0.copy(), x_d1=np.zeros((params.d1.order, 2 * n + 6)),
                    du_prev=np.zeros(n), u_f=np.zeros(n), acc_meas=np.zeros(n + 6))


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


@dataclass(slots=True)
class ArmResult:
    """One tick's outputs: typed views of the flat buffer the kernel filled.

    The `Out` fields below declare that buffer (in order, with their shapes in n joints,
    m = n + 1 bodies, n_theta estimates and the filter order); `arm_output_layout` and
    the kernel's indices are derived from them. Per-body arrays have m rows (links 1..n,
    then the EE); local = body frame. Root arrays are in P_p coordinates at P_p's origin.

    Attributes:
        buf: the flat buffer.
        layout: its layout (params.out_layout).
        U: ^Pp U_Bi (m, 6, 6) of links and the EE (eq. 3).
        f_e_hat: the contact-force estimate used this tick (3,), P_p axes (eqs. 25-26).
    """

    buf: np.ndarray
    layout: BufferLayout
    U: np.ndarray
    f_e_hat: np.ndarray

    tau = Out("n")  # motor torques, saturated at the Gen3 limits (eq. 38)
    F_r_Pp = Out(6)  # required force at P_p, P_p coordinates (eq. 11)
    V = Out("m", 6)  # body twists, local (eq. 4)
    V_r = Out("m", 6)  # required twists, local (eq. 36)
    dV_r = Out("m", 6)  # d/dt V_r, local
    F_star_r = Out("m", 6)  # required net forces, local (eq. 31)
    Fcut_r = Out("m", 6)  # required force at cuts B_1..B_n, T_EE, root coords (eqs. 34, 37)
    Fcut_hat = Out("m", 6)  # estimated actual force at the same cuts, root coords
    V_root = Out("m", 6)  # body twists, root coords
    V_r_root = Out("m", 6)  # required twists, root coords
    tau_t_d = Out("n")  # desired joint torques tau_td (eq. 38)
    phi_r = Out("n")  # required motor angles (eq. 38)
    dphi_r = Out("n")
    ddphi_r = Out("n")
    vpf_Pp = Out(1)  # VPF at P_p (eq. 52)
    vpf_B = Out("n")  # VPFs at the cuts B_i
    vpf_T = Out("n - 1")  # VPFs at the cuts T_2..T_n
    vpf_TEE = Out(1)  # VPF at T_EE
    e = Out("m", 6)  # V_r - V, local
    theta = Out("n_theta")  # estimates after the update (ThetaLayout)
    s = Out("n_theta")  # adaptation signals (eqs. 29, 32, 39)
    acc_meas = Out("n + 6")  # filtered measured [ddq; dV_Pp] (next state)
    x_f = Out("order", "2 * n + 6")  # derivative filter state (next state)
    du_prev = Out("n")  # last filtered d/dt(tau_td / k_f) (next state)
    u_f = Out("n")  # low-passed tau_td / k_f = phi_r - q_r (next state)

    @property
    def vpf(self) -> dict[str, np.ndarray]:
        """VPFs at every cutting point (eq. 52): Pp, B (n,), T (n - 1,), TEE."""
        return {"Pp": self.vpf_Pp[0], "B": self.vpf_B, "T": self.vpf_T, "TEE": self.vpf_TEE[0]}


O = field_index(ArmResult)  # the kernel's index of each output field: off[O.tau] .. off[O.tau + 1]


def arm_output_layout(n: int, n_theta: int, filter_order: int) -> BufferLayout:
    """The kernel's output buffer for n joints: the `Out` fields of ArmResult."""
    return BufferLayout.of_record(ArmResult, n=n, m=n + 1, n_theta=n_theta, order=filter_order)


@njit(**JIT)
def _arm_tick(U, S, meas, vel6, acc_meas, theta, x_f0, du_prev0, u_f0, K, g6, rho, lower, upper, gains, fA, fB, fC, fD,
              started, dt, ticks, adapt, off, out):
    """The arm law after kinematics, writing every output into `out` (offsets `off`, fields O).

    The numpy form that reads like the paper is `vdc_core.testing.reference_ticks.arm_tick_reference`.

    Args (n joints, m = n + 1 bodies: links then the EE):
        U: ^Pp U_Bi (m, 6, 6); S: joint axes in P_p coordinates (n, 6).
        meas: rows q, dq, phi, dphi, q_r, dq_r, ddq_r, dq_frame (8, n).
        vel6: rows V_Pp, V_r_Pp, dV_r_Pp (3, 6).
        theta: estimates, ThetaLayout: bodies (m, 10), Y_q (n, 2), Y_phi (n, 3), k_f (n,), f_e (3,).
        gains: rows k_vq, k_vphi, tau_limit (3, n).
        ticks: ticks since the previous step (1 unless states were lost or passed over):
            the filter bank steps through the ticks it did not see.
        off: params.out_layout.offsets.
    """
    n = S.shape[0]
    m = n + 1
    nb = m * N_THETA
    dq, dphi, dq_f = meas[1], meas[3], meas[7]
    q_r, dq_r, ddq_r = meas[4], meas[5], meas[6]
    V_Pp, V_r_Pp, dV_r_Pp = vel6[0], vel6[1], vel6[2]
    k_vq, k_vphi, tau_lim = gains[0], gains[1], gains[2]
    V0 = seg(out, off, O.V_root).reshape(m, 6)
    Vr0 = seg(out, off, O.V_r_root).reshape(m, 6)

    # --- eqs. (4), (36) and docs/design.md §1.3, in P_p coordinates --------------------------
    A0 = np.empty((m, 2, 6))  # d/dt V_r - g and measured d/dt V - g, root coordinates
    V_rel, Vr_rel, A_r, A_m = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)
    W_rel = np.zeros(6)  # how the frame of B_i turned relative to P_p over the tick (dq_frame)
    S_dot, c1, c2 = np.empty(6), np.empty(6), np.empty(6)
    for i in range(n):
        for k in range(6):
            V_rel[k] += S[i, k] * dq[i]  # motion of B_i relative to P_p
            W_rel[k] += S[i, k] * dq_f[i]
            Vr_rel[k] += S[i, k] * dq_r[i]
            V0[i, k] = V_Pp[k] + V_rel[k]
            Vr0[i, k] = V_r_Pp[k] + Vr_rel[k]
        motion_cross_into(W_rel, S[i], S_dot)  # the axis moves with the proximal chain
        motion_cross_into(W_rel, Vr0[i], c1)
        motion_cross_into(W_rel, V0[i], c2)
        for k in range(6):
            A_r[k] += S[i, k] * ddq_r[i] + S_dot[k] * dq_r[i]
            A_m[k] += S[i, k] * acc_meas[i] + S_dot[k] * dq[i]
            # body-frame derivative: ^Bi dV_r = U^T (A - V_rel x V_r) (the cross commutes with U^T)
            A0[i, 0, k] = dV_r_Pp[k] - g6[k] + A_r[k] - c1[k]
            A0[i, 1, k] = acc_meas[n + k] - g6[k] + A_m[k] - c2[k]
    V0[n], Vr0[n], A0[n] = V0[n - 1], Vr0[n - 1], A0[n - 1]  # the EE is rigidly attached to link n
    V = seg(out, off, O.V).reshape(m, 6)
    V_r = seg(out, off, O.V_r).reshape(m, 6)
    e = seg(out, off, O.e).reshape(m, 6)
    dV_r = seg(out, off, O.dV_r).reshape(m, 6)
    a_r, a_m, g_loc = np.empty((m, 6)), np.empty((m, 6)), np.empty(6)
    for b in range(m):  # eq. (3): ^B V = ^Pp U_B^T ^Pp V
        vec_times_U_into(V0[b], U[b], V[b])
        vec_times_U_into(Vr0[b], U[b], V_r[b])
        vec_times_U_into(A0[b, 0], U[b], a_r[b])
        vec_times_U_into(A0[b, 1], U[b], a_m[b])
        vec_times_U_into(g6, U[b], g_loc)
        for k in range(6):
            e[b, k] = V_r[b, k] - V[b, k]
            dV_r[b, k] = a_r[b, k] + g_loc[k]  # the required acceleration itself

    # --- eq. (31): required net forces; the actual-force estimate; s = Y^T e (eq. 32)
    # This is jit.rigid_body_force_into (the platform's block) fused with the estimate
    # Y(a_m, V, w) theta: the two sums side by side cost 1.3 us less per tick than two
    # helper calls (measured). test_reference_ticks checks both against the numpy forms.
    s = seg(out, off, O.s)
    F_star_r = seg(out, off, O.F_star_r).reshape(m, 6)
    F_star_hat = np.empty((m, 6))
    Y, Y_hat = np.empty((6, N_THETA)), np.empty((6, N_THETA))
    for b in range(m):
        th_b = theta[b * N_THETA:(b + 1) * N_THETA]
        regressor_into(a_r[b], V_r[b], V[b, 3:], Y)
        regressor_into(a_m[b], V[b], V[b, 3:], Y_hat)
        for r in range(6):
            acc, acc_h = K[b, r] * e[b, r], 0.0
            for c in range(N_THETA):
                acc += Y[r, c] * th_b[c]
                acc_h += Y_hat[r, c] * th_b[c]
            F_star_r[b, r], F_star_hat[b, r] = acc, acc_h
        for c in range(N_THETA):
            acc = 0.0
            for r in range(6):
                acc += Y[r, c] * e[b, r]
            s[b * N_THETA + c] = acc

    # --- eqs. (25), (34), (37), (11): backward pass in P_p coordinates ----------------
    o_e = nb + 6 * n
    F_ee = F_star_r[n].copy()
    for r in range(3):  # ^C F_r = T f_e_hat at the EE, C axes = P_p axes: add R_ee^T f_e
        F_ee[r] += U[n, 0, r] * theta[o_e] + U[n, 1, r] * theta[o_e + 1] + U[n, 2, r] * theta[o_e + 2]
    Fcut_r = seg(out, off, O.Fcut_r).reshape(m, 6)
    Fcut_h = seg(out, off, O.Fcut_hat).reshape(m, 6)
    Fcut_r[n] = 0.0
    Fcut_h[n] = 0.0
    U_times_vec_add(U[n], F_ee, Fcut_r[n])
    U_times_vec_add(U[n], F_star_hat[n], Fcut_h[n])
    for b in range(n - 1, -1, -1):
        Fcut_r[b] = Fcut_r[b + 1]
        Fcut_h[b] = Fcut_h[b + 1]
        U_times_vec_add(U[b], F_star_r[b], Fcut_r[b])
        U_times_vec_add(U[b], F_star_hat[b], Fcut_h[b])
    seg(out, off, O.F_r_Pp)[:] = Fcut_r[0]  # eq. (11)

    # --- eq. (38): flexible joints; docs/design.md §1.4 ---------------------------------------
    o_q, o_p, o_k = nb, nb + 2 * n, nb + 5 * n
    tau_td = seg(out, off, O.tau_t_d)
    u = np.empty(n)
    for i in range(n):
        sg = np.sign(dq_r[i])
        tau_F = 0.0  # z^T ^Bi F_r = S_i . F (power pairing)
        for k in range(6):
            tau_F += S[i, k] * Fcut_r[i, k]
        e_q = dq_r[i] - dq[i]
        tau_td[i] = theta[o_q + 2 * i] * dq_r[i] + theta[o_q + 2 * i + 1] * sg + tau_F + k_vq[i] * e_q
        u[i] = tau_td[i] / theta[o_k + i]  # phi_r - q_r
        s[o_q + 2 * i], s[o_q + 2 * i + 1] = dq_r[i] * e_q, sg * e_q  # eq. (39)
    bank_in = np.empty(2 * n + 6)
    bank_in[:n], bank_in[n:2 * n], bank_in[2 * n:] = u, dq, V_Pp
    x_f = seg(out, off, O.x_f).reshape(x_f0.shape)
    du_prev = seg(out, off, O.du_prev)
    u_f = seg(out, off, O.u_f)
    if started:
        x_f[:, :] = x_f0
        du_prev[:] = du_prev0
        u_f[:] = u_f0
    else:  # filters at rest (filters.derivative_initial_state): zero derivatives, u_f = u
        x_f[:, :] = 0.0
        x_f[fA.shape[0] - 1, :] = bank_in
        du_prev[:] = 0.0
        u_f[:] = u
    bank_out = np.empty(2 * n + 6)
    if started and ticks > 1:  # the ticks not seen: the bank steps through the input's straight line
        last_in = x_f[fA.shape[0] - 1, :].copy()  # the difference stage's past input: the last step's
        seen = np.empty(2 * n + 6)
        for j in range(1, ticks):
            w = j / ticks
            for c in range(2 * n + 6):
                seen[c] = last_in[c] + (bank_in[c] - last_in[c]) * w
            filter_step(fA, fB, fC, fD, x_f, seen, bank_out)
            du_prev[:] = bank_out[:n]  # ddphi_r below differences du over the last tick only
            for i in range(n):
                u_f[i] += bank_out[i] * dt
    filter_step(fA, fB, fC, fD, x_f, bank_in, bank_out)  # [du, ddq_meas, dV_Pp_meas]
    seg(out, off, O.acc_meas)[:] = bank_out[n:]
    tau = seg(out, off, O.tau)
    phi_r = seg(out, off, O.phi_r)
    dphi_r = seg(out, off, O.dphi_r)
    ddphi_r = seg(out, off, O.ddphi_r)
    for i in range(n):
        du = bank_out[i]
        # phi_r from the low-passed u, the sum of du dt: then phi_r - q_r differences to
        # dphi_r - dq_r exactly, as eq. (38)'s required motor angle and velocity must
        # (with u unfiltered they differed by the 3 Hz filter's lag; decision 48)
        u_f[i] += du * dt
        phi_r[i] = u_f[i] + q_r[i]
        dphi_r[i] = dq_r[i] + du
        ddphi_r[i] = ddq_r[i] + (du - du_prev[i]) / dt  # ((1 - z^-1)/dt)^2 H_lp: one filter less
        du_prev[i] = du
        sg = np.sign(dphi_r[i])
        e_p = dphi_r[i] - dphi[i]
        e_q = dq_r[i] - dq[i]
        t = (tau_td[i] + theta[o_p + 3 * i] * ddphi_r[i] + theta[o_p + 3 * i + 1] * dphi_r[i]
             + theta[o_p + 3 * i + 2] * sg + k_vphi[i] * e_p)
        tau[i] = min(max(t, -tau_lim[i]), tau_lim[i])  # Gen3 limits
        s[o_p + 3 * i], s[o_p + 3 * i + 1], s[o_p + 3 * i + 2] = ddphi_r[i] * e_p, dphi_r[i] * e_p, sg * e_p
        s[o_k + i] = u_f[i] * (e_p - e_q)  # eq. (39), s_kf, with u = phi_r - q_r
        if abs(t) > tau_lim[i]:  # saturated: the applied torque is not the law's, so the joint's
            for c in range(2):  # own estimates do not learn from this tick (no windup)
                s[o_q + 2 * i + c] = 0.0
            for c in range(3):
                s[o_p + 3 * i + c] = 0.0
            s[o_k + i] = 0.0
        if abs(dq_r[i]) <= COULOMB_REST:  # the joint's reference is at rest: sgn(dq_r) of noise,
            s[o_q + 2 * i + 1] = 0.0  # its Coulomb estimates do not learn (decision 39)
            s[o_p + 3 * i + 2] = 0.0
    for r in range(3):  # eq. (29): EE linear velocity error in C (= P_p) axes, R_ee e_v
        s[o_e + r] = U[n, r, 0] * e[n, 0] + U[n, r, 1] * e[n, 1] + U[n, r, 2] * e[n, 2]

    # --- Definition 2 -------------------------------------------------------------------
    theta_new = seg(out, off, O.theta)
    theta_new[:] = theta
    if adapt:
        clamp_step(theta_new, s, rho, lower, upper, dt)

    # --- eq. (52): VPFs. Cut B_i sees body i's velocity; T_i (i >= 2) body i-1's; T_EE link n's.
    p_Pp, p_TEE = 0.0, 0.0
    for k in range(6):
        p_Pp += (V_r_Pp[k] - V_Pp[k]) * (Fcut_r[0, k] - Fcut_h[0, k])
        p_TEE += (Vr0[n, k] - V0[n, k]) * (Fcut_r[n, k] - Fcut_h[n, k])
    out[off[O.vpf_Pp]], out[off[O.vpf_TEE]] = p_Pp, p_TEE
    vpf_B, vpf_T = seg(out, off, O.vpf_B), seg(out, off, O.vpf_T)
    for i in range(n):
        acc, acc_t = 0.0, 0.0
        for k in range(6):
            dFk = Fcut_r[i, k] - Fcut_h[i, k]
            acc += (Vr0[i, k] - V0[i, k]) * dFk
            if i >= 1:
                acc_t += (Vr0[i - 1, k] - V0[i - 1, k]) * dFk
        vpf_B[i] = acc
        if i >= 1:
            vpf_T[i - 1] = acc_t


def arm_step(params: ArmParams, state: ArmState, meas: ArmMeasurement, vel: VelocityElement,
             data: pin.Data, adapt: bool = True, ticks: int = 1) -> tuple[ArmState, ArmResult]:
    """One control tick of the VDC arm.

    Args:
        params: constants (make_arm_params).
        state: estimates and filter states.
        meas: q, dq, phi, dphi (and dq_frame, else dq), shape (n,) each.
        vel: the velocity element at P_p (twists in P_p axes) with q_r, dq_r, ddq_r.
        data: pinocchio scratch data of params.chain.pin_model.
        adapt: False freezes every estimate (oracle tests).
        ticks: ticks since the previous step; the filtered derivatives step through the
            ones not seen, on the straight line between the two steps' inputs (decision 47).

    Returns:
        The new state and the tick's result (motor torques, force element at P_p, ...).
    """
    U, S = arm_kinematics(params, meas.q, data)  # ^Pp U_Bi (n+1, 6, 6); joint axes (n, 6)
    lay = params.out_layout
    buf = np.empty(lay.size)
    f = params.d1
    dq_frame = meas.dq if meas.dq_frame is None else meas.dq_frame
    rows8 = np.array((meas.q, meas.dq, meas.phi, meas.dphi, vel.q_r, vel.dq_r, vel.ddq_r, dq_frame))
    _arm_tick(U, np.ascontiguousarray(S), rows8, np.array((vel.V, vel.V_r, vel.dV_r)), state.acc_meas, state.theta,
              state.x_d1, state.du_prev, state.u_f,
              params.K, params.g6, params.rho, params.lower, params.upper, params.joint_gains, f.A, f.B, f.C, f.D,
              state.started, params.dt, int(ticks), adapt, lay.offsets, buf)
    sv = params.state_views
    new_state = ArmState(theta=buf[sv[0]], x_d1=buf[sv[1]].reshape(state.x_d1.shape), du_prev=buf[sv[2]],
                         u_f=buf[sv[3]], acc_meas=buf[sv[4]], started=True)
    return new_state, ArmResult(buf, lay, U, state.theta[params.slices["e"]])
