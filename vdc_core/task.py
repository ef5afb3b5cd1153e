"""The task level: references, required velocities and the task priority.

* References: the paper's joint-space experiment (eq. 87), the EE experiment (Section
  V-C), dual EE + platform tracking (Section V-D, scenarios 1 and 2), and "hold".
* Required velocities: joint space q_dot_r = q_dot_d + lambda (q_d - q); task space
  x_dot_r = x_dot_d + Lambda (x_d - x_e) (eq. 23), v_r = J^+ x_dot_r (eq. 35) with a
  damped least-squares inverse through the 6x6 system (docs/design.md §2: several times cheaper
  than pinv); dual tracking v_r = J^+ x_ee + N1 (J2 N1)^+ (x_mp - J2 J^+ x_ee) (V-D).
* v = [wheel rates (4), arm joint rates (7)] (eq. 7); J = [J_p Psi, J_m].
* Lowest priority, in the null space of every task: a pull towards the start posture and
  a push away from the joint limits (decision 11).

Positions are world coordinates; EE positions of the paper are in the paper frame
(world minus `PAPER_FRAME_OFFSET`, docs/robot.md §3), which only shifts z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from vdc_core.gains import PlatformGains
from vdc_core.jit import dls as jit_dls
from vdc_core.mecanum import forward_matrix, inverse_matrix
from vdc_core.model import WmmModel, build_wmm_model
from vdc_core.reference_clock import RAMP_S, ReferenceClock, ramp_from_rest
from vdc_core.robot_params import Q_PAPER0, ROBOT, RobotParams

# Fraction of a joint's range beyond which the null space pushes it back (decision 11).
LIMIT_MARGIN = 0.7
# Largest damping of the platform task near a singularity of J2 N1 (TaskLevel._secondary_damping).
SECONDARY_DAMPING = 0.1


def smooth_step(t: float, T: float) -> tuple[float, float, float]:
    """s(t) = t/T - sin(2 pi t / T) / (2 pi) of eq. (87), clamped to [0, T]; (s, ds, dds)."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    w = 2 * math.pi / T
    return t / T - math.sin(w * t) / (2 * math.pi), (1 - math.cos(w * t)) / T, w * math.sin(w * t) / T


def _frozen_zeros(n: int) -> np.ndarray:
    z = np.zeros(n)
    z.setflags(write=False)
    return z


_Z3, _Z7 = _frozen_zeros(3), _frozen_zeros(7)


class Desired:
    """Desired motion at one instant (absent fields are shared read-only zeros).

    Attributes:
        mode: "joint", "ee" or "dual".
        q_p, dq_p, ddq_p: platform (x, y, yaw) world [m, rad] (joint mode; dual uses x, y).
        q, dq, ddq: arm joints (joint mode).
        x_ee, dx_ee: EE position (world) and velocity (ee, dual modes).
    """

    __slots__ = ("mode", "q_p", "dq_p", "ddq_p", "q", "dq", "ddq", "x_ee", "dx_ee")

    def __init__(self, mode: str, q_p=_Z3, dq_p=_Z3, ddq_p=_Z3, q=_Z7, dq=_Z7, ddq=_Z7, x_ee=_Z3, dx_ee=_Z3):
        self.mode, self.q_p, self.dq_p, self.ddq_p = mode, q_p, dq_p, ddq_p
        self.q, self.dq, self.ddq, self.x_ee, self.dx_ee = q, dq, ddq, x_ee, dx_ee


def time_scaled(d: Desired, sigma: float, dsigma: float) -> Desired:
    """The desired motion at reference time s seen at sim time t with ds/dt = sigma
    (vdc_core.reference_clock): velocities sigma x', accelerations sigma^2 x'' + dsigma x'."""
    s2 = sigma * sigma
    return Desired(d.mode, q_p=d.q_p, dq_p=sigma * d.dq_p, ddq_p=s2 * d.ddq_p + dsigma * d.dq_p, q=d.q,
                   dq=sigma * d.dq, ddq=s2 * d.ddq + dsigma * d.dq, x_ee=d.x_ee, dx_ee=sigma * d.dx_ee)


TRAJECTORIES = ("hold", "joint", "ee", "dual1", "dual2")


