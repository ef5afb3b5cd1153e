"""The VDC Mecanum platform: MP body, four wheels, four rigid wheel joints and the
virtual manipulator (Section III-C, eqs. 12-19, 41-51).

One tick, `platform_step(params, state, inputs) -> (state, result)`:

1. Velocities: ^Pc V of the body (planar), ^Wi V = z w_i + ^Ai U_Wi^T ^Ai V (eq. 12) and
   the required ^Wi V_r (eq. 41) from the required body twist (eq. 49) and wheel rates.
2. Rigid bodies (eq. 31 at Pc, eq. 43 at W_i): F*_r = Y theta_hat + K (V_r - V).
3. Force pass (eqs. 44, 45, 50, 51; DESIGN 4.5): the wheels must deliver, at Pc, the
   body's own F*_r, the arm's required force transported from P_p and the virtual
   manipulator term -^Pc F_r = K_vm (V_r - V); with the wheels' own F*_r this is the
   wrench the contacts carry. Planar part (fx, fy, mz) by the minimum-norm Mecanum
   traction map, out-of-plane part (fz, mx, my) by minimum-norm normal forces (the
   constraint forces phi_i,d of eq. 45).
4. Wheel joints (eq. 46): tau_i = Y_A theta_A + z^T ^Ai F_r + k_A (w_ir - w_i); adaptation
   (eqs. 47-48 and their rigid-body counterparts).
5. VPFs at Pc (eq. 77, exact since ^Pc F = 0) and at P_p when the base F/T is measured.

The contact forces here follow from the distribution, so the motion-space contact
parameters theta_c of eq. (45) are not adapted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from vdc_core.adaptation import projection_step
from vdc_core.gains import PlatformGains
from vdc_core.mecanum import ROLLER_SIGN, min_norm_traction
from vdc_core.model import N_THETA, dynamic_parameters, platform_body_inertia, wheel_inertia
from vdc_core.rigid_body import regressor_from_z
from vdc_core.robot_params import ROBOT, RobotParams, rpy_to_matrix
from vdc_core.spatial import motion_cross_batch

N_BODIES = 5  # Pc, W_fl, W_fr, W_bl, W_br


@dataclass(frozen=True)
class PlatformParams:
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
        theta0, rho, lower, upper: flat estimates [Pc (10), W (4x10), A (4x3)].
        K: velocity gains per body (5, 6).
        g6: [gravity in Pc; 0].
        UW_c, UW_s, UW_1: ^Pc U_Wi = cos(beta) UW_c + sin(beta) UW_s + UW_1, (4, 6, 6) each.
        contact_force: (12, 6), wheel-on-ground forces at C_i (Pc axes) from the wrench D.
        contact_wrench: (24, 6), the same forces as wrenches at Pc.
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


def _contact_maps(pf, contacts: np.ndarray, normal_pinv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear maps from the wheel-on-ground wrench D (at Pc) to the contact forces (DESIGN 4.5).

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
    """Outputs and intermediate quantities of one tick (Pc coordinates unless noted)."""

    tau: np.ndarray  # wheel torques tau_mp (eq. 46) (4,)
    V: np.ndarray  # body twists, local: Pc then W_i (5, 6)
    V_r: np.ndarray  # required twists, local (5, 6)
    F_star_r: np.ndarray  # required net forces, local (5, 6)
    F_A_r: np.ndarray  # required force at the wheel-joint cuts A_i, Pc coordinates (4, 6)
    F_Pc_r: np.ndarray  # virtual manipulator's required force, eq. (51) (6,)
    contact: np.ndarray  # wheel-on-ground forces at C_i, Pc axes (4, 3)
    V_Pc: np.ndarray  # ^Pc V (6,)
    V_r_Pc: np.ndarray  # ^Pc V_r (6,)
    dV_r_Pc: np.ndarray  # d/dt ^Pc V_r (6,)
    vpf: dict[str, np.ndarray]
    theta: np.ndarray


def make_platform_params(robot: RobotParams = ROBOT, gains: PlatformGains | None = None,
                         dt: float = 1e-3) -> PlatformParams:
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
    theta0 = np.concatenate([th_pc, np.tile(th_w, 4), np.tile(th_a, 4)])
    span = 0.5 * np.abs(theta0) + 1e-3
    lower, upper = theta0 - span, theta0 + span
    lo_a, hi_a = np.array([0.0, 0.0, 0.0]), np.array([3 * th_a[0], 3 * th_a[1], 2.0])
    lower[-12:], upper[-12:] = np.tile(lo_a, 4), np.tile(hi_a, 4)
    rho = np.concatenate([np.full(N_THETA, g.rho_pc), np.full(4 * N_THETA, g.rho_w), np.full(12, g.rho_A)])
    K = np.vstack([np.asarray(g.K_Pc, float), np.tile(np.asarray(g.K_W, float), (4, 1))])
    # ^Ai U_Wi(beta) = blockdiag(Rz(beta), Rz(beta)) = cos(beta) Bc + sin(beta) Bs + B1.
    Bc, Bs, B1 = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6))
    for b in (0, 3):
        Bc[b, b] = Bc[b + 1, b + 1] = 1.0
        Bs[b, b + 1], Bs[b + 1, b] = -1.0, 1.0
        B1[b + 2, b + 2] = 1.0
    normal_pinv = np.linalg.pinv(N)
    cf, cw = _contact_maps(pf, contacts, normal_pinv)
    return PlatformParams(robot=robot, gains=g, dt=dt, U_Pc_A=U_Pc_A, S=S,
                          U_Pc_Pp=pin.SE3(np.eye(3), pf.arm_mount).dualAction.copy(), contacts=contacts,
                          normal_pinv=normal_pinv, theta0=theta0, rho=rho, lower=lower, upper=upper, K=K,
                          g6=np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]), UW_c=U_Pc_A @ Bc, UW_s=U_Pc_A @ Bs,
                          UW_1=U_Pc_A @ B1, contact_force=cf, contact_wrench=cw)


def initial_platform_state(params: PlatformParams) -> PlatformState:
    return PlatformState(theta=params.theta0.copy())


def planar_twist(xi: np.ndarray) -> np.ndarray:
    """(vx, vy, wz) -> [vx, vy, 0, 0, 0, wz]."""
    V = np.zeros(6)
    V[0], V[1], V[5] = xi[0], xi[1], xi[2]
    return V


def platform_step(params: PlatformParams, state: PlatformState, inp: PlatformInputs,
                  adapt: bool = True) -> tuple[PlatformState, PlatformResult]:
    """One control tick of the VDC platform (see module docstring)."""
    th = state.theta
    S = params.S
    V_Pc, V_r_Pc, dV_r_Pc = planar_twist(inp.twist), planar_twist(inp.xi_r), planar_twist(inp.dxi_r)

    # ^Pc U_Wi = ^Pc U_Ai ^Ai U_Wi(beta_i): the wheel frames turn with the wheel angle.
    c, s = np.cos(inp.wheel_angle), np.sin(inp.wheel_angle)
    U_W = c[:, None, None] * params.UW_c + s[:, None, None] * params.UW_s + params.UW_1  # (4, 6, 6)

    # eqs. (12), (41), (49): twists in Pc coordinates, then local; required accelerations
    # as in the arm (one joint per wheel): a_r = dV_r - g + S dw_r - (S w) x V_r.
    rel = S * inp.wheel_rate[:, None]
    root = np.empty((4, 3, 6))  # V, V_r, a_r per wheel
    root[:, 0] = V_Pc + rel
    root[:, 1] = V_r_Pc + S * inp.omega_r[:, None]
    root[:, 2] = (dV_r_Pc - params.g6) + S * inp.domega_r[:, None] - motion_cross_batch(rel, root[:, 1])
    loc = root @ U_W  # eq. (3), rows: ^W V = ^Pc U_W^T ^Pc V
    z = np.empty((N_BODIES, 24))  # regressor coordinates [a, w (x) V_r] (rigid_body.py)
    z[0, :6] = dV_r_Pc - params.g6
    z[1:, :6] = loc[:, 2]
    V = np.empty((N_BODIES, 6))
    V_r = np.empty((N_BODIES, 6))
    V[0], V[1:], V_r[0], V_r[1:] = V_Pc, loc[:, 0], V_r_Pc, loc[:, 1]
    z[:, 6:] = (V[:, 3:, None] * V_r[:, None, :]).reshape(N_BODIES, 18)
    e = V_r - V

    # eqs. (31), (43): rigid bodies.
    th_b = th[: N_BODIES * N_THETA].reshape(N_BODIES, N_THETA)
    Y = regressor_from_z(z)
    F_star_r = (Y @ th_b[:, :, None])[:, :, 0] + params.K * e

    # Force pass (eqs. 44, 45, 50, 51), Pc coordinates. The contact solution (minimum-norm
    # traction + normal forces) is linear in the wrench D, so it is one matrix each.
    F_Pc_r = -params.gains.K_vm * e[0]  # eq. (51)
    F_W_root = (U_W @ F_star_r[1:, :, None])[:, :, 0]
    W_needed = F_star_r[0] + params.U_Pc_Pp @ inp.F_r_Pp - F_Pc_r  # eq. (50) rearranged
    D = -W_needed - np.add.reduce(F_W_root, axis=0)  # wheel-on-ground wrench at Pc
    F_A_r = F_W_root + (params.contact_wrench @ D).reshape(4, 6)  # eq. (44): = ^Pc U_Ai ^Ai F_r
    tau_F = np.add.reduce(S * F_A_r, axis=1)  # z^T ^Ai F_r

    # eq. (46): wheel joints.
    th_a = th[N_BODIES * N_THETA:].reshape(4, 3)
    Y_A = np.empty((4, 3))
    Y_A[:, 0], Y_A[:, 1], Y_A[:, 2] = inp.domega_r, inp.omega_r, np.sign(inp.omega_r)
    e_w = inp.omega_r - inp.wheel_rate
    tau = np.add.reduce(Y_A * th_a, axis=1) + tau_F + params.gains.k_A * e_w

    # eqs. (32), (47): adaptation.
    s_all = np.empty(th.size)
    s_all[: N_BODIES * N_THETA] = (e[:, None, :] @ Y).ravel()
    s_all[N_BODIES * N_THETA:] = (Y_A * e_w[:, None]).ravel()
    theta_new = projection_step(th, s_all, params.rho, params.lower, params.upper, params.dt) if adapt else th

    # eq. (52): VPFs. At Pc the actual force is zero (Theorem 7); at P_p with the F/T.
    vpf = {"Pc": e[0] @ F_Pc_r}
    if inp.F_Pp_measured is not None:
        vpf["Pp"] = (e[0] @ params.U_Pc_Pp) @ (inp.F_r_Pp - inp.F_Pp_measured)
    result = PlatformResult(tau=tau, V=V, V_r=V_r, F_star_r=F_star_r, F_A_r=F_A_r, F_Pc_r=F_Pc_r,
                            contact=(params.contact_force @ D).reshape(4, 3), V_Pc=V_Pc, V_r_Pc=V_r_Pc,
                            dV_r_Pc=dV_r_Pc, vpf=vpf, theta=theta_new)
    return PlatformState(theta=theta_new), result
