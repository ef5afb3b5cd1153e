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
* Wheel-ground contacts C_i (eqs. 45, 71-72; the paper's "wheel-ground subsystems"): the
  required and actual contact forces are the law's wrench distribution (decisions 7) of the
  required and of the reference world's wrench. They lie along the constrained directions
  (roller axis, normal), where a rolling contact has no velocity (eq. 13), so only slip in
  the measured motion makes the VPF at C_i non-zero: that part is the ground's p_drive.
  The modelled part, along the rollers' free direction, is eq. (71)'s
  (chi_r - chi)^T Y_c (theta_c_hat - theta_c), and nu_Ci = 0 (theta_c is not adapted).
* The VPF at P_p is computed on both sides, but the force element reaches the platform one
  tick late (docs/design.md §3): the two sides differ by that lag, reported as `lag/Pp`, not as a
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

from vdc_core.jit import cross_rows, force_transform_inverse, motion_cross_rows, rigid_body_forces
from vdc_core.mecanum import N_FREE
from vdc_core.model import N_THETA, PLATFORM_O_A, PLATFORM_O_C
from vdc_core.rigid_body import mass_matrix

WHEELS = ("fl", "fr", "bl", "br")


def arm_subsystems(n: int = 7) -> list[str]:
    """Names of the arm's subsystems: links, EE, flexible joints, the contact estimator."""
    return [f"link{i + 1}" for i in range(n)] + ["EE"] + [f"joint{i + 1}" for i in range(n)] + ["env"]


def platform_subsystems() -> list[str]:
    """Names of the platform's subsystems: body, wheels, wheel joints, virtual manipulator,
    and the four wheel-ground contacts C_i (eqs. 45, 71-72; docs/decisions.md 31)."""
    return (["Pc_body"] + [f"wheel_{w}" for w in WHEELS] + [f"wheel_joint_{w}" for w in WHEELS] + ["vm"]
            + [f"ground_{w}" for w in WHEELS])


def arm_cuts(n: int = 7) -> list[str]:
    """Cuts whose two sides are both in the arm: B_i, T_i (i >= 2), T_EE, C."""
    return [f"B{i + 1}" for i in range(n)] + [f"T{i + 1}" for i in range(1, n)] + ["TEE", "C"]


def platform_cuts() -> list[str]:
    """Cuts whose two sides are both in the platform: Pc, A_i, W_i, C_i (wheel | ground contact)."""
    return ["Pc"] + [f"A_{w}" for w in WHEELS] + [f"W_{w}" for w in WHEELS] + [f"C_{w}" for w in WHEELS]


_TERMS = ("nu", "diss", "p_in", "p_out", "p_drive", "excess", "residual")


def _by_name(k: int):
    """Terms' per-subsystem dict of `arrays[k]`, built on first read (most ticks only the
    checker reads the arrays)."""
    def get(self) -> dict[str, float]:
        d = self._dicts.get(k)
        if d is None:
            d = self._dicts[k] = ({} if self.arrays is None else
                                  dict(zip(self.names, self.arrays[k].tolist(), strict=True)))
        return d
    return property(get, doc=f"{_TERMS[k]} per subsystem name")


@dataclass
class Terms:
    """One tick's stability terms (all float64, [W] for powers, [J] for nu).

    Attributes:
        names: the subsystems, in the order of `arrays`.
        arrays: (nu, diss, p_in, p_out, p_drive, excess, residual), one value per name.
        nu, diss, p_in, p_out, p_drive, excess, residual: the same per subsystem name.
        vpf: per cut, the VPF (driving side's view; C_i and Pp as computed).
        cancel: per cut, (driving side's value, driven side's value, |e| |F_r - F| >= |p|).
        valid: False on the first tick (no backward difference yet).
    """

    vpf: dict[str, float] = field(default_factory=dict)
    cancel: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    valid: bool = False
    names: tuple[str, ...] = ()
    arrays: tuple | None = None
    _dicts: dict = field(default_factory=dict, repr=False)

    nu, diss, p_in, p_out, p_drive, excess, residual = (_by_name(k) for k in range(len(_TERMS)))


class _ParEnergy:
    """1/2 (theta_ref - theta_hat)^2 / rho per estimate (0 where rho = 0: not adapted), for
    one reference and one rho: the mask and the divisor formed once."""

    def __init__(self, theta_ref: np.ndarray, rho: np.ndarray) -> None:
        self.theta_ref = theta_ref
        self.adapted = rho > 0
        self.div = np.where(self.adapted, rho, 1.0)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        return np.where(self.adapted, 0.5 * (self.theta_ref - theta) ** 2 / self.div, 0.0)


def _ref_forces(theta: np.ndarray, a: np.ndarray, V_r: np.ndarray, w: np.ndarray,
                e: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per body (rows): the net force Y theta = M a + C(w) V_r of the parameters theta, and
    s = Y^T e (eq. 32; e None: zeros), Y = Y(a, V_r, w) of eq. (31). The law's compiled
    regressor (vdc_core.jit); tests/vdc_core/test_stability_checker.py holds it to
    rigid_body's M a + C(w) V_r and regressor_explicit."""
    b = a.shape[0]
    F, s = np.empty((b, 6)), np.empty((b, N_THETA))
    c = np.ascontiguousarray
    rigid_body_forces(c(a), c(V_r), c(w), c(theta), np.zeros((b, 6)) if e is None else c(e), F, s)
    return F, s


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
        self.par_energy = _ParEnergy(self.theta_ref, params.rho)
        self.names = tuple(arm_subsystems(n))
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
        F_act = _ref_forces(self.th_b_ref, a_fd - g_loc, V, V[:, 3:])[0]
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
        Uinv = _inverse(U)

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
        ne, nf = _norm(e_root), _norm(dF)  # |e| |dF| >= |p|: the scale
        for i in range(n):
            t.cancel[f"B{i + 1}"] = (p_joint_out[i], p_link_in[i], ne[i] * nf[i])
            if i >= 1:
                t.cancel[f"T{i + 1}"] = (p_link_out[i - 1], p_joint_in[i], ne[i - 1] * nf[i])
        t.cancel["TEE"] = (p_link_out[n - 1], p_ee_in, ne[n - 1] * nf[n])
        t.cancel["C"] = (p_ee_out, p_env_in, _norm(e[n, :3]) * _norm(f_e_hat - f_e_ref))
        t.vpf = {k: float(v[0]) for k, v in t.cancel.items()}
        t.vpf["Pp"] = float(p_joint_in[0])

        # --- rigid bodies (eqs. 56-57, 61-63) -------------------------------------------
        th_out, rho, s = res.theta, p.rho, res.s
        par = self.par_energy(th_out)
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



    def prime(self, res, meas, vel, theta_in: np.ndarray, tau_t: np.ndarray | None = None) -> None:
        """Only what the next `update` needs from this tick (its state and nu): the same
        values `update` would leave, at a fraction of the cost (telemetry pairs)."""
        del theta_in
        p, n = self.p, self.n
        sl, ref = p.slices, self.theta_ref
        kf_ref = ref[sl["kf"]]
        tau_t = kf_ref * (meas.phi - meas.q) if tau_t is None else np.asarray(tau_t, float)
        d, u = tau_t / kf_ref, res.phi_r - vel.q_r
        self.prev = {"V": res.V.copy(), "dphi": np.array(meas.dphi, float), "dV_r": res.dV_r.copy(),
                     "ddphi_r": res.ddphi_r.copy(), "d": d}
        par = self.par_energy(res.theta)
        e = res.e
        nu_b = 0.5 * np.einsum("bi,bij,bj->b", e, self.M_ref, e) + par[sl["body"]].reshape(n + 1, N_THETA).sum(1)
        e_p = res.dphi_r - self.prev["dphi"]
        par_j = (par[sl["q"]].reshape(n, 2).sum(1) + par[sl["phi"]].reshape(n, 3).sum(1) + par[sl["kf"]])
        nu_j = 0.5 * ref[sl["phi"]].reshape(n, 3)[:, 0] * e_p**2 + 0.5 * kf_ref * (u - d) ** 2 + par_j
        self._nu_prev = np.concatenate([nu_b, nu_j, [par[sl["e"]].sum()]])


class PlatformStability:
    """Per-tick stability terms of the platform (Theorems 4-7).

    Args:
        params: PlatformControllerParams.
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
        self.th_A_ref = self.theta_ref[PLATFORM_O_A:PLATFORM_O_C].reshape(4, 3)
        self.th_c_ref = self.theta_ref[PLATFORM_O_C:].reshape(4, 2)
        self.M_ref = mass_matrix(self.th_b_ref)
        self.par_energy = _ParEnergy(self.theta_ref, params.rho)
        self.U_A_inv = np.linalg.inv(params.U_Pc_A)
        self.names = tuple(platform_subsystems())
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
        U_W_inv = _inverse(U_W)
        g_loc = np.vstack([p.g6, np.einsum("k,bkj->bj", p.g6, U_W)])
        F_act = _ref_forces(self.th_b_ref, (V - prev["V"]) / dt - g_loc, V, V[:, 3:])[0]
        F_Pp_act = np.asarray(inp.F_r_Pp if F_Pp_act is None else F_Pp_act, float)
        F_W_act = np.einsum("bij,bj->bi", U_W, F_act[1:])
        D_act = -F_act[0] - p.U_Pc_Pp @ F_Pp_act - F_W_act.sum(0)  # ^Pc F = 0 (eq. 77's actual force)
        # the reference world's contacts: the free-direction part Y_c(chi_r) theta_c_ref (eq. 45
        # with the reference parameters), the constraint part the same map as the law's
        chi_r, chi = res.chi
        sg_c = np.sign(chi_r)
        W_ref = (self.th_c_ref[:, 0] * chi_r + self.th_c_ref[:, 1] * sg_c)[:, None] * p.free_wrench
        F_C_act = (p.contact_wrench @ (D_act - W_ref.sum(0))).reshape(4, 6) + W_ref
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
        nA, neW, ne_Pc = _norm(dF_A), _norm(e_W_root), _norm(e_Pc)
        t.cancel["Pc"] = (p_Pc_vm, p_Pc_body, ne_Pc * _norm(res.F_Pc_r))
        for i, wn in enumerate(WHEELS):
            t.cancel[f"A_{wn}"] = (p_A_body[i], p_A_joint[i], ne_Pc * nA[i])
            t.cancel[f"W_{wn}"] = (p_W_joint[i], p_W_wheel[i], neW[i] * nA[i])
        # wheel-ground contacts C_i (eqs. 13, 45, 71-72), the ground's side: point forces at
        # the contact points (the wrench's moment part is c x f), contact-point velocity error
        v_c = e_W_root[:, :3] + _cross(e_W_root[:, 3:], p.contacts)
        df_c = dF_C[:, :3]
        p_C_ground = np.einsum("ij,ij->i", v_c, df_c)
        # free direction of each contact (the roller spins: perpendicular to the traction
        # (1, s_i), in the ground plane) vs the constrained ones (roller axis, normal)
        p_C_free = np.einsum("ij,ij->i", v_c, N_FREE) * np.einsum("ij,ij->i", df_c, N_FREE)  # Pc axes
        nC = _norm(dF_C)
        for i, wn in enumerate(WHEELS):
            t.cancel[f"C_{wn}"] = (p_C_wheel[i], p_C_ground[i], neW[i] * nC[i])
        t.vpf = {k: float(v[0]) for k, v in t.cancel.items()}
        t.vpf["Pp"] = float(p_Pp)

        # rigid bodies: body and wheels (eqs. 69-70, 75-76); s = Y^T e (eq. 32)
        a_root = (inp_planar(inp.dxi_r) - p.g6 + p.S * dw_r[:, None]
                  - _motion_cross(p.S * w[:, None], inp_planar(inp.xi_r) + p.S * w_r[:, None]))
        a_r = np.vstack([inp_planar(inp.dxi_r) - p.g6, np.einsum("bk,bkj->bj", a_root, U_W)])
        s_b = _ref_forces(self.th_b_ref, a_r, V_r, V[:, 3:], e)[1]
        rho = p.rho
        th_out = res.theta
        par = self.par_energy(th_out)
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
        rho_A = rho[PLATFORM_O_A:PLATFORM_O_C].reshape(4, 3)
        nu_A = 0.5 * rA[:, 0] * e_w**2 + par[PLATFORM_O_A:PLATFORM_O_C].reshape(4, 3).sum(1)
        exc_A = 0.5 * (rho_A * s_A**2).sum(1) * dt + 0.5 * np.abs(rA[:, 0] * e_w * (dw_r - prev["dw_r"]))
        diss_vm = e_Pc @ (self.K_vm * e_Pc)

        # ground contacts (eqs. 71-72): nu_Ci = sum (theta_c - theta_c_hat)^2 / (2 rho_c) (0 where
        # rho_c = 0, the default); the modelled VPF is the free-direction part
        # (chi_r - chi)^T Y_c (theta_c_hat - theta_c); the constrained-direction part, zero for a
        # rolling contact (eq. 13), is the measured motion's slip: the ground's port p_drive.
        e_c = chi_r - chi
        s_c = np.stack([chi_r * e_c, sg_c * e_c], -1)
        nu_C = par[PLATFORM_O_C:].reshape(4, 2).sum(1)
        exc_C = 0.5 * (rho[PLATFORM_O_C:].reshape(4, 2) * s_c**2).sum(1) * dt
        z4 = np.zeros(4)
        nu = np.concatenate([nu_b, nu_A, [0.0], nu_C])
        diss = np.concatenate([diss_b, self.k_A * e_w**2, [diss_vm], z4])
        p_in = np.concatenate([[p_Pc_body], p_W_wheel, p_A_joint, [0.0], p_C_ground])
        p_out = np.concatenate([[p_Pp + p_A_body.sum()], p_C_wheel, p_W_joint, [p_Pc_vm], z4])
        drv = np.concatenate([np.zeros(5), p_drv_A, [0.0], p_C_free - p_C_ground])
        ex = np.concatenate([exc_b, exc_A, [0.0], exc_C])
        _fill(t, self.names, nu, diss, p_in, p_out, drv, ex, self._nu_prev if t.valid else nu, dt)
        self._nu_prev = nu
        return t

    def prime(self, res, inp, theta_in: np.ndarray, F_Pp_act: np.ndarray | None = None) -> None:
        """Only what the next `update` needs from this tick (its state and nu), cheaply."""
        del theta_in, F_Pp_act
        p = self.p
        V, V_r = res.V, res.V_r
        e = V_r - V
        w, w_r, dw_r = np.asarray(inp.wheel_rate, float), np.asarray(inp.omega_r, float), np.asarray(inp.domega_r)
        c, s_ = np.cos(inp.wheel_angle), np.sin(inp.wheel_angle)
        U_W = c[:, None, None] * p.UW_c + s_[:, None, None] * p.UW_s + p.UW_1
        a_root = (inp_planar(inp.dxi_r) - p.g6 + p.S * dw_r[:, None]
                  - _motion_cross(p.S * w[:, None], inp_planar(inp.xi_r) + p.S * w_r[:, None]))
        dV_r = np.vstack([inp_planar(inp.dxi_r), np.einsum("bk,bkj->bj", a_root + p.g6, U_W)])
        self.prev = {"V": V.copy(), "w": w.copy(), "dw_r": dw_r.copy(), "dV_r": dV_r}
        par = self.par_energy(res.theta)
        e_w = w_r - w
        nu_b = 0.5 * np.einsum("bi,bij,bj->b", e, self.M_ref, e) + par[:5 * N_THETA].reshape(5, N_THETA).sum(1)
        nu_A = 0.5 * self.th_A_ref[:, 0] * e_w**2 + par[PLATFORM_O_A:PLATFORM_O_C].reshape(4, 3).sum(1)
        self._nu_prev = np.concatenate([nu_b, nu_A, [0.0], par[PLATFORM_O_C:].reshape(4, 2).sum(1)])


def inp_planar(xi: np.ndarray) -> np.ndarray:
    V = np.zeros(6)
    V[0], V[1], V[5] = xi[0], xi[1], xi[2]
    return V


def _norm(x: np.ndarray) -> np.ndarray | float:
    """Euclidean norm over the last axis (numpy's norm without its call overhead)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def _inverse(U: np.ndarray) -> np.ndarray:
    """The inverses of a (b, 6, 6) stack of force transforms (vdc_core.jit.force_transform_inverse)."""
    out = np.empty(U.shape)
    force_transform_inverse(np.ascontiguousarray(U), out)
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (n, 3) arrays, in np.cross's order of operations (the
    same bits, without its call overhead: vdc_core.jit.cross_rows)."""
    out = np.empty(np.shape(a))
    cross_rows(np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out


def _motion_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise motion cross product of two (n, 6) arrays: [v; w] x [v2; w2] =
    [w x v2 + v x w2; w x w2] (vdc_core.jit.motion_cross_rows)."""
    out = np.empty(np.shape(a))
    motion_cross_rows(np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out


def _fill(t: Terms, names, nu, diss, p_in, p_out, drv, ex, nu_prev, dt) -> None:
    r = (nu - nu_prev) / dt + diss - (p_in - p_out) - drv if t.valid else np.zeros(len(names))
    t.names, t.arrays = names, (nu, diss, p_in, p_out, drv, ex, r)


class StabilityChecker:
    """Sliding-window check of eq. (54) per subsystem and of the VPF cancellation per cut.

    Over the last `window` ticks, sum(r dt) must not exceed sum(excess dt) plus a round-off
    allowance of `rel_tol` times the sum of the magnitudes of the terms (docs/decisions.md).
    The margin is allowance + sum(excess dt) - sum(r dt) [J]; a negative margin is a
    violation. Only full windows are judged (`stats`); `margin` is also kept for the first,
    partial ones (telemetry). A subsystem is *flagged* when it violates on more than
    `persist` ticks.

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
        self.buf: dict[tuple, deque] = {}
        self.sums: dict[tuple, np.ndarray] = {}
        self.margin: dict[str, float] = {}
        # per side (its names, in order), as arrays: violations, min and max margin, first
        # violation tick (-1: none); per side's cuts: max cancellation error, max |VPF|
        self._subs: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cuts: dict[tuple, np.ndarray] = {}
        self.ticks = 0

    @property
    def stats(self) -> dict[str, dict]:
        """Per subsystem: violations, min_margin, max_margin (over full windows; inf / -inf
        before the first), first_violation_tick (None: none)."""
        out: dict[str, dict] = {}
        for names, (viol, lo, hi, first) in self._subs.items():
            for k, name in enumerate(names):
                out[name] = {"violations": int(viol[k]), "min_margin": float(lo[k]), "max_margin": float(hi[k]),
                             "first_violation_tick": int(first[k]) if first[k] >= 0 else None}
        return out

    @property
    def cut_stats(self) -> dict[str, dict]:
        """Per cut: cancel_err (max relative cancellation error), max_abs_vpf."""
        return {cut: {"cancel_err": float(c[0, k]), "max_abs_vpf": float(c[1, k])}
                for cuts, c in self._cuts.items() for k, cut in enumerate(cuts)}

    def add(self, t: Terms, dt: float, tick: int | None = None) -> None:
        """Add one tick's terms (a Terms from either side; call once per side per tick)."""
        if not t.valid or (tick is not None and tick < self.warmup):
            return
        names = t.names
        g = self.buf.get(names)
        if g is None:  # one ring per side (its subsystems, in order): [r dt, excess dt, |terms|]
            g = self.buf[names] = deque()
            self.sums[names] = np.zeros((3, len(names)))
            n = len(names)
            self._subs[names] = (np.zeros(n, np.int64), np.full(n, np.inf), np.full(n, -np.inf),
                                 np.full(n, -1, np.int64))
        nu, diss, p_in, p_out, drv, ex, r = t.arrays
        row = np.stack([r * dt, ex * dt, np.abs(nu) + (np.abs(diss) + np.abs(p_in) + np.abs(p_out)
                                                        + np.abs(drv)) * dt])
        sums = self.sums[names]
        g.append(row)
        sums += row
        if len(g) > self.window:
            sums -= g.popleft()
        margin = self.rel_tol * sums[2] + 1e-15 + sums[1] - sums[0]
        full = len(g) >= self.window  # a window is `window` ticks: the first partial ones are not judged
        self.margin.update(zip(names, margin.tolist(), strict=True))
        if full:  # fmin / fmax: a NaN margin leaves them, as a comparison would
            viol, lo, hi, first = self._subs[names]
            np.fmin(lo, margin, out=lo)
            np.fmax(hi, margin, out=hi)
            bad = margin < 0
            if bad.any():
                viol += bad
                if tick is not None:
                    first[bad & (first < 0)] = tick
        if t.cancel:
            cuts = tuple(t.cancel)
            c = self._cuts.get(cuts)
            if c is None:
                c = self._cuts[cuts] = np.zeros((2, len(cuts)))
            a, b, scale = np.array(list(t.cancel.values()), dtype=float).T
            d = np.abs(a - b)
            err = d / np.where(scale > 0, scale + 1e-300, 1.0)  # d where the scale is 0
            np.fmax(c[0], err, out=c[0])
            np.fmax(c[1], np.abs(a), out=c[1])
        self.ticks += 1

    def flagged(self) -> list[str]:
        """Subsystems that kept violating (more than `persist` ticks), by name."""
        return [k for k, st in self.stats.items() if st["violations"] > self.persist]


def theta_groups(side: str, n_theta: int, slices: dict | None = None) -> dict[str, slice]:
    """Estimate groups for `theta_hat/<group>` telemetry: one per subsystem's estimates.

    Arm (slices = ArmParams.slices): link<i>, EE (10 each), joint<i>_q (link-side
    friction, 2), joint<i>_phi (motor side, 3), joint<i>_kf (stiffness, 1), env (f_e, 3).
    Platform: Pc_body, wheel_<w> (10 each), wheel_joint_<w> (3 each), contact_<w> (theta_c, 2 each).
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
            o = PLATFORM_O_A + 3 * i
            out[f"wheel_joint_{w}"] = slice(o, o + 3)
        for i, w in enumerate(WHEELS):
            out[f"contact_{w}"] = slice(PLATFORM_O_C + 2 * i, PLATFORM_O_C + 2 * i + 2)
    return out


# --- telemetry (docs/services.md "Stability telemetry") -------------------------------------

@dataclass
class StabilityTelemetry:
    """The stability state a controller owns for its telemetry (one per node).

    The terms of a tick need the previous tick (backward differences, nu_{k-1}), so the
    controller hands over, on telemetry ticks only, the raw inputs of the previous tick and
    of this one (references it kept, no copies); the terms are evaluated for that pair, so
    the stability work is two numpy evaluations per telemetry tick (50 Hz) and none in
    between. The checker's window is over these sampled pairs (`window` samples).

    Attributes:
        side: "arm" or "platform".
        model: the ArmStability / PlatformStability (rebuilt when the params change).
        checker: the sliding-window checker over the sampled pairs.
        samples: telemetry ticks seen.
    """

    side: str
    window: int = 50
    model: object | None = None
    checker: StabilityChecker = field(init=False)
    samples: int = 0
    errors: int = 0
    names: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.checker = StabilityChecker(window=self.window)


def stability_telemetry(st: StabilityTelemetry, params, prev: tuple | None, cur: tuple,
                        tick: int) -> dict[str, np.ndarray]:
    """The named stability arrays of one telemetry tick (the contract of docs/services.md).

    Args:
        st: the controller's StabilityTelemetry.
        params: the ArmParams / PlatformControllerParams the law used this tick.
        prev, cur: the raw inputs of the previous tick and of this one: arm
            (res, meas, vel, theta_in, tau_t), platform (res, inp, theta_in); prev None on
            the first tick.
        tick: the controller's tick count (the first `StabilityChecker` warm-up ticks, the
            law's filters starting at rest, are not checked).

    Returns:
        ``vpf/<cut>``, ``nu/<subsystem>``, ``diss/<subsystem>``, ``vs_margin/<subsystem>``
        (shape (1,); the margin is 0 until the first checked pair), ``theta_hat/<group>``,
        ``theta_lo/<group>``, ``theta_hi/<group>``, ``pinned/<group>`` (1.0 where the estimate
        sits at a bound), all float64 and finite.
    """
    if st.model is None or st.model.p is not params:  # type: ignore[attr-defined]
        st.model = ArmStability(params) if st.side == "arm" else PlatformStability(params)
    m = st.model
    m.prev, m._nu_prev = None, None  # type: ignore[attr-defined]
    try:
        if prev is not None:
            m.prime(*prev)  # type: ignore[attr-defined]
        t = m.update(*cur)  # type: ignore[attr-defined]
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):  # telemetry never stops control
        st.errors += 1
        return {}
    st.checker.add(t, params.dt, tick)  # not before the checker's warm-up tick
    st.samples += 1
    names = st.names.get(id(params))
    if names is None:  # the names of this side, in a fixed order (once per parameter set)
        groups = theta_groups(st.side, len(cur[0].theta), getattr(params, "slices", None))
        names = (list(t.vpf), list(t.names), groups)
        st.names = {id(params): names}
    cuts, subs, groups = names
    vpf = np.array([t.vpf[k] for k in cuts])
    nu, diss = t.arrays[0], t.arrays[1]  # type: ignore[index]
    margin = np.array([st.checker.margin.get(k, 0.0) for k in subs])
    out: dict[str, np.ndarray] = {f"vpf/{k}": vpf[i:i + 1] for i, k in enumerate(cuts)}
    for i, k in enumerate(subs):
        out[f"nu/{k}"], out[f"diss/{k}"], out[f"vs_margin/{k}"] = nu[i:i + 1], diss[i:i + 1], margin[i:i + 1]
    theta = np.array(cur[0].theta, float)
    lo, hi = np.asarray(params.lower, float), np.asarray(params.upper, float)
    pin = ((theta <= lo) | (theta >= hi)).astype(float)
    for g, sl in groups.items():
        out[f"theta_hat/{g}"], out[f"theta_lo/{g}"], out[f"theta_hi/{g}"], out[f"pinned/{g}"] = (
            theta[sl], lo[sl], hi[sl], pin[sl])
    return out


def telemetry_names(side: str, n: int = 7) -> list[str]:
    """Every name `stability_telemetry` publishes for a side (the documented contract)."""
    if side == "arm":
        subs, cuts = arm_subsystems(n), arm_cuts(n) + ["Pp"]
        groups = ([f"link{i + 1}" for i in range(n)] + ["EE"]
                  + [f"joint{i + 1}_{p}" for i in range(n) for p in ("q", "phi", "kf")] + ["env"])
    else:
        subs, cuts = platform_subsystems(), platform_cuts() + ["Pp"]
        groups = (["Pc_body"] + [f"wheel_{w}" for w in WHEELS] + [f"wheel_joint_{w}" for w in WHEELS]
                  + [f"contact_{w}" for w in WHEELS])
    return ([f"vpf/{c}" for c in cuts] + [f"{k}/{s}" for k in ("nu", "diss", "vs_margin") for s in subs]
            + [f"{k}/{g}" for k in ("theta_hat", "theta_lo", "theta_hi", "pinned") for g in groups])