@dataclass(frozen=True)
class JointTrajectoryParams:
    """eq. (87): platform x and arm joints move by the smooth step s(t/T) (Section V-B).

    Attributes:
        T: duration of the move [s].
        platform_x: platform x start and end [m] (None: from the start pose, +0.5 m).
        joints: 1-based numbers of the moving joints.
        q_start: their start angles [rad] (None: the start posture's).
        q_end: their end angles [rad].
        moves: how many moves of T each: the odd ones go start -> end, the even ones back
            (1, the paper's: one move, then hold; more: a persistently exciting run).
    """

    T: float = 20.0
    platform_x: tuple[float, float] | None = None
    joints: tuple[int, ...] = (2, 4, 6)
    q_start: tuple[float, ...] | None = None
    q_end: tuple[float, ...] = (0.0, math.pi / 6, math.pi / 3)
    moves: int = 1


@dataclass(frozen=True)
class EeParams:
    """Section V-C: x_ee,r = x_ee0 + [0, a_y sin(pi t/T), a_z sin(2 pi t/T)].

    Attributes:
        T: half period of the y motion [s]; amplitude_y, amplitude_z: [m]
        (amplitude_z None: amplitude_y / 2, the paper's ratio).
        start_ramp: entry from rest [s] (Reference.desired; 0: the paper's velocity step).
    """

    T: float = 15.0
    amplitude_y: float = 0.2
    amplitude_z: float | None = None
    start_ramp: float = RAMP_S


@dataclass(frozen=True)
class DualParams:
    """Section V-D: EE x_ee0 + [R_ee sin(pi t/T), -R_ee/2 sin(2 pi t/T), 0]; platform
    x_mp0 + [-R_mp cos(pi t/T) + R_mp, -R_mp sin(pi t/T)].

    Attributes:
        T: [s]; R_ee, R_mp: [m] (R_mp None: +0.2 for dual1, -0.2 for dual2).
        start_ramp: entry from rest [s] (Reference.desired; 0: the paper's velocity step).
    """

    T: float = 10.0
    R_ee: float = 0.2
    R_mp: float | None = None
    start_ramp: float = RAMP_S


@dataclass(frozen=True)
class HoldParams:
    """Hold the start posture and pose (no parameters)."""


TRAJECTORY_PARAMS: dict[str, type] = {"hold": HoldParams, "joint": JointTrajectoryParams, "ee": EeParams,
                                      "dual1": DualParams, "dual2": DualParams}


