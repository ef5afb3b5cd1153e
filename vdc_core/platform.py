"""The VDC Mecanum platform: MP body, four wheels, four rigid wheel joints and the
virtual manipulator (Section III-C, eqs. 12-19, 41-51).

One tick, `platform_step(params, state, inputs) -> (state, result)`:

1. Velocities: ^Pc V of the body (planar), ^Wi V = z w_i + ^Ai U_Wi^T ^Ai V (eq. 12) and
   the required ^Wi V_r (eq. 41) from the required body twist (eq. 49) and wheel rates.
2. Rigid bodies (eq. 31 at Pc, eq. 43 at W_i): F*_r = Y theta_hat + K (V_r - V).
3. Force pass (eqs. 44, 45, 50, 51; docs/design.md §1.5): the wheels must deliver, at Pc, the
   body's own F*_r, the arm's required force transported from P_p and the virtual
   manipulator term -^Pc F_r = K_vm (V_r - V); with the wheels' own F*_r this is the
   wrench the contacts carry. Planar part (fx, fy, mz) by the minimum-norm Mecanum
   traction map, out-of-plane part (fz, mx, my) by minimum-norm normal forces (the
   constraint forces phi_i,d of eq. 45), after the motion-space part T_c Y_c theta_c_hat
   of eq. (45): the rollers' resistance along each contact's free direction.
4. Wheel joints (eq. 46): tau_i = Y_A theta_A + z^T ^Ai F_r + k_A (w_ir - w_i); adaptation
   (eqs. 47-48, the rigid-body counterparts, and s_c = Y_c^T (chi_r - chi) of eq. 45).
5. VPFs at Pc (eq. 77, exact since ^Pc F = 0) and at P_p when the base F/T is measured.

The contact's free direction (eqs. 13, 42) is the ground-plane direction perpendicular to
the contact roller's axis (`N_FREE`): chi_i is the wheel's contact-point velocity along it,
and psi_i = Y_c theta_c with Y_c = [chi_r, sign(chi_r)], theta_c = (viscous, Coulomb) roller
resistance, the force the wheel exerts on the ground along chi (docs/decisions.md 44).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from vdc_core.buffers import BufferLayout, Out, field_index
from vdc_core.gains import PlatformGains
from vdc_core.jit import (
    JIT,
    U_times_vec_add,
    clamp_step,
    motion_cross_into,
    readonly,
    rigid_body_force_into,
    seg,
    vec_times_U_into,
)
from vdc_core.mecanum import N_FREE, ROLLER_SIGN, min_norm_traction
from vdc_core.model import (
    N_PLATFORM_THETA,
    N_THETA,
    PLATFORM_O_A,
    PLATFORM_O_C,
    dynamic_parameters,
    platform_body_inertia,
    wheel_inertia,
)
from vdc_core.robot_params import ROBOT, RobotParams, rpy_to_matrix

N_BODIES = 5  # Pc, W_fl, W_fr, W_bl, W_br
O_A, O_C = PLATFORM_O_A, PLATFORM_O_C  # where theta_A and theta_c start in the flat estimates


@dataclass(frozen=True)
class PlatformControllerParams:
    """Constants of the platform controller.

    Attributes:
        robot: the parameter table.
        gains: gains (Table II + ours).
        dt: control period [s].
        U_Pc_A: ^Pc U_Ai (4, 6, 6), wheel-joint cuts on the body.
        S: wheel spin axes [p x a; a] in Pc coordinates (4, 6).
        U_Pc_Pp: ^Pc U_Pp (6, 6).
        contacts: contact points in Pc (4, 3).
        normal_pinv: pinv of the map normal forces -> (fz, mx, my), (4, 3).
        theta0, rho, lower, upper: flat estimates [Pc (10), W (4x10), A (4x3), c (4x2)].
        K: velocity gains per body (5, 6).
        g6: [gravity in Pc; 0].
        UW_c, UW_s, UW_1: ^Pc U_Wi = cos(beta) UW_c + sin(beta) UW_s + UW_1, (4, 6, 6) each.
        contact_force: (12, 6), wheel-on-ground forces at C_i (Pc axes) from the wrench D.
        contact_wrench: (24, 6), the same forces as wrenches at Pc.
        free_wrench: (4, 6), the wrench at Pc of a unit force along contact i's free direction.
    """

    robot: RobotParams
    gains: PlatformGains
    dt: float
    U_Pc_A: np.ndarray
    S: np.ndarray
    U_Pc_Pp: np.ndarray
    contacts: np.ndarray
    normal_pinv: np.ndarray
    theta0: np.ndarray
    rho: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    K: np.ndarray
    g6: np.ndarray
    UW_c: np.ndarray
    UW_s: np.ndarray
    UW_1: np.ndarray
    contact_force: np.ndarray
    contact_wrench: np.ndarray
    K_vm: np.ndarray
    free_wrench: np.ndarray


def _contact_maps(pf, contacts: np.ndarray, normal_pinv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear maps from the wheel-on-ground wrench D (at Pc) to the contact forces (docs/design.md §1.5).

    Planar part (fx, fy, mz): minimum-norm tractions t_i along (1, s_i) (mecanum.py).
    Out-of-plane part (fz, mx, my): minimum-norm normal forces, after the moments that the
    tractions make about Pc (the contacts lie R_w below it).
    """
    forces = np.zeros((4, 3, 6))
    for k in range(6):
        D = np.zeros(6)
        D[k] = 1.0
        t = min_norm_traction(D[[0, 1, 5]], pf)
        f = np.zeros((4, 3))
        f[:, 0], f[:, 1] = t, ROLLER_SIGN * t
        m_trac = np.cross(contacts, f).sum(axis=0)
        f[:, 2] = normal_pinv @ np.array([D[2], D[3] - m_trac[0], D[4] - m_trac[1]])
        forces[:, :, k] = f
    wrench = np.concatenate([forces, np.cross(contacts[:, :, None], forces, axis=1)], axis=1)
    return forces.reshape(12, 6), wrench.reshape(24, 6)


