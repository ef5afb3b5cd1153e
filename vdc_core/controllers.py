"""Stateful controllers: the objects the nodes run (one tick per `step`).

Each wraps a pure step function (arm_step, platform_step, admittance_step) with its
parameters and state, applies gain edits between ticks, and returns the node outputs of
`vdc_core.signals` with a telemetry dict (named float64 arrays). Deterministic: the
same inputs give bit-identical outputs.

The controllers take what the robot's sensors give (`ArmSensors`, `PlatformSensors`) and
estimate the rest (`vdc_core.estimation`): the arm its motor side from the torque
sensors and its own k_f_hat, the platform its pose and twist by wheel odometry (plus a
localisation fix when there is one). A full `ArmMeasurement` / `PlatformMeasurement` is
used as given (the pinocchio reference plant of the oracle tests and `wmm demo`).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from vdc_core.admittance import AdmittanceConfig, admittance_step
from vdc_core.arm import ArmParams, ArmResult, arm_step, initial_arm_state, make_arm_params
from vdc_core.estimation import LinkSideEstimator, Odometry, motor_side
from vdc_core.filters import filtered_derivative
from vdc_core.gains import ArmGains, PlatformGains, apply_overrides, gains_to_dict
from vdc_core.mecanum import inverse_matrix
from vdc_core.model import ChainModel, gen3_chain
from vdc_core.observers import MotorRateObserver, RateTracker
from vdc_core.platform import (
    PlatformInputs,
    PlatformResult,
    initial_platform_state,
    make_platform_params,
    planar_twist,
    platform_step,
)
from vdc_core.robot_params import CONTROL_DT, ROBOT, RobotParams
from vdc_core.signals import (
    ArmMeasurement,
    ArmOutput,
    ArmSensors,
    PlatformMeasurement,
    PlatformOutput,
    PlatformSensors,
    VelocityElement,
)
from vdc_core.stability import StabilityTelemetry, stability_telemetry
from vdc_core.task import DualParams, EeParams, TaskLevel, make_reference


class ArmController:
    """The VDC arm controller node object (EE, links, flexible joints)."""

    def __init__(self, gains_overrides: dict | None = None, robot: RobotParams = ROBOT, dt: float = CONTROL_DT,
                 chain: ChainModel | None = None):
        self.chain = chain or gen3_chain(robot)
        self._gains = apply_overrides(ArmGains.for_dof(self.chain.n), gains_overrides)
        self.params = make_arm_params(self.chain, self._gains, dt)
        self.state = initial_arm_state(self.params)
        self.data = self.chain.pin_model.createData()
        self.link = LinkSideEstimator(dt)  # q_hat with the table's stiffness, as the platform's (RobotState.q_est)
        self.k_f_table = np.asarray(self.chain.k_f, dtype=float)
        # The law's rates (vdc_core.observers, docs/decisions.md 35-36): not the 1 ms differences.
        self.motor_rate = MotorRateObserver(self.chain.n, dt, self._gains.omega_motor)
        self.link_rate = RateTracker(self.chain.n, dt, self._gains.omega_link)
        self.last: ArmResult | None = None
        self.vs = StabilityTelemetry("arm")  # stability telemetry (vdc_core.stability)
        self._vs_prev: tuple | None = None
        self._ticks = 0
        self._frozen: ArmParams | None = None  # while the plant's safe stop holds the arm: no adaptation

    @property
    def held(self) -> bool:
        return self._frozen is not None

    def get_gains(self) -> dict:
        return gains_to_dict(self._gains)

    def set_gains(self, overrides: dict) -> dict:
        """Validate and apply gain edits (takes effect at the next tick); returns the active set."""
        self._gains = apply_overrides(self._gains, overrides)
        self.params = make_arm_params(self.chain, self._gains, self.params.dt)
        self.motor_rate.retune(self._gains.omega_motor)  # the observers' states carry over
        self.link_rate.retune(self._gains.omega_link)
        if self.held:
            self.hold()
        return self.get_gains()

    def hold(self, t_latch: float | None = None) -> None:
        """The plant's safe stop holds the arm: the torque applied is the hold law's, not this
        law's, so the estimates stop learning until `release` (they would learn the hold)."""
        del t_latch
        self._frozen = replace(self.params, rho=np.zeros_like(self.params.rho))

    def release(self) -> None:
        self._frozen = None

    def step(self, meas: ArmMeasurement | ArmSensors, vel: VelocityElement, telemetry: bool = True,
             ticks: int = 1) -> ArmOutput:
        """One tick. telemetry=False skips building the telemetry dict (decimated streams).
        ticks: ticks since the previous step, more than 1 when states were lost or passed
        over; the rate observers predict through them (vdc_core.observers), the law's
        filtered derivatives step through them (vdc_core.arm), and dq_frame is the rate
        over them."""
        t0 = time.perf_counter()
        tau_t = getattr(meas, "tau_t", None)
        if isinstance(meas, ArmSensors):  # estimate the link side, then the motor side (vdc_core.estimation)
            tau_t_prev = self.link.tau_prev  # last tick's, kept by the estimator (None at the first)
            q, dq_frame = self.link.step(meas.theta, meas.tau_t, self.k_f_table, ticks)
            if tau_t_prev is None:
                tau_t_prev = self.link.tau_prev  # this tick's: the observer starts from it
            tau_prev = tau_t_prev if self.last is None else self.last.tau
            th_phi = self.state.theta[self.params.slices["phi"]].reshape(-1, 3)
            phi = motor_side(q, self.link.tau_prev, self.state.theta[self.params.slices["kf"]])  # rate: below
            dphi = self.motor_rate.step(phi, dq_frame, tau_prev, tau_t_prev, th_phi[:, 0], th_phi[:, 1], th_phi[:, 2],
                                        ticks)
            dq = self.link_rate.step(q, dq_frame, ticks)
            meas = ArmMeasurement(q=q, dq=dq, phi=phi, dphi=dphi, dq_frame=dq_frame)
        theta_in = self.state.theta
        params = self._frozen if self._frozen is not None else self.params
        self.state, res = arm_step(params, self.state, meas, vel, self.data, ticks=ticks)
        self.last = res
        prev, self._vs_prev = self._vs_prev, (res, meas, vel, theta_in, tau_t)  # references, no copies
        self._ticks += 1
        if not telemetry:
            return ArmOutput(tau=res.tau, F_r_Pp=res.F_r_Pp)
        dt_us = (time.perf_counter() - t0) * 1e6
        p = self.params
        tel = {
            "vpf_Pp": np.atleast_1d(res.vpf["Pp"]), "vpf_B": res.vpf["B"], "vpf_T": res.vpf["T"],
            "vpf_TEE": np.atleast_1d(res.vpf["TEE"]),
            "theta_hat": res.theta, "theta_lower": p.lower, "theta_upper": p.upper,
            "e_dq": vel.dq_r - meas.dq, "e_dphi": res.dphi_r - meas.dphi,
            "e_V_norm": np.linalg.norm(res.e, axis=1), "tau": res.tau, "tau_t_d": res.tau_t_d,
            "f_e_hat": res.f_e_hat, "step_us": np.array([dt_us]),
        }
        tel.update(stability_telemetry(self.vs, p, prev, self._vs_prev, self._ticks - 1))
        return ArmOutput(tau=res.tau, F_r_Pp=res.F_r_Pp, telemetry=tel)


