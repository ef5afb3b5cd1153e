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

from plant_sim.mjcf import Wheels, build_model, mat_to_quat
from plant_sim.noise import MOTOR_TORQUE_CONSTANT, NoiseConfig
from plant_sim.physics import Physics
from plant_sim.scenario import Scenario, ee_wrench
from vdc_core.robot_params import CONTROL_DT, PLANT_DT, PLATFORM
from vdc_core.signals import ROBOT_STATE_ARRAYS, TRUE_STATE_ARRAYS, PlantCommand, RobotState, TrueState

SUBSTEPS = round(CONTROL_DT / PLANT_DT)  # 4 [ROBOT_FACTS 4]
# Wheel velocity command bound: Ridgeback top speed 1.1 m/s [R] is 14.5 rad/s on a
# 0.0759 m wheel; 20 rad/s leaves headroom for combined translation and yaw [D].
WHEEL_RATE_LIMIT = 20.0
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
        d.qpos[ix.phi_qpos] = q + tau_g / ix.k_f
        d.ctrl[ix.arm_act] = tau_g + d.qfrc_bias[ix.phi_dof]
        mujoco.mj_forward(m, d)

    # --- step ------------------------------------------------------------------------
    def step(self, cmd: PlantCommand) -> RobotState:
        """Advance one 1 ms control tick (4 substeps in one mj_step call) and measure.

        Raises:
            ValueError: a command of the wrong shape or with non-finite values.
        """
        m, d, ix = self.model, self.data, self.index
        tau = np.asarray(cmd.tau_arm, dtype=float)
        wv = np.asarray(cmd.wheel_velocity, dtype=float)
        if tau.shape != (7,) or wv.shape != (4,):
            raise ValueError(f"PlantCommand shapes: tau_arm {tau.shape} (want (7,)), "
                             f"wheel_velocity {wv.shape} (want (4,))")
        if not (np.isfinite(tau).all() and np.isfinite(wv).all()):
            raise ValueError("PlantCommand has non-finite values")
        d.ctrl[self._arm_act] = np.minimum(np.maximum(tau, -ix.tau_limit), ix.tau_limit)
        d.ctrl[self._wheel_act] = np.minimum(np.maximum(wv, -WHEEL_RATE_LIMIT), WHEEL_RATE_LIMIT)
        if self.scenario.ee_force:
            self._apply_ee_wrench(self.tick * CONTROL_DT)
        mujoco.mj_step(m, d, nstep=SUBSTEPS)
        if self.wheels == "ideal":
            self._rezero_wheels()
        # Sensors and tendon forces after mj_step describe the pre-step state [ROBOT_FACTS 4].
        mujoco.mj_forward(m, d)
        self.tick += 1
        self._wheel_rate = self._true_wheel_rate()
        return self._measure()

    def _rezero_wheels(self) -> None:
        """Re-zero the ideal wheels' two hinges, accumulating the drive angle (encoder).

        The sphere is round, so its orientation is physically irrelevant; re-zeroing
        keeps the free (roller) axis in the ground plane (it tilts by the drive angle,
        at most 0.015 rad within one tick at the wheel rate limit).
        """
        qpos = self.data.qpos
        self._wheel_angle += SQRT2 * qpos[self._ball_drive]  # wheel spin = sqrt(2) x drive hinge
        qpos[self._ball_all] = 0.0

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
    _N_ALL = _SLICES[-1][1].stop
    _MEAS_SLICES = _field_slices(ROBOT_STATE_ARRAYS)
    _N_MEAS = _MEAS_SLICES[-1][1].stop
    # Direct sensors that get noise and quantisation (in this order, one rng call per tick).
    _NOISY = ("q", "tau_t", "motor_current", "ft_pp", "wheel_angle")

    def _exact_flat(self) -> np.ndarray:
        """Every TrueState field, exact, in `_SLICES` order (one fresh float64 vector)."""
        d, ix = self.data, self.index
        a, v = ix.free_qpos, ix.free_dof
        qpos, qvel = d.qpos, d.qvel
        out = np.empty(self._N_ALL)
        f = {n: out[sl] for n, sl in self._SLICES}  # named views into `out`
        f["pose"][:] = qpos[a], qpos[a + 1], yaw_of_quat(qpos[a + 3:a + 7])
        R = d.xmat[self._free_body].reshape(3, 3)
        v_body = R.T @ qvel[v:v + 3]  # MuJoCo free joint: linear velocity in world axes
        f["twist"][:] = v_body[0], v_body[1], qvel[v + 5]  # angular velocity in body axes [ROBOT_FACTS 4]
        if self.wheels == "ideal":
            f["wheel_angle"][:] = self._wheel_angle
        else:
            f["wheel_angle"][:] = qpos[ix.wheel_qpos] - self._wheel_qpos0
        f["wheel_rate"][:] = self._wheel_rate
        qa = qpos[self._ix_arm_qpos]  # q, phi
        va = qvel[self._ix_arm_dof]  # dq, dphi
        f["q"][:], f["phi"][:] = qa[:7], qa[7:]
        f["dq"][:], f["dphi"][:] = va[:7], va[7:]
        f["tau_t"][:] = ix.k_f * (qa[7:] - qa[:7])  # tau_t = k_f (phi - q)
        ee = f["ee_pose"]
        ee[:3] = d.site_xpos[ix.ee_site]
        mujoco.mju_mat2Quat(ee[3:], d.site_xmat[ix.ee_site])
        return out

    def _truth_from(self, flat: np.ndarray) -> TrueState:
        return TrueState(tick=self.tick, t=self.tick * CONTROL_DT, **{n: flat[sl] for n, sl in self._SLICES})

    def _reset_sensors(self) -> None:
        """Sensor state at reset: torque offsets, the previous readings the rates difference,
        the localisation queue (fixes in flight) and the held fix."""
        nz = self.noise
        self._tau_offset = (nz.tau_t_offset_std * self.rng.standard_normal(7) if nz.enabled
                            else np.zeros(7))
        self._prev_q: np.ndarray | None = None
        self._prev_wheel: np.ndarray | None = None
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
        flat = self._exact_flat()
        self.truth = self._truth_from(flat)
        tr = {n: flat[sl] for n, sl in self._SLICES}
        out = np.empty(self._N_MEAS)
        f = {n: out[sl] for n, sl in self._MEAS_SLICES}
        f["q"][:] = tr["q"]
        f["tau_t"][:] = tr["tau_t"]
        f["motor_current"][:] = self.data.ctrl[self._arm_act] / np.asarray(MOTOR_TORQUE_CONSTANT)
        f["ft_pp"][:] = self.data.sensordata[self._ix_ft]  # what the platform applies to links 1..7, P_p axes
        f["wheel_angle"][:] = tr["wheel_angle"]
        f["ee_pose"][:] = tr["ee_pose"]
        nz = self.noise
        if nz.enabled:
            if self._noise_cfg is not nz:
                self._noise_cfg = nz
                per = [nz.of_field(n, ROBOT_STATE_ARRAYS[n]) for n in self._NOISY]
                self._std = np.concatenate([p[0] for p in per])
                quantum = np.concatenate([p[1] for p in per])
                self._noisy_idx = np.concatenate([np.arange(self._N_MEAS)[dict(self._MEAS_SLICES)[n]]
                                                  for n in self._NOISY])
                self._qidx = np.flatnonzero(quantum > 0)
                self._qval = quantum[self._qidx]
            f["tau_t"] += self._tau_offset
            x = out[self._noisy_idx] + self._std * self.rng.standard_normal(self._std.size)
            x[self._qidx] = np.round(x[self._qidx] / self._qval) * self._qval
            out[self._noisy_idx] = x
            # Rates: the measured positions differenced over one tick (0 at reset: at rest).
            for name, rate, prev in (("q", "dq", "_prev_q"), ("wheel_angle", "wheel_rate", "_prev_wheel")):
                p = getattr(self, prev)
                f[rate][:] = 0.0 if p is None else (f[name] - p) / CONTROL_DT
                setattr(self, prev, f[name].copy())
        else:
            f["dq"][:] = tr["dq"]
            f["wheel_rate"][:] = tr["wheel_rate"]
        self._localisation(tr["pose"])
        f["pose"][:] = self._loc_pose
        f["pose_stamp"][0] = self._loc_stamp
        return RobotState(tick=self.tick, t=self.tick * CONTROL_DT, **{n: out[sl] for n, sl in self._MEAS_SLICES})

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
