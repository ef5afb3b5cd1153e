"""Control and adaptation gains, with the bounds a live edit must respect.

Defaults are the paper's Table II (Section V-A); adaptation gains and parameter bounds
are not given in the paper and are ours (chosen so that the estimates move on the time
scale of one trajectory period; see docs/equations.md "Gains").
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

# Admissible range of every scalar gain, used to validate live edits (docs/design.md §4).
GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "K_EE": (0.0, 200.0), "K_B": (0.0, 500.0), "k_vq": (0.0, 500.0), "k_vphi": (0.0, 2000.0),
    "lambda_q": (0.0, 100.0), "lambda_x": (0.0, 100.0), "rho_link": (0.0, 10.0), "rho_ee": (0.0, 10.0),
    "rho_q": (0.0, 100.0), "rho_phi": (0.0, 100.0), "rho_rotor": (0.0, 100.0), "rho_kf": (0.0, 1e9),
    "rho_e": (0.0, 1e4),
    "K_Pc": (0.0, 2000.0), "K_vm": (0.0, 2000.0), "K_W": (0.0, 500.0), "k_A": (0.0, 500.0),
    "rho_pc": (0.0, 10.0), "rho_w": (0.0, 10.0), "rho_A": (0.0, 100.0), "rho_c": (0.0, 1e6), "damping": (1e-6, 1.0),
    "lambda_posture": (0.0, 50.0), "lambda_limit": (0.0, 50.0), "lp_cutoff_hz": (0.1, 100.0),
    "omega_motor": (10.0, 3000.0), "omega_link": (10.0, 3000.0),
}


def _arr(*v: float) -> np.ndarray:
    return np.array(v, dtype=float)


@dataclass(frozen=True)
class ArmGains:
    """Arm gains. Arrays are per link / joint (length n); K_* are diagonal gains on [v; w].

    Attributes:
        K_EE: EE velocity feedback (eq. 31), shape (6,).
        K_B: link velocity feedback, shape (n,) (times I6).
        k_vq, k_vphi: link- and motor-side joint gains (eq. 38), shape (n,).
        rho_link, rho_ee: update gains of link / EE rigid-body parameters (eq. 33).
        rho_q, rho_phi: link- / motor-side friction update gains (eq. 40).
        rho_rotor: rotor-inertia update gain (eq. 40); its signal ddphi_r e_p multiplies two
            differenced, noise-correlated signals, so it learns slowly.
        rho_kf: stiffness update gain (eq. 40).
        rho_e: contact-force update gain (eq. 30).
        Each rho_* is per squared bound half-width: parameter i steps by
        rho_* ((upper_i - lower_i) / 2)^2 s_i dt.
        lp_cutoff_hz: Butterworth cutoff for the filtered derivatives (Section V-A).
        omega_motor: bandwidth of the motor-rate observer that gives the law dphi [rad/s]
            (vdc_core.observers.MotorRateObserver, docs/decisions.md 35, 48).
        omega_link: bandwidth of the tracking differentiator that gives the law dq [rad/s]
            (vdc_core.observers.RateTracker, docs/decisions.md 36).
    """

    K_EE: np.ndarray = field(default_factory=lambda: 3.0 * np.ones(6))
    K_B: np.ndarray = field(default_factory=lambda: _arr(3, 20, 3, 3, 3, 3, 3))
    k_vq: np.ndarray = field(default_factory=lambda: _arr(4.5, 18, 4.5, 4.5, 4.5, 4.5, 4.5))
    # Table II: 40, 200, 40, 40, 40, 40, 40; joints 1 and 3 take joint 2's 200. Where q2
    # passes through 0 (dual scenario 1) joints 1 and 3 align, and with 40 the light mode of
    # link 2 twisting between them oscillated (joint 1 at its 39 N m limit, EE z 22 mm).
    # The wrists keep 40: k_vphi times the 3e-2 rad/s velocity noise is their torque noise,
    # and at 100 the command sat at their 9 N m, the bound then, in 5-11 % of ticks (decision 29,
    # docs/equations.md "Gains").
    k_vphi: np.ndarray = field(default_factory=lambda: _arr(200, 200, 200, 40, 40, 40, 40))
    # Update gains per group, each times the squared bound half-width of every parameter
    # (arm.make_arm_params; docs/decisions.md "Adaptation gains"). rho_e = 0: no contact in
    # free motion, so f_e_hat would only integrate model error (the rigid bodies learn it),
    # and it takes an unknown payload's weight from the EE mass estimate. A scenario with a
    # sustained contact force sets it (scenarios/ee_force.toml: 1; docs/decisions.md 37).
    rho_link: float = 10.0
    rho_ee: float = 6.0
    rho_q: float = 20.0
    rho_phi: float = 20.0
    rho_rotor: float = 1.0
    rho_kf: float = 0.02
    rho_e: float = 0.0
    lp_cutoff_hz: float = 3.0
    # Ours, not the paper's: with them the command's content above 50 Hz is 1-3 % of each
    # joint's rating instead of 5-21 % (decisions 35, 36). The motor observer's 100 rad/s
    # sets the arm's margin to torque latency: 300 held 1 extra tick, 100 holds 6 (7 grows
    # to the torque limits within 10 s; beyond, the latency stop, services.safe_stop) with
    # the tracking unchanged (decisions 48, 49, docs/reliability.md "The arm's delay margin").
    omega_motor: float = 100.0
    omega_link: float = 300.0

    @staticmethod
    def for_dof(n: int) -> ArmGains:
        """Default gains for an n-joint chain (Table II pattern repeated)."""
        g = ArmGains()
        if n == 7:
            return g
        return replace(g, K_B=3.0 * np.ones(n), k_vq=4.5 * np.ones(n), k_vphi=40.0 * np.ones(n))


@dataclass(frozen=True)
class PlatformGains:
    """Platform and task-level gains (Table II and ours).

    Attributes:
        K_Pc: MP body velocity feedback (eq. 31 at Pc), shape (6,).
        K_vm: virtual manipulator gain (eq. 51), shape (6,).
        K_W: wheel velocity feedback (eq. 43), shape (6,).
        k_A: wheel joint gain (eq. 46), scalar for all four.
        rho_pc, rho_w, rho_A: update gains (MP body, wheels, wheel joints).
        rho_c: update gain of the contacts' roller resistance theta_c (eq. 45); 0 = not
            adapted, the default (docs/decisions.md 44).
        lambda_q: joint-space position feedback (required velocity, eq. 23 in joint space).
        lambda_x: task-space position feedback Lambda (eq. 23).
        damping: damped-least-squares factor of J^+ (eq. 35).
        lambda_posture: null-space pull of the arm towards its start posture (task modes) [1/s].
        lambda_limit: null-space push of a joint away from its limit (task modes), the rate
            at the limit [rad/s] (vdc_core.task.LIMIT_MARGIN).
        lp_cutoff_hz: Butterworth cutoff of the filtered derivatives.
    """

    K_Pc: np.ndarray = field(default_factory=lambda: 6.0 * np.ones(6))
    K_vm: np.ndarray = field(default_factory=lambda: 12.0 * np.ones(6))
    K_W: np.ndarray = field(default_factory=lambda: 5.0 * np.ones(6))
    k_A: float = 8.0
    rho_pc: float = 1e-4
    rho_w: float = 1e-4
    rho_A: float = 0.05
    rho_c: float = 0.0
    lambda_q: float = 5.0
    lambda_x: float = 5.0
    damping: float = 1e-3
    lambda_posture: float = 1.0
    lambda_limit: float = 5.0
    lp_cutoff_hz: float = 3.0


def apply_overrides(gains, overrides: dict | None):
    """A copy of `gains` with `overrides` applied, every value checked against GAIN_BOUNDS.

    Raises:
        ValueError: unknown name (lists the valid ones), wrong shape, non-finite value,
            or a value outside its bound (says which bound it broke).
    """
    if not overrides:
        return gains
    valid = {f.name: getattr(gains, f.name) for f in fields(gains)}
    changes = {}
    for name, value in overrides.items():
        if name not in valid:
            raise ValueError(f"unknown gain {name!r}; valid gains: {', '.join(sorted(valid))}")
        current = valid[name]
        arr = np.asarray(value, dtype=float)
        if isinstance(current, np.ndarray):
            arr = np.broadcast_to(arr, current.shape).astype(float) if arr.ndim == 0 else arr
            if arr.shape != current.shape:
                raise ValueError(f"gain {name!r} needs shape {current.shape}, got {arr.shape}")
        elif arr.ndim != 0:
            raise ValueError(f"gain {name!r} is a scalar, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"gain {name!r} must be finite, got {value!r}")
        lo, hi = GAIN_BOUNDS.get(name, (0.0, np.inf))
        if np.any(arr < lo):
            raise ValueError(f"gain {name!r} = {value!r} is below its lower bound {lo}")
        if np.any(arr > hi):
            raise ValueError(f"gain {name!r} = {value!r} is above its upper bound {hi}")
        changes[name] = arr.copy() if isinstance(current, np.ndarray) else float(arr)
    return replace(gains, **changes)


def gains_to_dict(gains) -> dict[str, float | list[float]]:
    """Plain-Python view of a gains object (for JSON / msgpack)."""
    out: dict[str, float | list[float]] = {}
    for f in fields(gains):
        v = getattr(gains, f.name)
        out[f.name] = v.tolist() if isinstance(v, np.ndarray) else float(v)
    return out


# The admittance wheel interface's gains (Section V-A): M_mp, D_mp and the wheel-rate
# command limit (robot_params.WHEEL_RATE_LIMIT, the plant's and a bridge's clip, is 20 rad/s) [D].
ADMITTANCE_GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "inertia": (1e-3, 100.0), "damping": (0.0, 1000.0), "v_limit": (0.0, 50.0),
}


def check_admittance_gains(overrides: dict) -> dict[str, float]:
    """Validated admittance gain edits as floats.

    Raises:
        ValueError: unknown name (lists the valid ones), non-number, non-finite value, or a
            value outside its bound (says which).
    """
    out = {}
    for k, v in overrides.items():
        if k not in ADMITTANCE_GAIN_BOUNDS:
            raise ValueError(f"unknown gain {k!r}; valid gains: {', '.join(ADMITTANCE_GAIN_BOUNDS)}")
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            raise ValueError(f"gain {k!r} must be a number, got {v!r}")
        x = float(v)
        lo, hi = ADMITTANCE_GAIN_BOUNDS[k]
        if not np.isfinite(x) or x < lo or x > hi:
            raise ValueError(f"gain {k!r} = {x} outside [{lo}, {hi}]")
        out[k] = x
    return out