# The first state must be where the reference starts, within the bridge check's bound for
# the initial state (docs/bridge.md): a reference that starts elsewhere would pull the robot
# there at lambda_q x the gap (a 0.3 rad gap on joint 4 drove it at 1.4 rad/s).
START_TOLERANCE = 0.05  # [rad] per arm joint and platform yaw; [m] platform (x, y) and EE position
# The task level's Jacobians are evaluated at q_r plus the tracking error q - q_r low-passed
# at this cut-off (PlatformController.kinematic_posture, decision 46) [Hz].
KINEMATIC_CUTOFF_HZ = 5.0


class PlatformController:
    """The chain root: task level (references, J^+, task priority) and the VDC platform.

    At its first step the reference is checked against the robot: `hold` holds where the
    robot is (its first measured posture and pose); any other reference starts only when the
    robot is within START_TOLERANCE of where the reference is at that time, else it is
    refused: the controller holds where the robot is, and `start_refused` says why."""

    def __init__(self, trajectory: str = "joint", trajectory_params: dict | None = None,
                 gains_overrides: dict | None = None, robot: RobotParams = ROBOT, dt: float = CONTROL_DT,
                 q0=None, pose0=None):
        self.robot, self.dt = robot, dt
        self._gains = apply_overrides(PlatformGains(), gains_overrides)
        self.params = make_platform_params(robot, self._gains, dt)
        self.state = initial_platform_state(self.params)
        self.reference = make_reference(trajectory, trajectory_params, q0=q0, pose0=pose0)
        self.task = TaskLevel(self.reference, self._gains.lambda_q, self._gains.lambda_x, self._gains.damping,
                              self._gains.lambda_posture, self._gains.lambda_limit, robot)
        self.K = inverse_matrix(robot.platform)
        self.diff = filtered_derivative(self._gains.lp_cutoff_hz, dt, 4, 1)
        self._x_diff: np.ndarray | None = None
        self.q_r: np.ndarray | None = None
        self._e_kin: np.ndarray | None = None  # q - q_r low-passed (kinematic_posture)
        self._kin_alpha = 1.0 - math.exp(-2.0 * math.pi * KINEMATIC_CUTOFF_HZ * dt)
        self.odometry = Odometry(self.reference.pose0, dt, robot)
        self.last: PlatformResult | None = None
        self.vs = StabilityTelemetry("platform")  # stability telemetry (vdc_core.stability)
        self._vs_prev: tuple | None = None
        self._ticks = 0
        self.start_refused: str | None = None  # why the reference was refused at the first step

    @property
    def held(self) -> bool:
        return self.task.clock.held

    def hold(self, t_latch: float | None = None) -> None:
        """The plant's safe stop latched at sim time t_latch (None: now): the reference stops
        there and the estimates stop learning (vdc_core.reference_clock)."""
        self.task.clock.hold(t_latch)

    def release(self) -> None:
        """The stop was reset: the reference resumes from where it stopped, from rest."""
        self.task.clock.release()

    def get_gains(self) -> dict:
        return gains_to_dict(self._gains)

    def set_gains(self, overrides: dict) -> dict:
        old_cutoff = self._gains.lp_cutoff_hz
        self._gains = apply_overrides(self._gains, overrides)
        self.params = make_platform_params(self.robot, self._gains, self.dt)
        if self._gains.lp_cutoff_hz != old_cutoff:  # same order: the filter state carries over
            self.diff = filtered_derivative(self._gains.lp_cutoff_hz, self.dt, 4, 1)
        g = self._gains
        self.task.lambda_q, self.task.lambda_x, self.task.damping = g.lambda_q, g.lambda_x, g.damping
        self.task.lambda_posture, self.task.lambda_limit = g.lambda_posture, g.lambda_limit
        return self.get_gains()

    def _required(self, meas: PlatformMeasurement):
        """Required body twist, arm rates and their time derivatives (docs/design.md §1.3).

        Feedforward parts have analytic derivatives. The feedback part fb (e.g.
        lambda (q_d - q)) is differentiated exactly in discrete time: (fb_k - fb_k-1) / dt,
        which is lambda (dq_d - dq) with the robot's own differenced dq. So the reported
        accelerations are the time derivatives of the required velocities the law uses
        (docs/decisions.md 9); no filter delays them.
        """
        xi_r, dq_r, d, x_ee = self.task.required(meas.t, meas.pose, meas.q, self.kinematic_posture(meas.q))
        if self._x_diff is None and self._start_from_the_robot(meas, d, x_ee):  # the first step
            xi_r, dq_r, d, x_ee = self.task.required(meas.t, meas.pose, meas.q)
        if d.mode == "joint":
            c, s = math.cos(meas.pose[2]), math.sin(meas.pose[2])
            RzT = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            wz = meas.twist[2]
            dRzT = wz * np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])
            xi_ff, a_xi_ff = RzT @ d.dq_p, RzT @ d.ddq_p + dRzT @ d.dq_p
            dq_ff, a_q_ff = d.dq, d.ddq
        else:
            xi_ff, a_xi_ff, dq_ff, a_q_ff = np.zeros(3), np.zeros(3), np.zeros(7), np.zeros(7)
        fb = np.concatenate([xi_r - xi_ff, dq_r - dq_ff])
        if self._x_diff is None:  # at rest: the feedback's derivative starts at 0
            self._x_diff = fb
            self.q_r = np.asarray(meas.q, dtype=float).copy()
        dfb = (fb - self._x_diff) / self.dt
        self._x_diff = fb
        return xi_r, a_xi_ff + dfb[:3], dq_r, a_q_ff + dfb[3:], d, x_ee

    def kinematic_posture(self, q: np.ndarray) -> np.ndarray | None:
        """Where the task level evaluates its Jacobians (task modes; None: at the measured q).

        q_kin = q_r + LP(q - q_r): the required posture, smooth, plus the tracking error
        through a first-order low-pass at KINEMATIC_CUTOFF_HZ, so q_kin follows q at low
        frequency without q's sensor noise. Near a singularity J^+ moves as 1/sigma^2 with
        its posture: evaluated at q, the noise of q_hat reached dq_r and, differenced,
        ddq_r and the torque (dual scenario 2, arm stretched, sigma_min 0.037: joint 6's
        command 5.6 % of its rating above 50 Hz; decision 46). None before q_r exists
        (the first step) and in joint mode, which has no Jacobian."""
        if self.q_r is None or not isinstance(self.reference.params, (EeParams, DualParams)):
            self._e_kin = None
            return None
        e = q - self.q_r
        self._e_kin = e if self._e_kin is None else self._e_kin + self._kin_alpha * (e - self._e_kin)
        return self.q_r + self._e_kin

    def _start_from_the_robot(self, meas: PlatformMeasurement, d, x_ee) -> bool:
        """The first step: `hold` takes the robot's posture and pose as its own; another
        reference that starts more than START_TOLERANCE from the robot is replaced by a hold
        there (`start_refused`). True when the reference changed."""
        if self.reference.name != "hold":
            gap = start_gap(d, meas.pose, meas.q, x_ee)
            if gap is None:
                return False
            self.start_refused = (f"trajectory {self.reference.name!r} refused at t = {meas.t:.3f} s: {gap} "
                                  f"(more than {START_TOLERANCE} apart); holding where the robot is. Start the "
                                  "robot where the reference starts, or run with the --scenario of its start")
        self.reference = make_reference("hold", q0=np.array(meas.q, dtype=float),
                                        pose0=np.array(meas.pose, dtype=float), wmm=self.task.wmm)
        self.task.rebase(self.reference)
        return True

    def estimate(self, meas: PlatformSensors) -> PlatformMeasurement:
        """Pose and twist by odometry (and localisation): the measurement the law needs."""
        fix = meas.pose if meas.pose_stamp >= 0.0 else None
        rate_prev = self.odometry._angle_prev
        pose, twist = self.odometry.step(meas.t, meas.wheel_angle, fix, meas.pose_stamp)
        wa = np.asarray(meas.wheel_angle, dtype=float)
        rate = np.zeros(4) if rate_prev is None else (wa - rate_prev) / self.dt
        return PlatformMeasurement(t=meas.t, pose=pose, twist=twist, wheel_angle=wa, wheel_rate=rate,
                                   q=meas.q, dq=meas.dq)

    def initial_velocity_element(self, meas: PlatformMeasurement | PlatformSensors) -> VelocityElement:
        """The velocity element at rest at the measured state (used before tick 0's answer)."""
        U = self.params.U_Pc_Pp
        V = U.T @ planar_twist(getattr(meas, "twist", np.zeros(3)))
        z = np.zeros(len(meas.q))
        return VelocityElement(V=V, V_r=V.copy(), dV_r=np.zeros(6), q_r=np.asarray(meas.q, float).copy(),
                               dq_r=z, ddq_r=z.copy())

    def step(self, meas: PlatformMeasurement | PlatformSensors, F_r_Pp: np.ndarray,
             F_Pp_measured: np.ndarray | None = None, telemetry: bool = True) -> PlatformOutput:
        """One tick. telemetry=False skips building the telemetry dict (decimated streams)."""
        t0 = time.perf_counter()
        if isinstance(meas, PlatformSensors):
            meas = self.estimate(meas)
        xi_r, dxi_r, dq_r, ddq_r, d, x_ee = self._required(meas)  # (applies a pending hold / release)
        # q_r, the integral of dq_r (phi_r - q_r of eq. (38) needs it), takes this tick's
        # dq_r first, so that it differences to dq_r exactly as phi_r does to dphi_r
        # (decision 48). Held, the robot cannot follow dq_r's feedback part: q_r stands
        # still (it drifted 12 mrad in a 1 s hold; only phi_r and q_kin read it).
        if not self.held:
            self.q_r = self.q_r + dq_r * self.dt  # rebound, never mutated: q_r below is this tick's
        q_r = self.q_r
        inp = PlatformInputs(twist=meas.twist, wheel_angle=meas.wheel_angle, wheel_rate=meas.wheel_rate,
                             xi_r=xi_r, dxi_r=dxi_r, omega_r=self.K @ xi_r, domega_r=self.K @ dxi_r,
                             F_r_Pp=F_r_Pp, F_Pp_measured=F_Pp_measured)
        theta_in = self.state.theta
        self.state, res = platform_step(self.params, self.state, inp, adapt=not self.held)
        self.last = res
        prev, self._vs_prev = self._vs_prev, (res, inp, theta_in)  # references, no copies
        self._ticks += 1
        U = self.params.U_Pc_Pp
        vel = VelocityElement(V=U.T @ res.V_Pc, V_r=U.T @ res.V_r_Pc, dV_r=U.T @ res.dV_r_Pc,
                              q_r=q_r, dq_r=dq_r, ddq_r=ddq_r)
        if not telemetry:
            return PlatformOutput(velocity=vel, tau_wheels=res.tau)
        dt_us = (time.perf_counter() - t0) * 1e6
        tel = {"vpf_Pc": res.vpf["Pc"], "theta_hat": res.theta, "theta_lower": self.params.lower,
               "theta_upper": self.params.upper, "tau_wheels": res.tau, "step_us": np.array([dt_us])}
        if "Pp" in res.vpf:
            tel["vpf_Pp"] = res.vpf["Pp"]
        # The errors as the law sees them (its estimates), and the desired values they are
        # taken from, so a scorer with the exact state (sim/truth) gets the true errors.
        if d.mode == "joint":
            tel["e_q"], tel["q_d"] = d.q - meas.q, d.q
            tel["e_pose"], tel["pose_d"] = d.q_p - meas.pose, d.q_p
        else:
            tel["e_ee"], tel["x_ee_d"] = d.x_ee - x_ee, d.x_ee
            if d.mode == "dual":  # the platform has an (x, y) reference only in dual tracking
                tel["e_pose"], tel["pose_d"] = d.q_p - meas.pose, d.q_p
        tel.update(stability_telemetry(self.vs, self.params, prev, self._vs_prev, self._ticks - 1))
        return PlatformOutput(velocity=vel, tau_wheels=res.tau, telemetry=tel)


