"""The transport-free MuJoCo plant: one `step` = one 1 ms control tick = 4 substeps.

    plant = Plant(wheels="ideal", noise=False)
    state = plant.reset(load_scenario(scenarios.resolve("default")))
    state = plant.step(PlantCommand(tau_arm=state.tau_t, wheel_velocity=np.zeros(4)))

Frames: world z up; Pc = platform centre at axle height (the free-joint body frame);
P_p = arm base. Wheel order fl, fr, bl, br. Spatial vectors [v; w], wrenches [f; m].
`step` and `reset` return what the sensors give, `vdc_core.signals.RobotState` (declared
once; the noise model and the wire message derive their layouts from it); `plant.truth`
is the exact state of the same tick (`TrueState`), for scoring only.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from plant_sim.mjcf import Wheels, build_model, mat_to_quat
from plant_sim.noise import MOTOR_TORQUE_CONSTANT, NoiseConfig
from plant_sim.physics import Physics, spring_deflection
from plant_sim.scenario import Scenario, ee_wrench
from vdc_core.jit import JIT, readonly  # compiled once, cached on disk
from vdc_core.robot_params import CONTROL_DT, PLANT_DT, PLATFORM, WHEEL_RATE_LIMIT
from vdc_core.signals import ROBOT_STATE_ARRAYS, TRUE_STATE_ARRAYS, PlantCommand, RobotState, TrueState

SUBSTEPS = round(CONTROL_DT / PLANT_DT)  # 4 [docs/robot.md §4]
# Reset: quasi-static settling of the platform on its (soft) wheel contacts, ticks [D].
SETTLE_TICKS = 150


SQRT2 = math.sqrt(2.0)


def _field_slices(shapes: dict[str, tuple[int, ...]]) -> tuple[tuple[str, slice], ...]:
    """name -> shape, in order -> (name, slice into the flat vector)."""
    out, i = [], 0
    for name, shape in shapes.items():
        n = math.prod(shape)
        out.append((name, slice(i, i + n)))
        i += n
    return tuple(out)


def yaw_of_quat(quat: np.ndarray) -> float:
    """Yaw (rotation about world z, ZYX convention) of a (w, x, y, z) quaternion [rad]."""
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


_EXACT_SL, _MEAS_SL = dict(_field_slices(TRUE_STATE_ARRAYS)), dict(_field_slices(ROBOT_STATE_ARRAYS))
TRUTH_FIELD_SLICES = dict(_EXACT_SL)  # TrueState field -> its slice of `Plant.truth_flat`
_EXACT_AT = np.array([sl.start for sl in _EXACT_SL.values()], dtype=np.intp)  # TrueState order
_EE_QUAT = slice(_EXACT_SL["ee_pose"].start + 3, _EXACT_SL["ee_pose"].stop)
_SENSE_AT = np.array([_MEAS_SL[n].start for n in ("motor_current", "ft_pp", "tau_t", "theta", "dtheta", "wheel_angle",
                                                  "wheel_rate")], dtype=np.intp)


def _copies(pairs: tuple[tuple[str, str], ...]) -> tuple[np.ndarray, np.ndarray]:
    """(indices into the reading, indices into the exact state) of fields the sensors read
    exactly, per (reading's field, exact state's field)."""
    to = np.concatenate([np.arange(_MEAS_SL[m].start, _MEAS_SL[m].stop) for m, _ in pairs]).astype(np.intp)
    fr = np.concatenate([np.arange(_EXACT_SL[e].start, _EXACT_SL[e].stop) for _, e in pairs]).astype(np.intp)
    return to, fr


# The joint position the Gen3 reports is its motor side (docs/robot.md §5): theta reads phi, less
# the offset set at reset (Plant._reset_sensors), before its noise.
_COPY_NOISY = _copies((("theta", "phi"), ("tau_t", "tau_t"), ("wheel_angle", "wheel_angle"),
                       ("ee_pose", "ee_pose")))  # before their noise
_COPY_EXACT = _copies((("theta", "phi"), ("tau_t", "tau_t"), ("wheel_angle", "wheel_angle"), ("ee_pose", "ee_pose"),
                       ("dtheta", "dphi"), ("wheel_rate", "wheel_rate")))  # noise off


@njit(**JIT)
def _command_into(ctrl, arm_act, tau, tau_hi, wheel_act, wv, wheel_hi) -> bool:
    """ctrl[arm_act] = tau and ctrl[wheel_act] = wv, each clipped to +-its bound as
    np.minimum(np.maximum(x, -hi), hi) does; False (ctrl untouched) if any value is not finite."""
    for x in tau:
        if not math.isfinite(x):
            return False
    for x in wv:
        if not math.isfinite(x):
            return False
    for j in range(tau.size):
        x, hi = tau[j], tau_hi[j]
        x = x if x >= -hi else -hi
        ctrl[arm_act[j]] = x if x <= hi else hi
    for j in range(wv.size):
        x = wv[j]
        x = x if x >= -wheel_hi else -wheel_hi
        ctrl[wheel_act[j]] = x if x <= wheel_hi else wheel_hi
    return True


@njit(**JIT)
def _rezero_into(qpos, wheel_angle, drive, hinges, gain):
    """wheel_angle += gain * qpos[drive], then qpos[hinges] = 0 (the ideal wheels' re-zeroing)."""
    for j in range(drive.size):
        wheel_angle[j] += gain * qpos[drive[j]]
    for i in hinges:
        qpos[i] = 0.0


@njit(**JIT)
def _exact_into(out, qpos, qvel, xmat, a, v, arm_qpos, arm_dof, k_f, wheel_angle, wheel_rate, ee_pos, at,
                curves, piecewise):
    """The exact state into `out` (TrueState order; at: the offsets of pose, twist,
    wheel_angle, wheel_rate, q, dq, phi, dphi, tau_t, ee_pose), all but the EE quaternion:
    pose (x, y, yaw_of_quat), twist (R^T of the free joint's world linear velocity, the
    body-axes yaw rate), the wheels, q / dq / phi / dphi (arm_qpos, arm_dof: the q then the
    phi addresses), tau_t = k_f (phi - q) (piecewise: each joint's three-slope curve, curves
    rows k1, k2 - k1, d1, k3 - k2, d2, as plant_sim.physics.spring_torque) and the EE
    position; in the numpy code's order of operations (R^T v summed over R's rows in order,
    as numpy's 3 x 3 matmul does)."""
    w, x, y, z = qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]
    out[at[0]], out[at[0] + 1] = qpos[a], qpos[a + 1]
    out[at[0] + 2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    for j in range(2):  # xmat: R row-major; (R^T u)_j = R_0j u_0 + R_1j u_1 + R_2j u_2
        out[at[1] + j] = xmat[j] * qvel[v] + xmat[3 + j] * qvel[v + 1] + xmat[6 + j] * qvel[v + 2]
    out[at[1] + 2] = qvel[v + 5]
    for j in range(wheel_angle.size):
        out[at[2] + j], out[at[3] + j] = wheel_angle[j], wheel_rate[j]
    n = k_f.size
    for j in range(n):
        q, phi = qpos[arm_qpos[j]], qpos[arm_qpos[n + j]]
        out[at[4] + j], out[at[6] + j] = q, phi
        out[at[5] + j], out[at[7] + j] = qvel[arm_dof[j]], qvel[arm_dof[n + j]]
        if piecewise:
            x = phi - q
            c1, c2 = min(max(x, -curves[j, 2]), curves[j, 2]), min(max(x, -curves[j, 4]), curves[j, 4])
            out[at[8] + j] = curves[j, 0] * x + curves[j, 1] * (x - c1) + curves[j, 3] * (x - c2)
        else:
            out[at[8] + j] = k_f[j] * (phi - q)
    for j in range(3):
        out[at[9] + j] = ee_pos[j]


@njit(**JIT)
def _sense_into(out, exact, copy_to, copy_from, theta_offset, ctrl, arm_act, kt, sensordata, ix_ft, at, tau_offset,
                noisy, std, normals, qidx, qval, prev_q, prev_w, first, dt):
    """The sensor reading `out` (RobotState order) from the exact state `exact` (TrueState
    order), in Plant._measure's order of operations: the exact copies (copy_to <- copy_from),
    the joint positions' offset set at reset (theta = phi - theta_offset), motor current
    ctrl / kt, the base F/T; with noise (noisy.size > 0) the torque offset, x + std * normal
    on the noisy entries, rounding to the quantum on qidx, and the rates as the positions
    differenced over dt (0 on the first tick), prev_q / prev_w updated.
    at: out offsets of motor_current, ft_pp, tau_t, theta, dtheta, wheel_angle, wheel_rate."""
    for i in range(copy_to.size):
        out[copy_to[i]] = exact[copy_from[i]]
    for j in range(theta_offset.size):
        out[at[3] + j] -= theta_offset[j]
    for j in range(arm_act.size):
        out[at[0] + j] = ctrl[arm_act[j]] / kt[j]
    for j in range(ix_ft.size):
        out[at[1] + j] = sensordata[ix_ft[j]]
    if noisy.size == 0:
        return
    for j in range(tau_offset.size):
        out[at[2] + j] += tau_offset[j]
    x = np.empty(noisy.size)
    for i in range(noisy.size):
        x[i] = out[noisy[i]] + std[i] * normals[i]
    for k in range(qidx.size):
        i = qidx[k]
        x[i] = np.rint(x[i] / qval[k]) * qval[k]  # np.round to 0 decimals is rint
    for i in range(noisy.size):
        out[noisy[i]] = x[i]
    for j in range(prev_q.size):
        q = out[at[3] + j]
        out[at[4] + j] = 0.0 if first else (q - prev_q[j]) / dt
        prev_q[j] = q
    for j in range(prev_w.size):
        w = out[at[5] + j]
        out[at[6] + j] = 0.0 if first else (w - prev_w[j]) / dt
        prev_w[j] = w


class Plant:
    """The MuJoCo WMM plant.

    Args:
        wheels: "ideal" or "rollers" Mecanum wheel model.
        noise: True (documented defaults), False (exact) or a NoiseConfig. A scenario
            passed to `reset` overrides it with its own [noise] table unless
            `noise_from_scenario=False`.
        seed: noise seed (a scenario's seed overrides it).
        noise_from_scenario: let `reset(scenario)` set the noise configuration.
    """

    def __init__(self, wheels: Wheels = "ideal", noise: bool | NoiseConfig = True, seed: int = 0,
                 noise_from_scenario: bool = True) -> None:
        self.wheels: Wheels = wheels
        self.noise = NoiseConfig.of(noise)
        self.seed = seed
        self.noise_from_scenario = noise_from_scenario
        self._physics: Physics | None = None
        self.scenario: Scenario = Scenario(wheels=wheels)
        self._load(Physics())
        self.reset()

    # --- model -----------------------------------------------------------------------
    def _load(self, physics: Physics) -> None:
        if physics == self._physics and hasattr(self, "model"):
            return
        self.model, self.index = build_model(self.wheels, physics)
        self.data = mujoco.MjData(self.model)
        self._physics = physics

    @property
    def physics(self) -> Physics:
        """The physics the current model was built with."""
        assert self._physics is not None
        return self._physics

    # --- reset -----------------------------------------------------------------------
    def reset(self, scenario: Scenario | None = None) -> RobotState:
        """Start a run: arm at rest at the scenario's q (default Q_PAPER0), motors at
        phi = q + tau_gravity / k_f (static equilibrium), platform at rest on the floor.

        The platform first settles quasi-statically onto its soft wheel contacts
        (SETTLE_TICKS ticks with the arm held and velocities zeroed), then the spring
        preload is recomputed for the settled pose. Time and tick restart at 0.
        """
        if scenario is not None:
            if scenario.wheels != self.wheels:
                self.wheels = scenario.wheels  # type: ignore[assignment]
                self._physics = None
            self.scenario = scenario
            if self.noise_from_scenario:
                self.noise = scenario.noise
            self.seed = scenario.seed
        sc = self.scenario
        self._load(sc.physics)
        m, d, ix = self.model, self.data, self.index
        mujoco.mj_resetData(m, d)
        q0 = np.array(sc.run.initial_q, dtype=float)
        x, y, yaw = sc.run.initial_pose
        a = ix.free_qpos
        d.qpos[a:a + 3] = (x, y, PLATFORM.wheel_radius)
        d.qpos[a + 3:a + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self._hold_arm(q0)
        for _ in range(SETTLE_TICKS):
            mujoco.mj_step(m, d, nstep=SUBSTEPS)
            d.qvel[:] = 0.0
            self._hold_arm(q0)
        self._hold_arm(q0)
        d.time = 0.0
        d.xfrc_applied[:] = 0.0
        d.ctrl[ix.wheel_act] = 0.0
        mujoco.mj_forward(m, d)
        self.tick = 0
        self._wheel_angle = np.zeros(4)
        if self.wheels == "ideal":
            d.qpos[ix.ball_qpos.ravel()] = 0.0
            mujoco.mj_forward(m, d)
        self._wheel_rate = self._true_wheel_rate()
        if self.wheels == "rollers":
            self._wheel_qpos0 = d.qpos[ix.wheel_qpos].copy()
        self.rng = np.random.default_rng(self.seed)
        self._prepare_sensing()
        self._reset_sensors()
        return self._measure()

    def _prepare_sensing(self) -> None:
        """Index arrays for the per-tick gathers (one fancy index per MuJoCo array)."""
        m, ix = self.model, self.index
        self._ix_arm_qpos = np.concatenate([ix.q_qpos, ix.phi_qpos]).astype(np.intp)
        self._ix_arm_dof = np.concatenate([ix.q_dof, ix.phi_dof]).astype(np.intp)
        self._ix_ft = np.r_[ix.ft_force_adr:ix.ft_force_adr + 3, ix.ft_torque_adr:ix.ft_torque_adr + 3].astype(np.intp)
        self._free_body = int(m.jnt_bodyid[m.dof_jntid[ix.free_dof]])
        self._ball_drive = np.ascontiguousarray(ix.ball_qpos[:, 0], dtype=np.intp)
        self._ball_all = np.ascontiguousarray(ix.ball_qpos.ravel(), dtype=np.intp)
        self._arm_act = np.asarray(ix.arm_act, dtype=np.intp)
        self._wheel_act = np.asarray(ix.wheel_act, dtype=np.intp)
        self._tau_hi = np.ascontiguousarray(ix.tau_limit, dtype=float)
        self._k_f = np.ascontiguousarray(ix.k_f, dtype=float)
        self._curves = np.ascontiguousarray([[c.k1, c.k2 - c.k1, c.d1, c.k3 - c.k2, c.d2] for c in ix.spring_curves],
                                            dtype=float).reshape(-1, 5)
        self._piecewise = bool(ix.spring_curves)

    def _hold_arm(self, q: np.ndarray) -> None:
        """Put the arm at rest at q with the motors at the gravity-balancing preload."""
        m, d, ix = self.model, self.data, self.index
        d.qpos[ix.q_qpos] = q
        d.qpos[ix.phi_qpos] = q
        d.qvel[ix.q_dof] = 0.0
        d.qvel[ix.phi_dof] = 0.0
        mujoco.mj_forward(m, d)
        # Link equilibrium k_f (phi - q) = g(q); the rotor bodies' own gravity is ~1e-5 N m.
        tau_g = d.qfrc_bias[ix.q_dof].copy()
        if ix.spring_curves:  # the curve's inverse: the catalogues' torsion angle
            d.qpos[ix.phi_qpos] = q + np.array([spring_deflection(c, t) for c, t in zip(ix.spring_curves, tau_g,
                                                                                           strict=True)])
        else:
            d.qpos[ix.phi_qpos] = q + tau_g / ix.k_f
        d.ctrl[ix.arm_act] = tau_g + d.qfrc_bias[ix.phi_dof]
        mujoco.mj_forward(m, d)

    # --- step ------------------------------------------------------------------------
    def step(self, cmd: PlantCommand) -> RobotState:
        """Advance one 1 ms control tick (4 substeps in one mj_step call) and measure.

        Raises:
            ValueError: a command of the wrong shape or with non-finite values.
        """
        self.advance(cmd)
        return self._state_from(self.state_flat)

    def advance(self, cmd: PlantCommand) -> None:
        """`step` without building its RobotState record: the reading is `state_flat`
        (RobotState field order, a fresh vector per tick) and the exact state `truth_flat`
        (`truth`, built from it when read). For the plant node, which copies both once
        into its messages (services.messages.Message.from_flat)."""
        m, d = self.model, self.data
        tau = np.asarray(cmd.tau_arm, dtype=float)
        wv = np.asarray(cmd.wheel_velocity, dtype=float)
        if tau.shape != (7,) or wv.shape != (4,):
            raise ValueError(f"PlantCommand shapes: tau_arm {tau.shape} (want (7,)), "
                             f"wheel_velocity {wv.shape} (want (4,))")
        if not _command_into(d.ctrl, self._arm_act, readonly(tau), self._tau_hi, self._wheel_act, readonly(wv),
                             WHEEL_RATE_LIMIT):
            raise ValueError("PlantCommand has non-finite values")
        if self.scenario.ee_force:
            self._apply_ee_wrench(self.tick * CONTROL_DT)
        # The first substep is mj_step without its position and velocity stages: they are the
        # last mj_forward's (every path that moves qpos or qvel ends in one: reset, advance),
        # and the command enters only after them. mj_step2 is the rest of mj_step
        # (actuation, acceleration, constraint, sensors, the implicit integrator), so the
        # state is bit for bit mj_step's (the state-hash pins; tests/plant_sim/test_plant_api.py).
        mujoco.mj_step2(m, d)
        mujoco.mj_step(m, d, nstep=SUBSTEPS - 1)
        if self.wheels == "ideal":
            self._rezero_wheels()
        # Sensors and tendon forces after mj_step describe the pre-step state [docs/robot.md §4].
        mujoco.mj_forward(m, d)
        self.tick += 1
        self._wheel_rate = self._true_wheel_rate()
        self._sense()

    def _rezero_wheels(self) -> None:
        """Re-zero the ideal wheels' two hinges, accumulating the drive angle (encoder).

        The sphere is round, so its orientation is physically irrelevant; re-zeroing
        keeps the free (roller) axis in the ground plane (it tilts by the drive angle,
        at most 0.015 rad within one tick at the wheel rate limit).
        """
        # wheel spin = sqrt(2) x drive hinge
        _rezero_into(self.data.qpos, self._wheel_angle, self._ball_drive, self._ball_all, SQRT2)

    def _apply_ee_wrench(self, t: float) -> None:
        """External wrench at the EE origin (world axes), held over the tick."""
        d, ix = self.data, self.index
        w = ee_wrench(self.scenario.ee_force, t)
        b = ix.bracelet_body
        lever = d.site_xpos[ix.ee_site] - d.xipos[b]
        d.xfrc_applied[b, :3] = w[:3]
        d.xfrc_applied[b, 3:] = w[3:] + np.cross(lever, w[:3])

    def _true_wheel_rate(self) -> np.ndarray:
        if self.wheels == "ideal":
            return self.data.actuator_velocity[self.index.wheel_act].copy()
        return self.data.qvel[self.index.wheel_dof].copy()

    # --- sensing ---------------------------------------------------------------------
    def exact_state(self) -> TrueState:
        """The exact state now (for scoring, oracles and the hold law; no controller reads it)."""
        return self._truth_from(self._exact_flat())

    _SLICES = _field_slices(TRUE_STATE_ARRAYS)  # the exact fields, in TrueState order
    _SL = dict(_SLICES)
    _N_ALL = _SLICES[-1][1].stop
    _MEAS_SLICES = _field_slices(ROBOT_STATE_ARRAYS)
    _MSL = dict(_MEAS_SLICES)
    _N_MEAS = _MEAS_SLICES[-1][1].stop
    _KT = np.asarray(MOTOR_TORQUE_CONSTANT, dtype=float)  # [N m/A], per joint
    _EXACT_AT, _EE_QUAT, _SENSE_AT, _COPY_NOISY, _COPY_EXACT = (_EXACT_AT, _EE_QUAT, _SENSE_AT, _COPY_NOISY,
                                                                _COPY_EXACT)  # module level
    _NONE_I, _NONE_F = np.zeros(0, dtype=np.intp), np.zeros(0)
    # Direct sensors that get noise and quantisation (in this order, one rng call per tick).
    _NOISY = ("theta", "tau_t", "motor_current", "ft_pp", "wheel_angle")

    def _exact_flat(self) -> np.ndarray:
        """Every TrueState field, exact, in `_SLICES` order (one fresh float64 vector)."""
        d, ix = self.data, self.index
        out = np.empty(self._N_ALL)
        # MuJoCo's free joint: linear velocity in world axes, angular in body axes [docs/robot.md §4]
        wheel_angle = self._wheel_angle if self.wheels == "ideal" else d.qpos[ix.wheel_qpos] - self._wheel_qpos0
        _exact_into(out, d.qpos, d.qvel, d.xmat[self._free_body], ix.free_qpos, ix.free_dof, self._ix_arm_qpos,
                    self._ix_arm_dof, self._k_f, wheel_angle, self._wheel_rate, d.site_xpos[ix.ee_site], self._EXACT_AT,
                    self._curves, self._piecewise)
        mujoco.mju_mat2Quat(out[self._EE_QUAT], d.site_xmat[ix.ee_site])
        return out

    def _truth_from(self, flat: np.ndarray) -> TrueState:
        return TrueState(tick=self.tick, t=self.tick * CONTROL_DT, **{n: flat[sl] for n, sl in self._SLICES})

    def _state_from(self, out: np.ndarray) -> RobotState:
        return RobotState(tick=self.tick, t=self.tick * CONTROL_DT, **{n: out[sl] for n, sl in self._MEAS_SLICES})

    _truth: TrueState | None = None

    @property
    def truth(self) -> TrueState:
        """The exact state of the current tick (views of `truth_flat`; for scoring, oracles
        and the hold law, no controller reads it)."""
        if self._truth is None:
            self._truth = self._truth_from(self.truth_flat)
        return self._truth

    def _reset_sensors(self) -> None:
        """Sensor state at reset: the joint positions' zero, torque offsets, the previous
        readings the rates difference, the localisation queue (fixes in flight) and the held fix.

        The joints' motor-side count starts at the link angle, as a Gen3 actuator initialises
        its rotor encoder on the output's absolute sensor (docs/robot.md §5): theta = phi -
        (phi_0 - q_0), so the spring's torsion at reset stays in theta for the whole run."""
        nz = self.noise
        ix = self.index
        self._theta_offset = self.data.qpos[ix.phi_qpos] - self.data.qpos[ix.q_qpos]
        self._tau_offset = (nz.tau_t_offset_std * self.rng.standard_normal(7) if nz.enabled
                            else np.zeros(7))
        self._prev_q, self._prev_wheel = np.zeros(7), np.zeros(4)  # the last measured positions
        self._first = True  # no previous reading yet: the rates read 0 (at rest)
        self._loc_queue: list[tuple[int, float, np.ndarray]] = []  # (delivery tick, stamp, pose)
        self._loc_pose = np.array(self.scenario.run.initial_pose, dtype=float)
        self._loc_stamp = -1.0
        self._noise_cfg = None

    def _localisation(self, true_pose: np.ndarray) -> None:
        """Take a fix on the localisation's own clock and deliver the ones whose latency has passed."""
        nz = self.noise
        if nz.localisation_hz <= 0.0:
            return
        period = max(1, round(1.0 / (nz.localisation_hz * CONTROL_DT)))
        if self.tick % period == 0:
            fix = true_pose.copy()
            if nz.enabled:
                fix += np.asarray(nz.pose_std) * self.rng.standard_normal(3)
            late = round(nz.localisation_latency / CONTROL_DT)
            self._loc_queue.append((self.tick + late, self.tick * CONTROL_DT, fix))
        while self._loc_queue and self._loc_queue[0][0] <= self.tick:
            _, self._loc_stamp, self._loc_pose = self._loc_queue.pop(0)

    def _measure(self) -> RobotState:
        """The sensors' reading of the current state; the exact state goes to `self.truth`."""
        self._sense()
        return self._state_from(self.state_flat)

    def _sense(self) -> None:
        """The sensors' reading of the current state into a fresh `state_flat`, the exact
        state into a fresh `truth_flat` (RobotState / TrueState field order; `truth` and the
        records are views of them, the messages copies: services.messages.Message.from_flat)."""
        flat = self._exact_flat()
        self.truth_flat, self._truth = flat, None
        t, f = self._SL, self._MSL  # field -> slice of `flat` / of `out`
        out = np.empty(self._N_MEAS)
        nz = self.noise
        if nz.enabled:
            if self._noise_cfg is not nz:
                self._noise_cfg = nz
                per = [nz.of_field(n, ROBOT_STATE_ARRAYS[n]) for n in self._NOISY]
                self._std = np.concatenate([p[0] for p in per])
                quantum = np.concatenate([p[1] for p in per])
                self._noisy_idx = np.concatenate([np.arange(self._N_MEAS)[dict(self._MEAS_SLICES)[n]]
                                                  for n in self._NOISY]).astype(np.intp)
                self._qidx = np.flatnonzero(quantum > 0).astype(np.intp)
                self._qval = quantum[self._qidx]
            # The readings plus noise (one rng call per tick) and rounding, then the rates:
            # the measured positions differenced over one tick (0 at reset: at rest).
            _sense_into(out, flat, *self._COPY_NOISY, self._theta_offset, self.data.ctrl, self._arm_act, self._KT,
                        self.data.sensordata, self._ix_ft, self._SENSE_AT, self._tau_offset, self._noisy_idx, self._std,
                        self.rng.standard_normal(self._std.size), self._qidx, self._qval, self._prev_q,
                        self._prev_wheel, self._first, CONTROL_DT)
            self._first = False
        else:
            _sense_into(out, flat, *self._COPY_EXACT, self._theta_offset, self.data.ctrl, self._arm_act, self._KT,
                        self.data.sensordata, self._ix_ft, self._SENSE_AT, self._tau_offset, self._NONE_I, self._NONE_F,
                        self._NONE_F, self._NONE_I, self._NONE_F, self._prev_q, self._prev_wheel, self._first,
                        CONTROL_DT)
        self._localisation(flat[t["pose"]])
        out[f["pose"]] = self._loc_pose
        out[f["pose_stamp"].start] = self._loc_stamp
        self.state_flat = out

    # --- dashboard helpers -----------------------------------------------------------
    def geoms(self) -> list[dict[str, object]]:
        """Every geom for a 3-D view: name, body, type, size, world pose (pos, quat w-first), rgba."""
        m, d = self.model, self.data
        out = []
        for g in range(m.ngeom):
            out.append({
                "name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}",
                "body": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])),
                "type": mujoco.mjtGeom(int(m.geom_type[g])).name.removeprefix("mjGEOM_").lower(),
                "size": m.geom_size[g].copy(),
                "pos": d.geom_xpos[g].copy(),
                "quat": mat_to_quat(d.geom_xmat[g].reshape(3, 3)),
                "rgba": m.geom_rgba[g].copy(),
            })
        return out