def _number(name: str, key: str, v, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"trajectory {name!r}: {key} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"trajectory {name!r}: {key} = {v} must be positive")
    return float(v)


def _numbers(name: str, key: str, v, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or (n is not None and len(v) != n):
        raise ValueError(f"trajectory {name!r}: {key} must be a list of {n or 'some'} numbers, got {v!r}")
    return tuple(_number(name, f"{key}[{i}]", x) for i, x in enumerate(v))


def parse_trajectory_params(name: str, raw: dict | None):
    """Validate a trajectory's parameter table once (scenario `[trajectory.params]`).

    Raises:
        ValueError: unknown trajectory or key (lists the valid ones), wrong type,
            non-finite value, non-positive T, a joint number outside 1..7, or lists of
            different lengths; the message names the key.
    """
    if name not in TRAJECTORY_PARAMS:
        raise ValueError(f"unknown trajectory {name!r}; valid: {', '.join(TRAJECTORIES)}")
    cls = TRAJECTORY_PARAMS[name]
    raw = dict(raw or {})
    valid = tuple(cls.__dataclass_fields__)
    for k in raw:
        if k not in valid:
            hint = f"valid keys: {', '.join(valid)}" if valid else "it takes no parameters"
            raise ValueError(f"trajectory {name!r}: unknown parameter {k!r}; {hint}")
    kw: dict = {}
    for k, v in raw.items():
        if k == "T":
            kw[k] = _number(name, k, v, positive=True)
        elif k == "start_ramp":
            kw[k] = _number(name, k, v)
            if kw[k] < 0.0:
                raise ValueError(f"trajectory {name!r}: start_ramp = {v} must be >= 0 (0: no ramp)")
        elif k == "platform_x":
            kw[k] = _numbers(name, k, v, 2)
        elif k == "joints":
            if not isinstance(v, list | tuple) or not v or not all(
                    isinstance(j, int) and not isinstance(j, bool) and 1 <= j <= 7 for j in v):
                raise ValueError(f"trajectory {name!r}: joints must be a list of joint numbers in 1..7, got {v!r}")
            if len(set(v)) != len(v):
                raise ValueError(f"trajectory {name!r}: joints has a repeated joint: {v!r}")
            kw[k] = tuple(int(j) for j in v)
        elif k == "moves":
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"trajectory {name!r}: moves must be an integer >= 1, got {v!r}")
            kw[k] = v
        elif k in ("q_start", "q_end"):
            kw[k] = _numbers(name, k, v)
        else:
            kw[k] = _number(name, k, v)
    p = cls(**kw)
    if isinstance(p, JointTrajectoryParams):
        for k in ("q_start", "q_end"):
            vals = getattr(p, k)
            if vals is not None and len(vals) != len(p.joints):
                raise ValueError(f"trajectory {name!r}: {k} has {len(vals)} values for {len(p.joints)} joints")
    return p


@dataclass(frozen=True)
class Reference:
    """A named reference of the paper, evaluated by `desired(t)`.

    Attributes:
        name: one of TRAJECTORIES.
        q0: initial arm joints (7,); pose0: initial platform pose (3,).
        x_ee0: initial EE position (world) for the task-space references.
        params: the trajectory's validated parameters (TRAJECTORY_PARAMS[name]).
    """

    name: str
    q0: np.ndarray
    pose0: np.ndarray
    x_ee0: np.ndarray
    params: JointTrajectoryParams | EeParams | DualParams | HoldParams

    def __post_init__(self) -> None:
        p = self.params
        if isinstance(p, JointTrajectoryParams):  # resolve the defaults that depend on the start once
            x0, xf = p.platform_x or (self.pose0[0], self.pose0[0] + 0.5)
            joints = np.array(p.joints, dtype=int) - 1  # 1-based in files
            q_start = np.array(p.q_start if p.q_start is not None else self.q0[joints], dtype=float)
            object.__setattr__(self, "_joint", (float(x0), float(xf), joints, q_start,
                                                np.array(p.q_end, dtype=float) - q_start))

    def desired(self, t: float) -> Desired:
        """The desired motion at time t [s].

        The task-space references of Sections V-C and V-D start at full velocity (0.06 m/s
        for the EE and the platform in V-D); the robot starts at rest. They are entered
        from rest: evaluated at s(t), whose rate ramps 0 -> 1 over `start_ramp` seconds
        (the quintic of vdc_core.reference_clock), so afterwards they run start_ramp / 2
        behind t. With the step, the platform's wheel admittance (M_mp / (D_mp + k_A) =
        72 ms) lags it by 2.3 mm in dual scenario 1 (decision 33).
        """
        p = self.params
        ramp = getattr(p, "start_ramp", 0.0)
        if ramp > 0.0 and t < ramp:
            s, sigma, dsigma = ramp_from_rest(t, ramp)
            return time_scaled(self._desired(s), sigma, dsigma)
        return self._desired(t - 0.5 * ramp)

    def _desired(self, t: float) -> Desired:
        p = self.params
        if isinstance(p, HoldParams):
            return Desired("joint", q_p=self.pose0.copy(), q=self.q0.copy())
        if isinstance(p, JointTrajectoryParams):  # eq. (87): MP x and joints 2, 4, 6 (Section V-B)
            x0, xf, joints, q_start, delta = self._joint  # type: ignore[attr-defined]
            k = min(int(t // p.T), p.moves - 1) if t > 0.0 else 0  # the current move
            sm, ds, dds = smooth_step(t - k * p.T, p.T)
            if k % 2:  # the way back
                sm, ds, dds = 1.0 - sm, -ds, -dds
            q_p, dq_p, ddq_p = self.pose0.copy(), np.zeros(3), np.zeros(3)
            q_p[0], dq_p[0], ddq_p[0] = x0 + (xf - x0) * sm, (xf - x0) * ds, (xf - x0) * dds
            q, dq, ddq = self.q0.copy(), np.zeros(7), np.zeros(7)
            q[joints], dq[joints], ddq[joints] = q_start + delta * sm, delta * ds, delta * dds
            return Desired("joint", q_p=q_p, dq_p=dq_p, ddq_p=ddq_p, q=q, dq=dq, ddq=ddq)
        if isinstance(p, EeParams):  # Section V-C: y = 0.2 sin(pi t/15), z = 0.1 sin(2 pi t/15)
            ay = p.amplitude_y
            az = ay / 2 if p.amplitude_z is None else p.amplitude_z
            w = math.pi / p.T
            x = self.x_ee0 + np.array([0.0, ay * math.sin(w * t), az * math.sin(2 * w * t)])
            dx = np.array([0.0, ay * w * math.cos(w * t), 2 * az * w * math.cos(2 * w * t)])
            return Desired("ee", x_ee=x, dx_ee=dx, q_p=self.pose0.copy())
        # Section V-D, dual1 / dual2
        R = p.R_ee
        R_mp = p.R_mp if p.R_mp is not None else (0.2 if self.name == "dual1" else -0.2)
        w = math.pi / p.T
        x = self.x_ee0 + np.array([R * math.sin(w * t), -R / 2 * math.sin(2 * w * t), 0.0])
        dx = np.array([R * w * math.cos(w * t), -R * w * math.cos(2 * w * t), 0.0])
        q_p = self.pose0.copy()
        dq_p = np.zeros(3)
        q_p[0] += -R_mp * math.cos(w * t) + R_mp
        q_p[1] += -R_mp * math.sin(w * t)
        dq_p[0], dq_p[1] = R_mp * w * math.sin(w * t), -R_mp * w * math.cos(w * t)
        return Desired("dual", x_ee=x, dx_ee=dx, q_p=q_p, dq_p=dq_p)


def make_reference(name: str = "joint", params: dict | None = None, q0=None, pose0=None,
                   wmm: WmmModel | None = None) -> Reference:
    """Reference `name` starting at the paper's q0 (or the given start); `params` is the
    raw parameter table (validated here, once) or an already parsed params object."""
    if name not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r}; valid: {', '.join(TRAJECTORIES)}")
    if not isinstance(params, JointTrajectoryParams | EeParams | DualParams | HoldParams):
        params = parse_trajectory_params(name, params)
    q0 = np.array(Q_PAPER0 if q0 is None else q0, dtype=float)
    pose0 = np.zeros(3) if pose0 is None else np.asarray(pose0, dtype=float)
    wmm = wmm or build_wmm_model()
    x_ee0 = ee_pose(wmm, pose0, q0)[0]
    return Reference(name=name, q0=q0, pose0=pose0, x_ee0=x_ee0, params=params)


def ee_pose(wmm: WmmModel, pose: np.ndarray, q: np.ndarray, data: pin.Data | None = None):
    """EE position (world) and rotation."""
    data = data or wmm.model.createData()
    pin.framesForwardKinematics(wmm.model, data, WmmModel.q_of(pose[0], pose[1], pose[2], q))
    M = data.oMf[wmm.ee_frame]
    return M.translation.copy(), M.rotation.copy()


def dls(J: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse J^T (J J^T + d^2 I)^-1 through the small system (eq. 35)."""
    return jit_dls(np.ascontiguousarray(J), float(damping))


@dataclass
class TaskLevel:
    """Required velocities for the whole WMM from a reference (stateless but for scratch).

    Attributes:
        ref: the reference.
        lambda_q, lambda_x: position feedback gains (joint / task space) [1/s].
        damping: DLS damping.
        lambda_posture: null-space pull towards the start posture (task modes) [1/s].
        lambda_limit: null-space push away from a joint limit (task modes): the rate at the
            limit [rad/s], growing quadratically from LIMIT_MARGIN of the range.
        clock: the reference's time (held while the robot is held; vdc_core.reference_clock).
    """

    ref: Reference
    lambda_q: float = PlatformGains.lambda_q  # the platform node's defaults (vdc_core.gains)
    lambda_x: float = PlatformGains.lambda_x
    damping: float = PlatformGains.damping
    lambda_posture: float = PlatformGains.lambda_posture
    lambda_limit: float = PlatformGains.lambda_limit
    robot: RobotParams = ROBOT
    clock: ReferenceClock = field(default_factory=ReferenceClock)

    def __post_init__(self) -> None:
        self.wmm = build_wmm_model(self.robot)
        self.data = self.wmm.model.createData()
        self.F = forward_matrix(self.robot.platform)  # xi = F omega
        self.K = inverse_matrix(self.robot.platform)  # omega = K xi
        self.R0 = ee_pose(self.wmm, self.ref.pose0, self.ref.q0)[1]
        limits = np.array([j.q_limit for j in self.robot.arm_joints])
        self._inv_limit = np.where(np.isfinite(limits), 1.0 / limits, 0.0)  # 0: continuous joint
        # Where J2 N1 is well conditioned its smallest singular value is that of J2 itself
        # (a wheel-rate to platform-velocity scale). Below 90 % of it a singularity is near;
        # dual scenario 1 stays above 98 %, scenario 2 falls to 5 %.
        self._sigma_floor = 0.9 * float(np.linalg.svd(self.F[:2], compute_uv=False).min())
        self._sigma_floor2 = self._sigma_floor**2
        self._eye = np.eye(11)  # read only, for N1 = I - J^+ J
        self._eye.setflags(write=False)

    def rebase(self, ref: Reference) -> None:
        """Follow `ref` from now on (its start posture is the null space's pull and its start
        orientation the EE's in Section V-C)."""
        self.ref = ref
        self.R0 = ee_pose(self.wmm, ref.pose0, ref.q0)[1]

    def jacobian(self, pose: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """EE position, rotation and J (6, 11) w.r.t. v = [wheel rates, dq] (eq. 7), world axes."""
        qq = WmmModel.q_of(pose[0], pose[1], pose[2], q)
        J6 = pin.computeFrameJacobian(self.wmm.model, self.data, qq, self.wmm.ee_frame, pin.LOCAL_WORLD_ALIGNED)
        M = self.data.oMf[self.wmm.ee_frame]
        J = np.empty((6, 11))  # [J6's linear part times F, J6's angular part], as np.hstack would
        J[:, :4] = J6[:, :3] @ self.F
        J[:, 4:] = J6[:, 3:]
        return M.translation.copy(), M.rotation.copy(), J

    def desired(self, t: float) -> Desired:
        """The desired motion at sim time t: the reference at its own time s(t), held while
        the robot is held (self.clock)."""
        s_ref, sigma, dsigma = self.clock.at(t)
        d = self.ref.desired(s_ref)
        return time_scaled(d, sigma, dsigma) if sigma != 1.0 or dsigma != 0.0 else d

    def required(self, t: float, pose: np.ndarray, q: np.ndarray, q_kin: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, Desired, np.ndarray | None]:
        """Required body twist xi_r (3,), arm joint rates dq_r (7,), the desired motion and
        the EE position (task modes; None in joint mode) at time t.

        Joint mode: q_dot_r = q_dot_d + lambda (q_d - q) for the arm and the platform
        (world), then body twist by J_x^T. Task modes: eq. (23) and (35) / Section V-D, the
        EE's feedback at the measured q, the Jacobians (J^+, N1, (J2 N1)^+) at q_kin when
        given (PlatformController.kinematic_posture, decision 46), else at q.
        """
        d = self.desired(t)
        if d.mode != "ee":  # the platform's yaw, world from body (the EE task needs none)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        if d.mode == "joint":
            e_p = d.q_p - pose
            e_p[2] = (e_p[2] + math.pi) % (2 * math.pi) - math.pi
            dq_p_r = d.dq_p + self.lambda_q * e_p
            return Rz.T @ dq_p_r, d.dq + self.lambda_q * (d.q - q), d, None
        if q_kin is None:
            x, R, J = self.jacobian(pose, q)
        else:  # J first: the EE's forward kinematics at q then overwrite the scratch data
            J = self.jacobian(pose, q_kin)[2]
            x, R = ee_pose(self.wmm, pose, q, self.data)
        dx_r = d.dx_ee + self.lambda_x * (d.x_ee - x)  # eq. (23)
        if d.mode == "dual":
            # Section V-D defines x_ee,r as a position only: the EE orientation is left to the
            # null space. Holding it too left the arm two redundant DoF, and with the tool
            # pointing forward the EE cannot come 0.4 m closer to the arm base at t = 10 s
            # without joint 4 passing its limit (decision 11).
            J = J[:3]
        else:  # Section V-C: hold the initial orientation as well
            dx_r = np.concatenate([dx_r, self.lambda_x * pin.log3(self.R0 @ R.T)])
        Jp = dls(J, self.damping)
        v_r = Jp @ dx_r  # eq. (35)
        J_all = J
        if d.mode == "dual":  # Section V-D: platform (x, y) in the null space of the EE task
            J2 = np.zeros((2, 11))
            J2[:, :4] = (Rz @ self.F)[:2]
            N1 = self._eye - Jp @ J
            dx_mp = d.dq_p[:2] + self.lambda_x * (d.q_p[:2] - pose[:2])
            v_r = v_r + N1 @ self._secondary_inverse(J2 @ N1) @ (dx_mp - J2 @ v_r)
            J_all = np.empty((5, 11))  # [J; J2], as np.vstack would
            J_all[:3], J_all[3:] = J, J2
        z = self._null_space_motion(q)
        if z is not None:
            # Lowest priority, in the null space of every task above (J N = 0).
            v_r = v_r + z - dls(J_all, self.damping) @ (J_all @ z)
        return self.F @ v_r[:4], v_r[4:], d, x

    def _secondary_inverse(self, A: np.ndarray) -> np.ndarray:
        """(J2 N1)^+ for the platform task inside the EE task's null space (A: 2 x 11).

        Where the platform cannot follow its task without moving the EE (dual scenario 2:
        the arm stretched out, J2 N1 near rank 1), an undamped inverse sends the joints
        spinning (hundreds of rad/s) and loses the EE task it must respect. This is the
        algorithmic singularity of task priority (Chiaverini 1997, IEEE TRA 13(3)).
        Numerical filtering (Maciejewski and Klein 1988, J. Robotic Systems 5(6)) damps only
        the direction that loses rank: A^T (A A^T + lambda^2 u u^T)^-1, with u the left
        singular vector of the smallest singular value sigma_min. lambda rises smoothly from
        0 at sigma_floor to SECONDARY_DAMPING at sigma_min = 0. The other direction keeps
        only the DLS damping of J^+, so the platform follows its task there (decision 11:
        damping both directions by one scalar left dual scenario 2's platform y at 70.8 mm
        of error against 38.7 mm, integrating the required velocities exactly).
        """
        G = A @ A.T  # the Gram matrix; sigma_min^2 is its smaller eigenvalue
        (a, b), (_, c) = G.tolist()  # Python floats: the same double arithmetic, cheaper
        sigma2 = max(0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b), 0.0)
        ratio2 = sigma2 / self._sigma_floor2
        if ratio2 >= 1.0:  # far from the singularity (all of dual scenario 1)
            return dls(A, self.damping)
        lam2 = SECONDARY_DAMPING**2 * (1.0 - ratio2)
        # The eigenvector u of G for sigma2: (b, sigma2 - a) or (sigma2 - c, b), the longer.
        u0, u1 = (b, sigma2 - a) if abs(sigma2 - a) >= abs(sigma2 - c) else (sigma2 - c, b)
        norm2 = u0 * u0 + u1 * u1
        if norm2 == 0.0:  # G is a multiple of I: every direction is the smallest
            return dls(A, math.sqrt(self.damping**2 + lam2))
        # (G + d^2 I + lam2 u u^T)^-1 in closed form (2 x 2): a few us, where
        # np.linalg.inv with its temporaries took about 20.
        d2, w = self.damping**2, lam2 / norm2
        m00, m01, m11 = a + d2 + w * u0 * u0, b + w * u0 * u1, c + d2 + w * u1 * u1
        det = m00 * m11 - m01 * m01
        return A.T @ np.array([[m11 / det, -m01 / det], [-m01 / det, m00 / det]])

    def _null_space_motion(self, q: np.ndarray) -> np.ndarray | None:
        """The lowest-priority joint rates, before projection (decision 11): a pull towards
        the start posture (without it the redundant joints drift; the DLS solution is only
        locally minimal) and a push away from each joint limit, zero below LIMIT_MARGIN of
        the range and lambda_limit at the limit."""
        if self.lambda_posture <= 0.0 and self.lambda_limit <= 0.0:
            return None
        z = np.zeros(11)
        z[4:] = self.lambda_posture * (self.ref.q0 - q)
        if self.lambda_limit > 0.0:
            u = q * self._inv_limit  # q / q_limit
            # (|u| - margin).max() > 0 in Python floats: some |u| beyond the margin and none
            # NaN (numpy's max is NaN then, and pushes nothing); cheaper on 7 values
            au = np.abs(u).tolist()
            if max(au) > LIMIT_MARGIN and not math.isnan(sum(au)):
                depth = np.maximum(np.abs(u) - LIMIT_MARGIN, 0.0) / (1.0 - LIMIT_MARGIN)
                z[4:] -= self.lambda_limit * np.sign(u) * depth**2
        return z