@dataclass
class PlatformState:
    """Estimates (flat) of the platform controller."""

    theta: np.ndarray


@dataclass(slots=True)
class PlatformInputs:
    """One tick's inputs.

    Attributes:
        twist: measured body twist (vx, vy, wz) in Pc axes (3,).
        wheel_angle, wheel_rate: measured wheel spin angles and rates (4,).
        xi_r, dxi_r: required body twist (vx, vy, wz) and its derivative (3,).
        omega_r, domega_r: required wheel rates and their derivatives (4,).
        F_r_Pp: the arm's required force at P_p (eq. 11), P_p coordinates (6,).
        F_Pp_measured: base F/T at P_p if available (6,), for the VPF at P_p.
    """

    twist: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray
    xi_r: np.ndarray
    dxi_r: np.ndarray
    omega_r: np.ndarray
    domega_r: np.ndarray
    F_r_Pp: np.ndarray
    F_Pp_measured: np.ndarray | None = None


@dataclass(slots=True)
class PlatformResult:
    """Outputs and intermediate quantities of one tick (Pc coordinates unless noted).

    The `Out` fields are typed views of the flat buffer the kernel filled; they declare
    that buffer (PLATFORM_LAYOUT and the kernel's indices are derived from them).

    Attributes:
        buf, layout: the flat buffer and its layout (PLATFORM_LAYOUT).
        V_Pc, V_r_Pc, dV_r_Pc: ^Pc V, ^Pc V_r and d/dt ^Pc V_r (6,).
        vpf: VPFs: "Pc" (eq. 77), and "Pp" when the base F/T is measured.
    """

    buf: np.ndarray
    layout: BufferLayout
    V_Pc: np.ndarray
    V_r_Pc: np.ndarray
    dV_r_Pc: np.ndarray
    vpf: dict[str, np.ndarray]

    tau = Out(4)  # wheel torques tau_mp (eq. 46)
    V = Out(5, 6)  # body twists, local: Pc then W_i
    V_r = Out(5, 6)  # required twists, local
    F_star_r = Out(5, 6)  # required net forces, local
    F_A_r = Out(4, 6)  # required force at the wheel-joint cuts A_i, Pc coordinates
    F_Pc_r = Out(6)  # virtual manipulator's required force, eq. (51)
    contact = Out(4, 3)  # wheel-on-ground forces at C_i, Pc axes
    theta = Out("n_theta")  # estimates after the update [Pc (10), W (4x10), A (4x3), c (4x2)]
    chi = Out(2, 4)  # rows chi_r, chi: the contacts' required and measured free-direction velocity (eq. 42)
    vpf_Pc = Out(1)  # VPF at Pc (eq. 77)


PLATFORM_LAYOUT = BufferLayout.of_record(PlatformResult, n_theta=N_PLATFORM_THETA)
O = field_index(PlatformResult)  # the kernel's index of each output field


