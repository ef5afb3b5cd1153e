"""Virtual stability made observable: VPFs (Definition 3, eq. 52), accompanying functions
(eqs. 56, 61, 64-65, 69, 73, 75, 77) and a live checker of eq. (54) for every subsystem.

Computed from the kernels' outputs (ArmResult, PlatformResult) in numpy, never inside the
compiled kernels. One tick of `ArmStability.update` / `PlatformStability.update` gives, per
subsystem, nu, its dissipation e^T K e, the VPF at each of its cutting points *as that
subsystem sees it* (its own frame), and the residual

    r = (nu_k - nu_{k-1}) / dt + e^T K e - (p_in - p_out) - p_drive,

which the proof says is <= the discrete-time excess (docs/decisions.md, "Discrete-time
excess of the stability checker"): sum over the subsystem's estimates of rho s^2 dt / 2.

Where the actual forces come from (the "reference world", docs/decisions.md):

* The unknown true parameters of the proof are replaced by a constant reference vector
  theta_ref inside the bounds (default: the controller's nominal model theta0; eq. (28)
  holds for any constant between the bounds, so the proof goes through for it). Tests can
  pass the plant's true parameters instead.
* Rigid bodies (links, EE, platform body, wheels): the actual net force is the reference
  model driven by the *measured* motion, Y(a, V, w) theta_ref with a the backward
  difference of the measured twist. The actual force at every cut is the reverse
  cumulative sum of those (the same backward pass as the law, eqs. 34, 37, 50), so both
  neighbours of a cut use one actual force and their VPFs cancel (eq. 54's telescoping).
* EE-environment cut C: the required force is the law's T f_e_hat (eq. 25); the actual
  one is the reference environment theta_e,ref (default 0: no contact). The robot has no
  EE F/T sensor: the contact estimate is its only knowledge there.
* Flexible joints: the spring deflection is the joint torque sensor, d = tau_t / k_f,ref.
  The torque the reference joint would need to move as measured differs from what the
  law commands (model mismatch, sensor noise, saturation); that difference is the joint's
  *drive port* p_drive (eq. 67's derivation with the measured motion), reported on its own.
  Wheel joints likewise (their drive is the admittance interface and velocity drive).
* The VPF at P_p is computed on both sides, but the force element reaches the platform one
  tick late (DESIGN 5): the two sides differ by that lag, reported as `lag/Pp`, not as a
  cancellation error.

Everything else (required velocities, accelerations and forces, estimates, signals s) is
the law's own output. The required accelerations enter through the law's F*_r; nu is
differenced from the required *velocities*, so a required acceleration that is not the
derivative of the required velocity shows up in r (the filter inconsistency the old test
could not see).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from vdc_core.model import N_THETA
from vdc_core.rigid_body import coriolis_matrix, mass_matrix, regressor_explicit

WHEELS = ("fl", "fr", "bl", "br")


def arm_subsystems(n: int = 7) -> list[str]:
    """Names of the arm's subsystems: links, EE, flexible joints, the contact estimator."""
    return [f"link{i + 1}" for i in range(n)] + ["EE"] + [f"joint{i + 1}" for i in range(n)] + ["env"]


def platform_subsystems() -> list[str]:
    """Names of the platform's subsystems: body, wheels, wheel joints, virtual manipulator."""
    return ["Pc_body"] + [f"wheel_{w}" for w in WHEELS] + [f"wheel_joint_{w}" for w in WHEELS] + ["vm"]


def arm_cuts(n: int = 7) -> list[str]:
    """Cuts whose two sides are both in the arm: B_i, T_i (i >= 2), T_EE, C."""
    return [f"B{i + 1}" for i in range(n)] + [f"T{i + 1}" for i in range(1, n)] + ["TEE", "C"]


def platform_cuts() -> list[str]:
    """Cuts whose two sides are both in the platform: Pc, A_i, W_i (C_i: the ground is not modelled)."""
    return ["Pc"] + [f"A_{w}" for w in WHEELS] + [f"W_{w}" for w in WHEELS]