def start_gap(d, pose: np.ndarray, q: np.ndarray, x_ee: np.ndarray | None) -> str | None:
    """Where the robot is further than START_TOLERANCE from the desired motion `d`, in words
    (None: within it): the arm joints and the platform pose in joint mode, the EE position in
    the task modes (and the platform's (x, y) in dual tracking)."""
    tol = START_TOLERANCE
    if d.mode == "joint":
        e = np.abs(np.asarray(d.q) - q)
        j = int(np.argmax(e))
        if e[j] > tol:
            return f"arm joint {j + 1} at {q[j]:.3f} rad, the reference at {d.q[j]:.3f} rad"
        yaw = (d.q_p[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
        if abs(yaw) > tol:
            return f"platform yaw at {pose[2]:.3f} rad, the reference at {d.q_p[2]:.3f} rad"
    elif x_ee is not None and float(np.linalg.norm(np.asarray(d.x_ee) - x_ee)) > tol:
        return (f"the EE at {np.round(x_ee, 3).tolist()} m, the reference at {np.round(d.x_ee, 3).tolist()} m "
                f"({np.linalg.norm(np.asarray(d.x_ee) - x_ee):.3f} m)")
    if d.mode in ("joint", "dual"):
        dxy = math.hypot(d.q_p[0] - pose[0], d.q_p[1] - pose[1])
        if dxy > tol:
            return (f"platform at ({pose[0]:.3f}, {pose[1]:.3f}) m, the reference at ({d.q_p[0]:.3f}, "
                    f"{d.q_p[1]:.3f}) m")
    return None


class WheelAdmittance:
    """The admittance wheel interface node object (Section V-A)."""

    def __init__(self, cfg: AdmittanceConfig | None = None, n_wheels: int = 4):
        self.cfg = cfg or AdmittanceConfig()
        self.v = np.zeros(n_wheels)
        self.held = False  # the plant's safe stop holds the wheels (hold / release)

    def get_gains(self) -> dict:
        return {"inertia": self.cfg.params.inertia, "damping": self.cfg.params.damping, "v_limit": self.cfg.v_limit}

    def set_gains(self, overrides: dict) -> dict:
        bounds = {"inertia": (1e-3, 100.0), "damping": (0.0, 1000.0), "v_limit": (0.0, 50.0)}
        new = self.get_gains()
        for k, v in overrides.items():
            if k not in bounds:
                raise ValueError(f"unknown gain {k!r}; valid gains: {', '.join(bounds)}")
            v = float(v)
            lo, hi = bounds[k]
            if not math.isfinite(v) or v < lo or v > hi:
                raise ValueError(f"gain {k!r} = {v} outside [{lo}, {hi}]")
            new[k] = v
        p = replace(self.cfg.params, inertia=new["inertia"], damping=new["damping"])
        self.cfg = replace(self.cfg, params=p, v_limit=new["v_limit"])
        return self.get_gains()

    def hold(self, t_latch: float | None = None) -> None:
        """The plant holds the wheels at rest: so does the admittance until `release`, and its
        command says so (a wound-up velocity would be a step in the command at the release)."""
        del t_latch
        self.held = True
        self.v = np.zeros_like(self.v)

    def release(self) -> None:
        self.held = False
        self.v = np.zeros_like(self.v)  # the held wheels are at rest: the admittance starts from rest

    def step(self, tau_wheels: np.ndarray) -> np.ndarray:
        if not self.held:
            self.v = admittance_step(self.cfg, self.v, np.asarray(tau_wheels, dtype=float))
        return self.v.copy()