# Upper bounds of theta_c per contact: 40 N s/m viscous, 20 N Coulomb [D]: up to 40 N of
# roller resistance at 0.5 m/s, 8 % of a wheel's share (494 N) of the robot's weight.
THETA_C_UPPER = np.array([40.0, 20.0])


def make_platform_params(robot: RobotParams = ROBOT, gains: PlatformGains | None = None,
                         dt: float = 1e-3) -> PlatformControllerParams:
    """Assemble the platform controller's constants from the parameter table.

    Nominal wheel-joint parameters are the admittance's inertia and damping: through the
    velocity-controlled drive and the admittance interface, the wheel joint responds to
    tau_mp as M_mp dw + D_mp w = tau (Section V-A).
    """
    g = gains or PlatformGains()
    pf = robot.platform
    R_pc_a = rpy_to_matrix((-np.pi / 2, 0.0, 0.0))  # A_i z axis = body +y (spin axis)
    U_Pc_A = np.stack([pin.SE3(R_pc_a, pw).dualAction for pw in pf.wheel_positions])
    a = np.array([0.0, 1.0, 0.0])
    S = np.stack([np.concatenate([np.cross(pw, a), a]) for pw in pf.wheel_positions])
    contacts = pf.wheel_positions - np.array([0.0, 0.0, pf.wheel_radius])
    # Normal forces n_i at the contacts -> (fz, mx, my) at Pc.
    N = np.stack([np.ones(4), contacts[:, 1], -contacts[:, 0]])
    th_pc = dynamic_parameters(platform_body_inertia(robot))
    th_w = dynamic_parameters(wheel_inertia(robot))
    th_a = np.array([robot.admittance.inertia, robot.admittance.damping, 0.0])
    theta0 = np.concatenate([th_pc, np.tile(th_w, 4), np.tile(th_a, 4), np.zeros(8)])
    span = 0.5 * np.abs(theta0) + 1e-3
    lower, upper = theta0 - span, theta0 + span
    lo_a, hi_a = np.array([0.0, 0.0, 0.0]), np.array([3 * th_a[0], 3 * th_a[1], 2.0])
    lower[O_A:O_C], upper[O_A:O_C] = np.tile(lo_a, 4), np.tile(hi_a, 4)
    # theta_c starts at 0 (the nominal rollers turn freely) and cannot go negative (a
    # resistance); its upper bound is a design choice (docs/decisions.md 44).
    lower[O_C:], upper[O_C:] = 0.0, np.tile(THETA_C_UPPER, 4)
    rho = np.concatenate([np.full(N_THETA, g.rho_pc), np.full(4 * N_THETA, g.rho_w), np.full(12, g.rho_A),
                          np.full(8, g.rho_c)])
    K = np.vstack([np.asarray(g.K_Pc, float), np.tile(np.asarray(g.K_W, float), (4, 1))])
    # ^Ai U_Wi(beta) = blockdiag(Rz(beta), Rz(beta)) = cos(beta) Bc + sin(beta) Bs + B1.
    Bc, Bs, B1 = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6))
    for b in (0, 3):
        Bc[b, b] = Bc[b + 1, b + 1] = 1.0
        Bs[b, b + 1], Bs[b + 1, b] = -1.0, 1.0
        B1[b + 2, b + 2] = 1.0
    normal_pinv = np.linalg.pinv(N)
    cf, cw = _contact_maps(pf, contacts, normal_pinv)
    free_wrench = np.concatenate([N_FREE, np.cross(contacts, N_FREE)], axis=1)
    return PlatformControllerParams(robot=robot, gains=g, dt=dt, U_Pc_A=U_Pc_A, S=S,
                          U_Pc_Pp=pin.SE3(np.eye(3), pf.arm_mount).dualAction.copy(), contacts=contacts,
                          normal_pinv=normal_pinv, theta0=theta0, rho=rho, lower=lower, upper=upper, K=K,
                          g6=np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]), UW_c=U_Pc_A @ Bc, UW_s=U_Pc_A @ Bs,
                          UW_1=U_Pc_A @ B1, contact_force=cf, contact_wrench=cw,
                          K_vm=np.asarray(g.K_vm, dtype=float).copy(), free_wrench=free_wrench)


def initial_platform_state(params: PlatformControllerParams) -> PlatformState:
    return PlatformState(theta=params.theta0.copy())


_PLANAR = np.array([0, 1, 5])  # where (vx, vy, wz) sit in a twist [v; w]