@dataclass
class Terms:
    """One tick's stability terms (all float64, [W] for powers, [J] for nu).

    Attributes:
        nu, diss, p_in, p_out, p_drive, excess, residual: per subsystem name.
        vpf: per cut, the VPF (driving side's view; C_i and Pp as computed).
        cancel: per cut, (driving side's value, driven side's value, |e| |F_r - F| >= |p|).
        valid: False on the first tick (no backward difference yet).
    """

    nu: dict[str, float] = field(default_factory=dict)
    diss: dict[str, float] = field(default_factory=dict)
    p_in: dict[str, float] = field(default_factory=dict)
    p_out: dict[str, float] = field(default_factory=dict)
    p_drive: dict[str, float] = field(default_factory=dict)
    excess: dict[str, float] = field(default_factory=dict)
    residual: dict[str, float] = field(default_factory=dict)
    vpf: dict[str, float] = field(default_factory=dict)
    cancel: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    valid: bool = False


def _par_energy(theta_ref: np.ndarray, theta: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """1/2 (theta_ref - theta_hat)^2 / rho per estimate (0 where rho = 0: not adapted)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rho > 0, 0.5 * (theta_ref - theta) ** 2 / np.where(rho > 0, rho, 1.0), 0.0)


def _ref_net_force(M: np.ndarray, theta: np.ndarray, a: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Reference-model net force M a + C(w) V, a = d/dt V - [g; 0] (RNEA trick), (b, 6)."""
    C = coriolis_matrix(theta, V[:, 3:])
    return np.einsum("bij,bj->bi", M, a) + np.einsum("bij,bj->bi", C, V)


class ArmStability:
    """Per-tick stability terms of the arm (Theorems 1-3).

    Args:
        params: the arm's ArmParams (bounds, rho, layout, nominal theta0).
        K_body: the design's velocity gains per body (n+1, 6) (gains, not the kernel's copy).
        joint_gains: the design's (k_vq, k_vphi) (2, n).
        theta_ref: reference parameters (default params.theta0).
    """

    def __init__(self, params, K_body: np.ndarray | None = None, joint_gains: np.ndarray | None = None,
                 theta_ref: np.ndarray | None = None) -> None:
        self.p = params
        n = params.chain.n
        self.n = n
        self.K = np.array(params.K if K_body is None else K_body, dtype=float)
        self.kj = np.array(params.joint_gains[:2] if joint_gains is None else joint_gains, dtype=float)
        self.theta_ref = np.array(params.theta0 if theta_ref is None else theta_ref, dtype=float)
        sl = params.slices
        self.th_b_ref = self.theta_ref[sl["body"]].reshape(n + 1, N_THETA)
        self.M_ref = mass_matrix(self.th_b_ref)
        self.names = arm_subsystems(n)
        self.prev: dict | None = None
        self._nu_prev: np.ndarray | None = None
        self.F_Pp_act = np.zeros(6)  # reference-world actual force at P_p (root = P_p coords)

    def update(self, res, meas, vel, theta_in: np.ndarray, tau_t: np.ndarray | None = None) -> Terms:
        """Terms of one tick.

        Args:
            res: the tick's ArmResult.
            meas: the ArmMeasurement the law used (q, dq, phi, dphi).
            vel: the VelocityElement the law used.
            theta_in: estimates before the tick's update (the law used them).
            tau_t: joint torque sensors [N m] (None: k_f,ref (phi - q)).
        """
        p, n, m, dt = self.p, self.n, self.n + 1, self.p.dt
        sl = p.slices
        ref = self.theta_ref
        U, e, V = res.U, res.e, res.V
        kf_ref = ref[sl["kf"]]
        tau_t = kf_ref * (meas.phi - meas.q) if tau_t is None else np.asarray(tau_t, float)
        cur = {"V": V.copy(), "V_r": res.V_r.copy(), "dphi": np.array(meas.dphi, float), "dV_r": res.dV_r.copy(),
               "ddphi_r": res.ddphi_r.copy(),
               "d": tau_t / kf_ref, "u": res.phi_r - vel.q_r, "dphi_r": res.dphi_r.copy(),
               "dq_r": np.array(vel.dq_r, float), "dq": np.array(meas.dq, float)}
        prev = self.prev if self.prev is not None else cur
        self.prev = cur
        t = Terms(valid=prev is not cur)

        # --- reference world: actual net forces from the measured motion ---------------
        g_loc = np.einsum("k,bkj->bj", p.g6, U)  # ^B g = ^Pp U_B^T g6
        a_fd = (V - prev["V"]) / dt
        F_act = _ref_net_force(self.M_ref, self.th_b_ref, a_fd - g_loc, V)
        R_ee = U[n, :3, :3]
        f_e_hat, f_e_ref = np.asarray(theta_in[sl["e"]]), ref[sl["e"]]
        F_env = np.concatenate([R_ee.T @ f_e_ref, np.zeros(3)])  # actual force at C, EE frame
        F_root = np.einsum("bij,bj->bi", U, F_act)
        F_root[n] += U[n] @ F_env
        Fcut_act = np.cumsum(F_root[::-1], axis=0)[::-1]  # cuts B_1..B_n, T_EE (root coords)
        self.F_Pp_act = Fcut_act[0].copy()
        dF = res.Fcut_r - Fcut_act
        e_root = res.V_r_root - res.V_root
        e_Pp = vel.V_r - vel.V
        S = U[:n][:, [3, 4, 5, 0, 1, 2], 2]  # joint axes [p x a; a], P_p coordinates
        Uinv = np.linalg.inv(U)

        # --- VPFs (eq. 52), each cut from both sides --------------------------------------
        dF_in_loc = np.einsum("bij,bj->bi", Uinv, dF)  # at B_i (links), T_EE (EE): own frames
        dF_out_loc = np.einsum("bij,bj->bi", Uinv[:n], dF[1:])  # at T_{i+1} / T_EE in link frames
        p_link_in = np.einsum("bi,bi->b", e[:n], dF_in_loc[:n])
        p_link_out = np.einsum("bi,bi->b", e[:n], dF_out_loc)
        p_ee_in = e[n] @ dF_in_loc[n]
        p_ee_out = e[n] @ np.concatenate([R_ee.T @ (f_e_hat - f_e_ref), np.zeros(3)])  # C, EE frame
        p_env_in = (R_ee @ e[n, :3]) @ (f_e_hat - f_e_ref)  # C, P_p axes (eq. 58)
        p_joint_out = np.einsum("bi,bi->b", e_root[:n], dF[:n])  # B_i
        p_joint_in = np.concatenate([[e_Pp @ dF[0]], np.einsum("bi,bi->b", e_root[:n - 1], dF[1:n])])  # Pp, T_i
        ne, nf = np.linalg.norm(e_root, axis=1), np.linalg.norm(dF, axis=1)  # |e| |dF| >= |p|: the scale
        for i in range(n):
            t.cancel[f"B{i + 1}"] = (p_joint_out[i], p_link_in[i], ne[i] * nf[i])
            if i >= 1:
                t.cancel[f"T{i + 1}"] = (p_link_out[i - 1], p_joint_in[i], ne[i - 1] * nf[i])
        t.cancel["TEE"] = (p_link_out[n - 1], p_ee_in, ne[n - 1] * nf[n])
        t.cancel["C"] = (p_ee_out, p_env_in, np.linalg.norm(e[n, :3]) * np.linalg.norm(f_e_hat - f_e_ref))
        t.vpf = {k: float(v[0]) for k, v in t.cancel.items()}
        t.vpf["Pp"] = float(p_joint_in[0])

        # --- rigid bodies (eqs. 56-57, 61-63) -------------------------------------------
        th_out, rho, s = res.theta, p.rho, res.s
        par = _par_energy(ref, th_out, rho)
        exc = 0.5 * rho * s**2 * dt
        nb = sl["body"]
        nu_b = 0.5 * np.einsum("bi,bij,bj->b", e, self.M_ref, e) + par[nb].reshape(m, N_THETA).sum(1)
        diss_b = np.einsum("bi,bi->b", e * self.K, e)
        # backward difference vs the tick's derivative: |1/2 e^T M (dV_r,k - dV_r,k-1)| (decisions.md)
        exc_b = (exc[nb].reshape(m, N_THETA).sum(1)
                 + 0.5 * np.abs(np.einsum("bi,bij,bj->b", e, self.M_ref, res.dV_r - prev["dV_r"])))
        p_in_b = np.concatenate([p_link_in, [p_ee_in]])
        p_out_b = np.concatenate([p_link_out, [p_ee_out]])

        # --- flexible joints (eqs. 64-68), with the drive port ---------------------------
        th_phi = theta_in[sl["phi"]].reshape(n, 3)
        rq, rphi = ref[sl["q"]].reshape(n, 2), ref[sl["phi"]].reshape(n, 3)
        e_q, e_p = cur["dq_r"] - cur["dq"], res.dphi_r - cur["dphi"]
        d, u = cur["d"], cur["u"]
        t_law = (res.tau_t_d + th_phi[:, 0] * res.ddphi_r + th_phi[:, 1] * res.dphi_r
                 + th_phi[:, 2] * np.sign(res.dphi_r) + self.kj[1] * e_p)  # eq. (38), unsaturated
        ddphi_fd = (cur["dphi"] - prev["dphi"]) / dt
        dd_fd = (d - prev["d"]) / dt
        dq = cur["dq"]
        tau_ax = np.einsum("ik,ik->i", S, Fcut_act[:n])  # z^T ^Bi F, reference world
        r_m = t_law - tau_t - rphi[:, 0] * ddphi_fd - rphi[:, 1] * cur["dphi"] - rphi[:, 2] * np.sign(cur["dphi"])
        r_l = tau_t - tau_ax - rq[:, 0] * dq - rq[:, 1] * np.sign(dq)
        p_drv = e_p * r_m + e_q * r_l + kf_ref * (u - d) * (cur["dphi"] - dq - dd_fd)
        par_j = (par[sl["q"]].reshape(n, 2).sum(1) + par[sl["phi"]].reshape(n, 3).sum(1) + par[sl["kf"]])
        nu_j = 0.5 * rphi[:, 0] * e_p**2 + 0.5 * kf_ref * (u - d) ** 2 + par_j
        diss_j = self.kj[0] * e_q**2 + self.kj[1] * e_p**2
        exc_j = (exc[sl["q"]].reshape(n, 2).sum(1) + exc[sl["phi"]].reshape(n, 3).sum(1) + exc[sl["kf"]]
                 + 0.5 * np.abs(rphi[:, 0] * e_p * (res.ddphi_r - prev["ddphi_r"])))

        nu = np.concatenate([nu_b, nu_j, [par[sl["e"]].sum()]])
        diss = np.concatenate([diss_b, diss_j, [0.0]])
        p_in = np.concatenate([p_in_b, p_joint_in, [p_env_in]])
        p_out = np.concatenate([p_out_b, p_joint_out, [0.0]])
        drv = np.concatenate([np.zeros(m), p_drv, [0.0]])
        ex = np.concatenate([exc_b, exc_j, [exc[sl["e"]].sum()]])
        _fill(t, self.names, nu, diss, p_in, p_out, drv, ex, self._nu_prev if t.valid else nu, dt)
        self._nu_prev = nu
        return t


class PlatformStability:
    """Per-tick stability terms of the platform (Theorems 4-7).

    Args:
        params: PlatformParams.
        theta_ref: reference parameters (default params.theta0).
    """

    def __init__(self, params, theta_ref: np.ndarray | None = None) -> None:
        self.p = params
        g = params.gains
        self.K = np.vstack([np.asarray(g.K_Pc, float), np.tile(np.asarray(g.K_W, float), (4, 1))])
        self.k_A = float(g.k_A)
        self.K_vm = np.asarray(g.K_vm, float).copy()
        self.theta_ref = np.array(params.theta0 if theta_ref is None else theta_ref, dtype=float)
        self.th_b_ref = self.theta_ref[:5 * N_THETA].reshape(5, N_THETA)
        self.th_A_ref = self.theta_ref[5 * N_THETA:].reshape(4, 3)
        self.M_ref = mass_matrix(self.th_b_ref)
        self.U_A_inv = np.linalg.inv(params.U_Pc_A)
        self.names = platform_subsystems()
        self.prev: dict | None = None
        self._nu_prev: np.ndarray | None = None

    def update(self, res, inp, theta_in: np.ndarray, F_Pp_act: np.ndarray | None = None) -> Terms:
        """Terms of one tick.

        Args:
            res: the tick's PlatformResult; inp: the PlatformInputs the law used.
            theta_in: estimates before the update.
            F_Pp_act: the arm's reference-world actual force at P_p (P_p coords); None: the
                arm's required force (the platform alone cannot know it).
        """
        p, dt = self.p, self.p.dt
        V, V_r, e = res.V, res.V_r, res.V_r - res.V
        w, w_r, dw_r = np.asarray(inp.wheel_rate, float), np.asarray(inp.omega_r, float), np.asarray(inp.domega_r)
        cur = {"V": V.copy(), "w": w.copy(), "dw_r": dw_r.copy()}
        prev = self.prev if self.prev is not None else cur
        self.prev = cur
        t = Terms(valid=prev is not cur)
        c, s_ = np.cos(inp.wheel_angle), np.sin(inp.wheel_angle)
        U_W = c[:, None, None] * p.UW_c + s_[:, None, None] * p.UW_s + p.UW_1  # ^Pc U_Wi
        U_W_inv = np.linalg.inv(U_W)
        g_loc = np.vstack([p.g6, np.einsum("k,bkj->bj", p.g6, U_W)])
        F_act = _ref_net_force(self.M_ref, self.th_b_ref, (V - prev["V"]) / dt - g_loc, V)
        F_Pp_act = np.asarray(inp.F_r_Pp if F_Pp_act is None else F_Pp_act, float)
        F_W_act = np.einsum("bij,bj->bi", U_W, F_act[1:])
        D_act = -F_act[0] - p.U_Pc_Pp @ F_Pp_act - F_W_act.sum(0)  # ^Pc F = 0 (eq. 77's actual force)
        F_C_act = (p.contact_wrench @ D_act).reshape(4, 6)
        F_A_act = F_W_act + F_C_act  # eq. (44) with the same contact map as the law
        F_W_r = np.einsum("bij,bj->bi", U_W, res.F_star_r[1:])
        dF_A = res.F_A_r - F_A_act
        dF_C = (res.F_A_r - F_W_r) - F_C_act
        e_Pc = e[0]
        e_w = w_r - w
        e_W_root = e_Pc + p.S * e_w[:, None]

        # VPFs (eq. 52)
        p_Pc_body = e_Pc @ res.F_Pc_r  # actual ^Pc F = 0
        p_Pc_vm = (V_r[0] - V[0]) @ res.F_Pc_r
        p_Pp = (p.U_Pc_Pp.T @ e_Pc) @ (inp.F_r_Pp - F_Pp_act)
        p_A_body = dF_A @ e_Pc
        eA = np.einsum("ikj,k->ij", p.U_Pc_A, e_Pc)  # ^Ai V_r - ^Ai V = U^T e
        p_A_joint = np.einsum("ij,ij->i", eA, np.einsum("bij,bj->bi", self.U_A_inv, dF_A))
        p_W_joint = np.einsum("ij,ij->i", e_W_root, dF_A)
        p_W_wheel = np.einsum("ij,ij->i", e[1:], np.einsum("bij,bj->bi", U_W_inv, dF_A))
        p_C_wheel = np.einsum("ij,ij->i", e[1:], np.einsum("bij,bj->bi", U_W_inv, dF_C))
        nA = np.linalg.norm(dF_A, axis=1)
        t.cancel["Pc"] = (p_Pc_vm, p_Pc_body, np.linalg.norm(e_Pc) * np.linalg.norm(res.F_Pc_r))
        for i, wn in enumerate(WHEELS):
            t.cancel[f"A_{wn}"] = (p_A_body[i], p_A_joint[i], np.linalg.norm(e_Pc) * nA[i])
            t.cancel[f"W_{wn}"] = (p_W_joint[i], p_W_wheel[i], np.linalg.norm(e_W_root[i]) * nA[i])
        t.vpf = {k: float(v[0]) for k, v in t.cancel.items()}
        t.vpf["Pp"] = float(p_Pp)
        for i, wn in enumerate(WHEELS):
            t.vpf[f"C_{wn}"] = float(p_C_wheel[i])

        # rigid bodies: body and wheels (eqs. 69-70, 75-76); s = Y^T e (eq. 32)
        a_root = (inp_planar(inp.dxi_r) - p.g6 + p.S * dw_r[:, None]
                  - _motion_cross(p.S * w[:, None], inp_planar(inp.xi_r) + p.S * w_r[:, None]))
        a_r = np.vstack([inp_planar(inp.dxi_r) - p.g6, np.einsum("bk,bkj->bj", a_root, U_W)])
        s_b = np.einsum("brc,br->bc", regressor_explicit(a_r, V_r, V[:, 3:]), e)
        rho = p.rho
        th_out = res.theta
        par = _par_energy(self.theta_ref, th_out, rho)
        rho_b = rho[:5 * N_THETA].reshape(5, N_THETA)
        nu_b = 0.5 * np.einsum("bi,bij,bj->b", e, self.M_ref, e) + par[:5 * N_THETA].reshape(5, N_THETA).sum(1)
        diss_b = np.einsum("bi,bi->b", e * self.K, e)
        dV_r_loc = a_r + g_loc
        cur["dV_r"] = dV_r_loc
        exc_b = 0.5 * (rho_b * s_b**2).sum(1) * dt + 0.5 * np.abs(
            np.einsum("bi,bij,bj->b", e, self.M_ref, dV_r_loc - prev.get("dV_r", dV_r_loc)))
        # wheel joints (eqs. 73-74), drive port: tau_mp minus what the reference joint needs
        rA = self.th_A_ref
        dw_fd = (w - prev["w"]) / dt
        tau_act = rA[:, 0] * dw_fd + rA[:, 1] * w + rA[:, 2] * np.sign(w) + np.einsum("ik,ik->i", p.S, F_A_act)
        p_drv_A = e_w * (res.tau - tau_act)
        s_A = np.stack([dw_r * e_w, w_r * e_w, np.sign(w_r) * e_w], -1)
        rho_A = rho[5 * N_THETA:].reshape(4, 3)
        nu_A = 0.5 * rA[:, 0] * e_w**2 + par[5 * N_THETA:].reshape(4, 3).sum(1)
        exc_A = 0.5 * (rho_A * s_A**2).sum(1) * dt + 0.5 * np.abs(rA[:, 0] * e_w * (dw_r - prev["dw_r"]))
        diss_vm = e_Pc @ (self.K_vm * e_Pc)

        nu = np.concatenate([nu_b, nu_A, [0.0]])
        diss = np.concatenate([diss_b, self.k_A * e_w**2, [diss_vm]])
        p_in = np.concatenate([[p_Pc_body], p_W_wheel, p_A_joint, [0.0]])
        p_out = np.concatenate([[p_Pp + p_A_body.sum()], p_C_wheel, p_W_joint, [p_Pc_vm]])
        drv = np.concatenate([np.zeros(5), p_drv_A, [0.0]])
        ex = np.concatenate([exc_b, exc_A, [0.0]])
        _fill(t, self.names, nu, diss, p_in, p_out, drv, ex, self._nu_prev if t.valid else nu, dt)
        self._nu_prev = nu
        return t


def inp_planar(xi: np.ndarray) -> np.ndarray:
    V = np.zeros(6)
    V[0], V[1], V[5] = xi[0], xi[1], xi[2]
    return V


def _motion_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Motion cross product [v; w] x [v2; w2] = [w x v2 + v x w2; w x w2], batched."""
    v, w, v2, w2 = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([np.cross(w, v2) + np.cross(v, w2), np.cross(w, w2)], -1)


def _fill(t: Terms, names, nu, diss, p_in, p_out, drv, ex, nu_prev, dt) -> None:
    r = (nu - nu_prev) / dt + diss - (p_in - p_out) - drv
    for k, name in enumerate(names):
        t.nu[name], t.diss[name] = float(nu[k]), float(diss[k])
        t.p_in[name], t.p_out[name], t.p_drive[name] = float(p_in[k]), float(p_out[k]), float(drv[k])
        t.excess[name] = float(ex[k])
        t.residual[name] = float(r[k]) if t.valid else 0.0


class StabilityChecker:
    """Sliding-window check of eq. (54) per subsystem and of the VPF cancellation per cut.

    Over the last `window` ticks, sum(r dt) must not exceed sum(excess dt) plus a round-off
    allowance of `rel_tol` times the sum of the magnitudes of the terms (docs/decisions.md).
    The margin is allowance + sum(excess dt) - sum(r dt) [J]; a negative margin is a
    violation. A subsystem is *flagged* when it violates on more than `persist` ticks.

    Args:
        window: ticks in the sliding window.
        rel_tol: relative round-off allowance (1e-9).
        persist: violation ticks after which the subsystem is reported by name.
        warmup: ticks not checked at the start: the law's derivative filters start at rest
            (filters.derivative_initial_state), so for the first few ticks its required
            accelerations are not the derivatives of its required velocities.
    """

    def __init__(self, window: int = 50, rel_tol: float = 1e-9, persist: int = 5, warmup: int = 20) -> None:
        self.window, self.rel_tol, self.persist, self.warmup = window, rel_tol, persist, warmup
        self.buf: dict[str, deque] = {}
        self.sums: dict[str, np.ndarray] = {}
        self.margin: dict[str, float] = {}
        self.stats: dict[str, dict] = {}
        self.cut_stats: dict[str, dict] = {}
        self.ticks = 0

    def add(self, t: Terms, dt: float, tick: int | None = None) -> None:
        """Add one tick's terms (a Terms from either side; call once per side per tick)."""
        if not t.valid or (tick is not None and tick < self.warmup):
            return
        for name, r in t.residual.items():
            row = np.array([r * dt, t.excess[name] * dt,
                            (abs(t.nu[name]) + (abs(t.diss[name]) + abs(t.p_in[name]) + abs(t.p_out[name])
                                                + abs(t.p_drive[name])) * dt)])
            q = self.buf.setdefault(name, deque())
            s = self.sums.setdefault(name, np.zeros(3))
            q.append(row)
            s += row
            if len(q) > self.window:
                s -= q.popleft()
            margin = self.rel_tol * s[2] + 1e-15 + s[1] - s[0]
            self.margin[name] = float(margin)
            st = self.stats.setdefault(name, {"violations": 0, "min_margin": np.inf, "max_margin": -np.inf,
                                              "first_violation_tick": None})
            st["min_margin"] = min(st["min_margin"], margin)
            st["max_margin"] = max(st["max_margin"], margin)
            if margin < 0:
                st["violations"] += 1
                if st["first_violation_tick"] is None:
                    st["first_violation_tick"] = tick
        for cut, (a, b, scale) in t.cancel.items():
            err = abs(a - b) / (scale + 1e-300) if scale > 0 else abs(a - b)
            c = self.cut_stats.setdefault(cut, {"cancel_err": 0.0, "max_abs_vpf": 0.0})
            c["cancel_err"] = max(c["cancel_err"], err)
            c["max_abs_vpf"] = max(c["max_abs_vpf"], abs(a))
        self.ticks += 1

    def flagged(self) -> list[str]:
        """Subsystems that kept violating (more than `persist` ticks), by name."""
        return [k for k, st in self.stats.items() if st["violations"] > self.persist]


def theta_groups(side: str, n_theta: int, slices: dict | None = None) -> dict[str, slice]:
    """Estimate groups for `theta_hat/<group>` telemetry: one per subsystem's estimates.

    Arm (slices = ArmParams.slices): link<i>, EE (10 each), joint<i> (q friction, motor
    side, k_f of joint i, concatenated in telemetry), env (f_e). Platform: Pc_body,
    wheel_<w> (10 each), wheel_joint_<w> (3 each).
    """
    out: dict[str, slice] = {}
    if side == "arm":
        n = (slices["body"].stop // N_THETA) - 1
        for b in range(n + 1):
            out["EE" if b == n else f"link{b + 1}"] = slice(b * N_THETA, (b + 1) * N_THETA)
        q0, p0, k0 = slices["q"].start, slices["phi"].start, slices["kf"].start
        for i in range(n):
            out[f"joint{i + 1}_q"] = slice(q0 + 2 * i, q0 + 2 * i + 2)
            out[f"joint{i + 1}_phi"] = slice(p0 + 3 * i, p0 + 3 * i + 3)
            out[f"joint{i + 1}_kf"] = slice(k0 + i, k0 + i + 1)
        out["env"] = slices["e"]
    else:
        out["Pc_body"] = slice(0, N_THETA)
        for i, w in enumerate(WHEELS):
            out[f"wheel_{w}"] = slice((i + 1) * N_THETA, (i + 2) * N_THETA)
        for i, w in enumerate(WHEELS):
            o = 5 * N_THETA + 3 * i
            out[f"wheel_joint_{w}"] = slice(o, o + 3)
    return out
