"""The baselines as controller objects with the VDC controllers' interface.

`BaselineArmController.step(ArmSensors, VelocityElement) -> ArmOutput` and
`BaselinePlatformController.step(PlatformSensors, F_r_Pp) -> PlatformOutput` are what
the arm and platform nodes call, so a baseline replaces the VDC law behind the same wire
contract (the plant, the admittance, the sensing and the limits are unchanged).

The platform object hosts the references (`vdc_core.task`, the same task level VDC
uses) and sends the arm its joint reference in the velocity element (q_r, dq_r, ddq_r):
the desired joints of eq. (87) in joint mode; in the task modes the integral of the
required rates v_r = J^+ (dx_d + Lambda e_x) (eq. 23, 35, Section V-D) and their
discrete derivative. The platform law acts on the pose (x, y, yaw) in the world and
drives the wheels through the inverted admittance M dw/dt + D w = tau:

    tau_wheels = M K a_body + D w_meas,  a_body = Rz^T a_world - wz S xi   (S: +90 deg)

so the pose is a double integrator with input a_world, the law's output. The baselines
do not use the arm's coupling wrench; the arm sends F = 0 on `vcp/Pp/force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from vdc_core.baselines.asmc import AsmcParams, AsmcState, asmc_step
from vdc_core.baselines.ctc import CtcParams, ctc_arm_torque, ctc_pd
from vdc_core.baselines.nnsmc import NnsmcParams, NnsmcState, nnsmc_step
from vdc_core.baselines.pid import PidParams, PidState, pid_step
from vdc_core.estimation import LinkSideEstimator, Odometry
from vdc_core.gains import PlatformGains
from vdc_core.mecanum import forward_matrix, inverse_matrix
from vdc_core.model import gen3_chain
from vdc_core.platform import planar_twist
from vdc_core.robot_params import CONTROL_DT, Q_PAPER0, ROBOT, RobotParams
from vdc_core.signals import (
    ArmMeasurement,
    ArmOutput,
    ArmSensors,
    PlatformMeasurement,
    PlatformOutput,
    PlatformSensors,
    VelocityElement,
)
from vdc_core.task import TaskLevel, make_reference


@dataclass(frozen=True)
class BaselineGains:
    """The tuning knobs of every baseline (docs/baselines.md, "Tuning").

    Attributes:
        w_arm: closed-loop bandwidth of the joint loops [rad/s]; w_mp: of the pose loops.
        zeta: damping ratio of the PD part.
        ki_ratio: integral corner as a fraction of the bandwidth (PID): Ki = Kp w ki_ratio.
        k_switch: switching gain bound (ASMC k_max, NNSMC eta) as a fraction of the joint's
            URDF effort (tau_effort).
        gamma_b: bias adaptation rate (ASMC) [N m / rad]; gamma_nn: RBF weight rate (NNSMC).
        lambda_q, lambda_x: task-level feedback of the references [1/s] (VDC's values).
        d_torque: the actuator interface's damping of the joints' spring mode [s]: every
            baseline's torque is sent as tau - d_torque d(tau_t)/dt, tau_t the joint torque
            sensor (docs/baselines.md, "The actuator interface").
    """

    w_arm: float = 12.0  # `wmm tune-baselines` (docs/baselines.md, "Tuning")
    w_mp: float = 8.0
    zeta: float = 1.0
    ki_ratio: float = 0.2
    k_switch: float = 0.05
    gamma_b: float = 20.0
    gamma_nn: float = 20.0
    lambda_q: float = PlatformGains.lambda_q
    lambda_x: float = PlatformGains.lambda_x
    d_torque: float = 1e-3
    extra: dict = field(default_factory=dict)


# Gains per controller: the result of the tuning scan of docs/baselines.md (experiments/baseline_tuning.py).
DEFAULT_GAINS: dict[str, BaselineGains] = {
    "pid": BaselineGains(),
    "asmc": BaselineGains(),
    "nnsmc": BaselineGains(),
    "ctc": BaselineGains(),
}


def nominal_inertia(robot: RobotParams = ROBOT) -> np.ndarray:
    """Diagonal of the nominal M(q0) + B at the paper's q0 [kg m^2], shape (7,)."""
    chain = gen3_chain(robot)
    M = pin.crba(chain.pin_model, chain.pin_model.createData(), np.array(Q_PAPER0, dtype=float))
    return np.diag(M) + chain.rotor_inertia


class _AxisLaw:
    """One baseline law on n axes with nominal inertia m (u = m * acceleration)."""

    def __init__(self, kind: str, g: BaselineGains, m: np.ndarray, w: float, u_max: np.ndarray,
                 z_dim: int, z_range: np.ndarray, z_centre: np.ndarray, rng_seed: int = 0) -> None:
        n = len(m)
        self.kind, self.m = kind, m
        if kind == "pid":
            kp = m * w**2
            self.params = PidParams(kp=kp, ki=kp * w * g.ki_ratio, kd=2 * g.zeta * m * w, i_limit=u_max,
                                    m_ff=np.zeros(n) if z_dim else m)
            self.state = PidState(np.zeros(n))
        elif kind == "asmc":
            # lam = w, K = m w: the linear part is the PID's PD (Kp = m w^2, Kd = 2 m w); the
            # boundary layer makes the switching term's slope inside it K / 2.
            k_max = u_max * g.k_switch
            self.params = AsmcParams(lam=w * np.ones(n), K=m * w, m=m, phi=k_max / (0.5 * m * w),
                                     gamma_k=k_max * 2.0, k_max=k_max, sigma_k=0.1, gamma_b=m * g.gamma_b,
                                     b_max=u_max)
            self.state = AsmcState(np.zeros(n), np.zeros(n))
        elif kind == "nnsmc":
            rng = np.random.default_rng(rng_seed)
            N = 24
            centres = z_centre + (rng.random((N, len(z_centre))) - 0.5) * 2 * z_range
            eta = u_max * g.k_switch
            self.params = NnsmcParams(lam=w * np.ones(n), K=m * w, m=m, eta=eta, phi_s=eta / (0.5 * m * w),
                                      centres=centres, width=z_range, gamma=g.gamma_nn * float(np.mean(m)),
                                      sigma=0.002, w_max=float(np.max(u_max)))
            self.state = NnsmcState(np.zeros((N + 1, n)))
        elif kind == "ctc":
            self.params = CtcParams(kp=w**2 * np.ones(n), kd=2 * g.zeta * w * np.ones(n))
            self.state = None
        else:
            raise ValueError(f"unknown baseline {kind!r}; valid: pid, asmc, nnsmc, ctc")

    def start(self, bias: np.ndarray) -> None:
        """Bumpless start: the static command (the holding torque) goes into the integral /
        bias / unit-neuron state."""
        if self.kind == "pid":
            self.state = PidState(np.clip(bias, -self.params.i_limit, self.params.i_limit))
        elif self.kind == "asmc":
            self.state = AsmcState(self.state.k_hat, np.clip(bias, -self.params.b_max, self.params.b_max))
        elif self.kind == "nnsmc":
            self.state.W[-1] = bias

    def estimates(self) -> dict[str, np.ndarray]:
        """The adapted quantities with their bounds (telemetry, plots)."""
        if self.kind == "asmc":
            p, s = self.params, self.state
            return {"k_hat": s.k_hat, "k_hat_upper": p.k_max, "b_hat": s.b_hat, "b_hat_upper": p.b_max}
        if self.kind == "nnsmc":
            W = self.state.W
            return {"w_norm": np.linalg.norm(W, axis=0), "w_bound": np.full(W.shape[1], self.params.w_max),
                    "w_max_abs": np.abs(W).max(axis=0)}
        if self.kind == "pid":
            return {"i_term": self.state.i_term, "i_limit": self.params.i_limit}
        return {}

    def step(self, e, de, ddr, z, dt, learn: bool = True) -> np.ndarray:
        """The command; learn=False keeps the integral / adapted state as it is (while the
        plant's safe stop holds the robot, the law's command is not applied)."""
        if self.kind == "pid":
            state, u = pid_step(self.params, self.state, e, de, ddr, dt)
        elif self.kind == "asmc":
            state, u = asmc_step(self.params, self.state, e, de, ddr, dt)
        elif self.kind == "nnsmc":
            state, u = nnsmc_step(self.params, self.state, e, de, ddr, z, dt)
        else:
            return self.m * ctc_pd(self.params, e, de, ddr)
        if learn:
            self.state = state
        return u


class BaselineArmController:
    """A baseline on the arm joints: link-side error against the reference in the
    velocity element; motor torques saturated at the Gen3 limits."""

    def __init__(self, kind: str, gains: BaselineGains | None = None, robot: RobotParams = ROBOT,
                 dt: float = CONTROL_DT) -> None:
        self.kind, self.dt = kind, dt
        self.gains = gains or DEFAULT_GAINS[kind]
        self.chain = gen3_chain(robot)
        self.data = self.chain.pin_model.createData()
        self.tau_limit = np.asarray(self.chain.tau_limit, dtype=float)
        m = nominal_inertia(robot)
        q0 = np.array(Q_PAPER0, dtype=float)
        z_range = np.concatenate([np.full(7, 0.6), np.full(7, 0.3)])
        # The law's own bounds (integral, bias, switching gain) scale with the URDF effort, as
        # they were tuned (docs/baselines.md); only the command's clip is the actuator's bound.
        effort = np.array([j.tau_effort for j in robot.arm_joints], dtype=float)
        self.law = _AxisLaw(kind, self.gains, m, self.gains.w_arm, effort, 14, z_range,
                            np.concatenate([q0, np.zeros(7)]))
        self.started = False
        self.last_tau = np.zeros(7)
        self.held = False  # the plant's safe stop holds the arm: the law's state does not move
        self.k_f = np.asarray(self.chain.k_f, dtype=float)
        self.prev_tau_t: np.ndarray | None = None
        self.link = LinkSideEstimator(dt)  # the robot reports the motor side: q estimated with the table's k_f

    def get_gains(self) -> dict:
        return {k: v for k, v in self.gains.__dict__.items() if k != "extra"}

    def set_gains(self, overrides: dict) -> dict:
        raise ValueError(f"baseline {self.kind!r}: gains are fixed for a run (docs/baselines.md)")

    def hold(self, t_latch: float | None = None) -> None:
        """The safe stop latched: the hold law drives the arm, so the integral / adapted state
        would wind up on it; it stays as it is until `release` (the reference, from the
        platform, is held there)."""
        del t_latch
        self.held = True

    def release(self) -> None:
        self.held = False

    def step(self, meas: ArmMeasurement | ArmSensors, vel: VelocityElement, telemetry: bool = True,
             ticks: int = 1) -> ArmOutput:
        """One tick; ticks: ticks since the previous step (services.nodes.arm), over which the
        rate of q_hat is taken."""
        if isinstance(meas, ArmSensors):  # q_hat = theta - tau_t / k_f and its rate since the last step, as VDC's
            q, dq = self.link.step(meas.theta, meas.tau_t, self.k_f, ticks)
        else:
            q, dq = np.asarray(meas.q, dtype=float), np.asarray(meas.dq, dtype=float)
        if not self.started:  # the holding torque: the torque sensors at rest (or the nominal gravity)
            tau_t = getattr(meas, "tau_t", None)
            bias = np.asarray(tau_t, dtype=float) if tau_t is not None else pin.computeGeneralizedGravity(
                self.chain.pin_model, self.data, q)
            if self.kind != "ctc":
                self.law.start(bias)
            self.started = True
        e, de = vel.q_r - q, vel.dq_r - dq
        if self.kind == "ctc":
            tau = ctc_arm_torque(self.chain.pin_model, self.data, self.chain.rotor_inertia, self.law.params, q, dq,
                                 e, de, vel.ddq_r)
        else:
            tau = self.law.step(e, de, vel.ddq_r, np.concatenate([q, vel.dq_r]), self.dt, learn=not self.held)
        damping = self.gains.d_torque * self._spring_torque_rate(meas)
        tau = np.clip(tau - damping, -self.tau_limit, self.tau_limit)
        self.last_tau = tau
        tel = {}
        if telemetry:
            tel = {"tau": tau, "e_q_r": e, "saturated": (np.abs(tau) >= self.tau_limit).astype(float),
                   "tau_spring_damping": damping}
            tel.update({f"est_{k}": np.asarray(v, dtype=float) for k, v in self.law.estimates().items()})
        return ArmOutput(tau=tau, F_r_Pp=np.zeros(6), telemetry=tel)

    def _spring_torque_rate(self, meas: ArmMeasurement | ArmSensors) -> np.ndarray:
        """d(tau_t)/dt of the spring torque, the one-tick difference of the torque sensors
        (of k_f (phi - q) when the measurement gives phi instead); zero on the first tick and
        for a joint whose reading is not finite (its last finite reading is kept)."""
        tau_t = getattr(meas, "tau_t", None)
        now = (np.asarray(tau_t, dtype=float) if tau_t is not None
               else self.k_f * (np.asarray(meas.phi, dtype=float) - np.asarray(meas.q, dtype=float)))
        if self.prev_tau_t is None:
            self.prev_tau_t = np.where(np.isfinite(now), now, 0.0)
        now = np.where(np.isfinite(now), now, self.prev_tau_t)  # a bad reading: no change
        rate = (now - self.prev_tau_t) / self.dt
        self.prev_tau_t = now
        return rate


class BaselinePlatformController:
    """The task level (references, J^+) and a baseline law on the platform pose."""

    def __init__(self, kind: str, trajectory: str = "joint", trajectory_params=None, gains: BaselineGains | None = None,
                 robot: RobotParams = ROBOT, dt: float = CONTROL_DT, q0=None, pose0=None) -> None:
        self.kind, self.dt, self.robot = kind, dt, robot
        self.gains = gains or DEFAULT_GAINS[kind]
        self.reference = make_reference(trajectory, trajectory_params, q0=q0, pose0=pose0)
        self.task = TaskLevel(self.reference, self.gains.lambda_q, self.gains.lambda_x)
        self._joint_mode = self.reference.desired(0.0).mode == "joint"  # fixed for a run
        self.F, self.K = forward_matrix(robot.platform), inverse_matrix(robot.platform)
        self.M, self.D = robot.admittance.inertia, robot.admittance.damping
        self.odometry = Odometry(self.reference.pose0, dt, robot)
        pf_u_max = np.array([2.0, 2.0, 4.0])  # world acceleration bound [m/s^2, rad/s^2]
        self.law = _AxisLaw(kind, self.gains, np.ones(3), self.gains.w_mp, pf_u_max, 0,
                            np.array([0.3, 0.3, 0.3]), np.zeros(3))
        self.U_Pc_Pp = pin.SE3(np.eye(3), np.array(robot.platform.arm_mount)).dualAction.copy()
        self._prev: tuple[np.ndarray, np.ndarray] | None = None  # task modes: (dpose_r, dq_r) of the last tick
        self._r: tuple[np.ndarray, np.ndarray] | None = None  # task modes: integrated (pose_r, q_r)
        self._angle_prev: np.ndarray | None = None

    def get_gains(self) -> dict:
        return {k: v for k, v in self.gains.__dict__.items() if k != "extra"}

    def set_gains(self, overrides: dict) -> dict:
        raise ValueError(f"baseline {self.kind!r}: gains are fixed for a run (docs/baselines.md)")

    @property
    def held(self) -> bool:
        return self.task.clock.held

    def hold(self, t_latch: float | None = None) -> None:
        """The safe stop latched at sim time t_latch: the references stop there (the task
        level's clock, as VDC's) and the law's state does not move until `release`."""
        self.task.clock.hold(t_latch)

    def release(self) -> None:
        """Reset: the references resume from where they stopped, from rest."""
        self.task.clock.release()

    def estimate(self, meas: PlatformSensors) -> PlatformMeasurement:
        """Pose and twist by odometry plus localisation (the same estimator as VDC's)."""
        fix = meas.pose if meas.pose_stamp >= 0.0 else None
        wa = np.asarray(meas.wheel_angle, dtype=float)
        rate = np.zeros(4) if self._angle_prev is None else (wa - self._angle_prev) / self.dt
        self._angle_prev = wa.copy()
        pose, twist = self.odometry.step(meas.t, wa, fix, meas.pose_stamp)
        return PlatformMeasurement(t=meas.t, pose=pose, twist=twist, wheel_angle=wa, wheel_rate=rate, q=meas.q,
                                   dq=meas.dq)

    def references(self, meas: PlatformMeasurement):
        """(pose_r, dpose_r, ddpose_r) world (3,) and (q_r, dq_r, ddq_r) (7,) at this tick."""
        if self._joint_mode:
            d = self.task.desired(meas.t)  # held with the robot (vdc_core.reference_clock)
            return (d.q_p, d.dq_p, d.ddq_p), (d.q, d.dq, d.ddq)
        xi_r, dq_r, _, _ = self.task.required(meas.t, meas.pose, meas.q)  # evaluates the reference once
        c, s = math.cos(meas.pose[2]), math.sin(meas.pose[2])
        dpose_r = np.array([c * xi_r[0] - s * xi_r[1], s * xi_r[0] + c * xi_r[1], xi_r[2]])
        if self._r is None:
            self._r = (np.asarray(meas.pose, dtype=float).copy(), np.asarray(meas.q, dtype=float).copy())
            self._prev = (dpose_r, dq_r)
        pose_r, q_r = self._r
        if self.held:  # anti-windup: the robot cannot follow, so the integrals stand still
            self._prev = (dpose_r, dq_r)  # (the feedback's value: no derivative step at release)
            z3, z7 = np.zeros(3), np.zeros(len(dq_r))
            return (pose_r, z3, z3), (q_r, z7, z7)
        ddpose_r = (dpose_r - self._prev[0]) / self.dt
        ddq_r = (dq_r - self._prev[1]) / self.dt
        self._prev = (dpose_r, dq_r)
        self._r = (pose_r + dpose_r * self.dt, q_r + dq_r * self.dt)
        return (pose_r, dpose_r, ddpose_r), (q_r, dq_r, ddq_r)

    def initial_velocity_element(self, meas: PlatformMeasurement | PlatformSensors) -> VelocityElement:
        V = self.U_Pc_Pp.T @ planar_twist(getattr(meas, "twist", np.zeros(3)))
        z = np.zeros(len(meas.q))
        d = self.reference.desired(0.0)
        q_r = d.q if d.mode == "joint" else np.asarray(meas.q, dtype=float)
        return VelocityElement(V=V, V_r=V.copy(), dV_r=np.zeros(6), q_r=np.array(q_r, dtype=float), dq_r=z,
                               ddq_r=z.copy())

    def step(self, meas: PlatformMeasurement | PlatformSensors, F_r_Pp: np.ndarray, F_Pp_measured=None,
             telemetry: bool = True) -> PlatformOutput:
        del F_r_Pp, F_Pp_measured  # the baselines are decentralised: no coupling wrench
        if isinstance(meas, PlatformSensors):
            meas = self.estimate(meas)
        (pose_r, dpose_r, ddpose_r), (q_r, dq_r, ddq_r) = self.references(meas)
        yaw = meas.pose[2]
        c, s = math.cos(yaw), math.sin(yaw)
        xi = np.asarray(meas.twist, dtype=float)
        dpose = np.array([c * xi[0] - s * xi[1], s * xi[0] + c * xi[1], xi[2]])
        e = np.asarray(pose_r, dtype=float) - meas.pose
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        de = dpose_r - dpose
        a_w = self.law.step(e, de, ddpose_r, dpose, self.dt, learn=not self.held)
        a_b = np.array([c * a_w[0] + s * a_w[1], -s * a_w[0] + c * a_w[1], a_w[2]])
        a_b[:2] -= xi[2] * np.array([-xi[1], xi[0]])  # d/dt of Rz^T: the body axes turn with wz
        tau = self.M * (self.K @ a_b) + self.D * meas.wheel_rate
        xi_r = np.array([c * dpose_r[0] + s * dpose_r[1], -s * dpose_r[0] + c * dpose_r[1], dpose_r[2]])
        U = self.U_Pc_Pp
        vel = VelocityElement(V=U.T @ planar_twist(xi), V_r=U.T @ planar_twist(xi_r), dV_r=np.zeros(6),
                              q_r=np.array(q_r, dtype=float), dq_r=np.array(dq_r, dtype=float),
                              ddq_r=np.array(ddq_r, dtype=float))
        tel = {}
        if telemetry:
            tel = {"tau_wheels": tau, "e_pose_r": e}
            tel.update({f"est_{k}": np.asarray(v, dtype=float) for k, v in self.law.estimates().items()})
        return PlatformOutput(velocity=vel, tau_wheels=tau, telemetry=tel)