def planar_twist(xi: np.ndarray) -> np.ndarray:
    """(vx, vy, wz) -> [vx, vy, 0, 0, 0, wz]."""
    V = np.zeros(6)
    V[_PLANAR] = xi[:3]
    return V


@njit(**JIT)
def _platform_tick(x3, x4, F_r_Pp, theta, S, UW_c, UW_s, UW_1, U_Pc_Pp, contact_wrench, contact_force, free_wrench,
                   K, K_vm, k_A, g6, rho, lower, upper, dt, adapt, off, out):
    """The platform law (module docstring), filling `out` (offsets `off` of PLATFORM_LAYOUT, fields O).

    The numpy form that reads like the paper is
    `vdc_core.testing.reference_ticks.platform_tick_reference`.

    Args:
        x3: rows twist, xi_r, dxi_r (3, 3) (vx, vy, wz).
        x4: rows wheel_angle, wheel_rate, omega_r, domega_r (4, 4).
    """
    V = seg(out, off, O.V).reshape(5, 6)
    V_r = seg(out, off, O.V_r).reshape(5, 6)
    F_star_r = seg(out, off, O.F_star_r).reshape(5, 6)
    F_A_r = seg(out, off, O.F_A_r).reshape(4, 6)
    F_Pc_r = seg(out, off, O.F_Pc_r)
    V_Pc, V_r_Pc, dV_r_Pc = np.zeros(6), np.zeros(6), np.zeros(6)
    for v6, xi in ((V_Pc, x3[0]), (V_r_Pc, x3[1]), (dV_r_Pc, x3[2])):
        v6[0], v6[1], v6[5] = xi[0], xi[1], xi[2]
    V[0], V_r[0] = V_Pc, V_r_Pc
    a_r = np.empty((5, 6))
    a_r[0] = dV_r_Pc - g6
    # eqs. (12), (41), (49): wheel twists in Pc coordinates, then in the wheel frames
    # (which turn with the wheel angle); required accelerations as in the arm (one joint
    # per wheel): a_r = dV_r - g + S dw_r - (S w) x V_r.
    U_W = np.empty((4, 6, 6))
    chi_both = seg(out, off, O.chi).reshape(2, 4)
    chi_r, chi = chi_both[0], chi_both[1]
    rel, v0, vr0, ar0, cr = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    for i in range(4):
        c, s_ = np.cos(x4[0, i]), np.sin(x4[0, i])
        U_W[i] = c * UW_c[i] + s_ * UW_s[i] + UW_1[i]
        for k in range(6):
            rel[k] = S[i, k] * x4[1, i]
            v0[k] = V_Pc[k] + rel[k]
            vr0[k] = V_r_Pc[k] + S[i, k] * x4[2, i]
        motion_cross_into(rel, vr0, cr)
        for k in range(6):
            ar0[k] = dV_r_Pc[k] - g6[k] + S[i, k] * x4[3, i] - cr[k]
        # eqs. (13), (42): chi, the contact point's velocity along its free direction
        chi_r[i], chi[i] = 0.0, 0.0
        for k in range(6):
            chi_r[i] += free_wrench[i, k] * vr0[k]
            chi[i] += free_wrench[i, k] * v0[k]
        vec_times_U_into(v0, U_W[i], V[i + 1])
        vec_times_U_into(vr0, U_W[i], V_r[i + 1])
        vec_times_U_into(ar0, U_W[i], a_r[i + 1])
    e = V_r - V

    # eqs. (31), (43): rigid bodies; s = Y^T e (eq. 32)
    s = np.empty(theta.shape[0])
    Y = np.empty((6, N_THETA))
    for b in range(N_BODIES):
        sl = slice(b * N_THETA, (b + 1) * N_THETA)
        rigid_body_force_into(a_r[b], V_r[b], V[b, 3:], theta[sl], K[b], e[b], Y, F_star_r[b], s[sl])

    # Force pass (eqs. 44, 45, 50, 51), Pc coordinates; the contact solution (minimum-norm
    # traction + normal forces, docs/design.md §1.5) is linear in the wrench D: one matrix each.
    D = np.zeros(6)
    for k in range(6):
        F_Pc_r[k] = -K_vm[k] * e[0, k]  # eq. (51)
        D[k] = -(F_star_r[0, k] - F_Pc_r[k])  # -W, eq. (50) rearranged
    U_times_vec_add(U_Pc_Pp, -F_r_Pp, D)
    F_W = np.zeros((4, 6))
    for i in range(4):
        U_times_vec_add(U_W[i], F_star_r[i + 1], F_W[i])
        D -= F_W[i]  # D: the wrench the wheels exert on the ground, at Pc
    # eq. (45): the motion-space part T_c Y_c theta_c_hat first (the rollers' resistance
    # along each free direction); the constraint part carries the rest of D.
    f_free = np.empty(4)
    for i in range(4):
        f_free[i] = theta[O_C + 2 * i] * chi_r[i] + theta[O_C + 2 * i + 1] * np.sign(chi_r[i])
        for k in range(6):
            D[k] -= f_free[i] * free_wrench[i, k]
    contact = seg(out, off, O.contact)
    for r in range(12):
        acc = 0.0
        for k in range(6):
            acc += contact_force[r, k] * D[k]
        contact[r] = acc + f_free[r // 3] * free_wrench[r // 3, r % 3]
    tau = seg(out, off, O.tau)
    for i in range(4):
        tau_F = 0.0
        for k in range(6):
            acc = F_W[i, k]
            for j in range(6):
                acc += contact_wrench[6 * i + k, j] * D[j]
            acc += f_free[i] * free_wrench[i, k]
            F_A_r[i, k] = acc  # eq. (44): ^Pc U_Ai ^Ai F_r = ^Pc U_Wi ^Wi F_r (rigid joint)
            tau_F += S[i, k] * acc  # z^T ^Ai F_r
        # eq. (46): wheel joints; eq. (47): s_A
        w_r, dw_r = x4[2, i], x4[3, i]
        sg = np.sign(w_r)
        e_w = w_r - x4[1, i]
        tau[i] = (theta[O_A + 3 * i] * dw_r + theta[O_A + 3 * i + 1] * w_r + theta[O_A + 3 * i + 2] * sg
                  + tau_F + k_A * e_w)
        s[O_A + 3 * i], s[O_A + 3 * i + 1], s[O_A + 3 * i + 2] = dw_r * e_w, w_r * e_w, sg * e_w
        e_c = chi_r[i] - chi[i]  # eq. (45): s_c = Y_c^T (chi_r - chi)
        s[O_C + 2 * i], s[O_C + 2 * i + 1] = chi_r[i] * e_c, np.sign(chi_r[i]) * e_c
    theta_new = seg(out, off, O.theta)
    theta_new[:] = theta
    if adapt:
        clamp_step(theta_new, s, rho, lower, upper, dt)
    p = 0.0  # eq. (77): VPF at Pc, the actual force there is zero
    for k in range(6):
        p += e[0, k] * F_Pc_r[k]
    out[off[O.vpf_Pc]] = p


_THETA, _VPF_PC = PLATFORM_LAYOUT.slice("theta"), PLATFORM_LAYOUT.spans[O.vpf_Pc][0]  # next state; eq. (77)


def platform_step(params: PlatformControllerParams, state: PlatformState, inp: PlatformInputs,
                  adapt: bool = True) -> tuple[PlatformState, PlatformResult]:
    """One control tick of the VDC platform (see module docstring)."""
    lay = PLATFORM_LAYOUT
    buf = np.empty(lay.size)
    g = params.gains
    _platform_tick(np.array((inp.twist, inp.xi_r, inp.dxi_r)),
                   np.array((inp.wheel_angle, inp.wheel_rate, inp.omega_r, inp.domega_r)), readonly(inp.F_r_Pp),
                   state.theta,
                   params.S, params.UW_c, params.UW_s, params.UW_1, params.U_Pc_Pp, params.contact_wrench,
                   params.contact_force, params.free_wrench, params.K, params.K_vm, float(g.k_A), params.g6,
                   params.rho, params.lower, params.upper, params.dt, adapt, lay.offsets, buf)
    V_Pc, V_r_Pc, dV_r_Pc = planar_twist(inp.twist), planar_twist(inp.xi_r), planar_twist(inp.dxi_r)
    vpf = {"Pc": buf[_VPF_PC]}
    if inp.F_Pp_measured is not None:  # VPF at P_p with the base F/T as the actual force
        e_Pp = params.U_Pc_Pp.T @ (V_r_Pc - V_Pc)
        vpf["Pp"] = e_Pp @ (inp.F_r_Pp - inp.F_Pp_measured)
    result = PlatformResult(buf, lay, V_Pc, V_r_Pc, dV_r_Pc, vpf)
    return PlatformState(theta=buf[_THETA]), result
