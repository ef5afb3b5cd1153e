"""The transport-free MuJoCo plant: one `step` = one 1 ms control tick = 4 substeps.

    plant = Plant(wheels="ideal", noise=False)
    state = plant.reset(load_scenario(scenarios.resolve("default")))
    state = plant.step(PlantCommand(tau_arm=state.tau_t, wheel_velocity=np.zeros(4)))

Frames: world z up; Pc = platform centre at axle height (the free-joint body frame);
P_p = arm base. Wheel order fl, fr, bl, br. Spatial vectors [v; w], wrenches [f; m].
`PlantState` field names match `vdc_core.signals.ArmMeasurement` and
`PlatformMeasurement`, so `ArmMeasurement(s.q, s.dq, s.phi, s.dphi)` works directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from plant_sim.mjcf import Wheels, build_model, mat_to_quat
from plant_sim.noise import NoiseConfig
from plant_sim.physics import Physics
from plant_sim.scenario import Scenario, ee_wrench
from vdc_core.robot_params import CONTROL_DT, PLANT_DT, PLATFORM
from vdc_core.signals import PlantCommand  # noqa: F401  (the command record the plant applies)

SUBSTEPS = round(CONTROL_DT / PLANT_DT)  # 4 [ROBOT_FACTS 4]
# Wheel velocity command bound: Ridgeback top speed 1.1 m/s [R] is 14.5 rad/s on a
# 0.0759 m wheel; 20 rad/s leaves headroom for combined translation and yaw [D].
WHEEL_RATE_LIMIT = 20.0
# Reset: quasi-static settling of the platform on its (soft) wheel contacts, ticks [D].
SETTLE_TICKS = 150


@dataclass
class PlantState:
    """What the robot's sensors give at one tick (after the tick's 4 substeps).

    Attributes:
        tick: control tick number (0 after reset); t: tick * 1 ms [s].
        pose: (x, y, yaw) of Pc in the world [m, m, rad], shape (3,).
        twist: (vx, vy, wz) of Pc in Pc axes [m/s, m/s, rad/s], shape (3,).
        wheel_angle: encoder angles [rad] (0 at reset), wheel_rate [rad/s], shape (4,).
        q, dq: link-side joints [rad], [rad/s], shape (7,).
        phi, dphi: motor-side joints (link-side units), shape (7,).
        tau_t: joint torque sensors k_f (phi - q) [N m], shape (7,).
        ft_pp: wrench [f; m] that the platform applies to the arm at P_p, P_p axes
            [N, N m], shape (6,).
        ee_pose: EE position in the world [m] and quaternion (w, x, y, z), shape (7,).
            Paper coordinates = world - PAPER_FRAME_OFFSET (ROBOT_FACTS 3).
    """

    tick: int
    t: float
    pose: np.ndarray
    twist: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    tau_t: np.ndarray
    ft_pp: np.ndarray
    ee_pose: np.ndarray

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Wire form: field name -> float64 array (tick and t as shape-(1,) arrays)."""
        out = {}
        for f in fields(self):
            out[f.name] = np.atleast_1d(np.asarray(getattr(self, f.name), dtype=np.float64)).copy()
        return out

    @staticmethod
    def from_arrays(arrays: dict[str, np.ndarray]) -> PlantState:
        """Inverse of `to_arrays` (shapes checked)."""
        names = [f.name for f in fields(PlantState)]
        missing = sorted(set(names) - set(arrays))
        if missing:
            raise KeyError(f"PlantState.from_arrays: missing {missing}")
        kw: dict[str, object] = {}
        for name in names:
            a = np.asarray(arrays[name], dtype=np.float64)
            want = STATE_SHAPES[name]
            if a.shape != want:
                raise ValueError(f"PlantState.from_arrays: {name} has shape {a.shape}, expected {want}")
            kw[name] = a.copy()
        kw["tick"] = int(kw["tick"][0])  # type: ignore[index]
        kw["t"] = float(kw["t"][0])  # type: ignore[index]
        return PlantState(**kw)  # type: ignore[arg-type]


STATE_SHAPES: dict[str, tuple[int, ...]] = {
    "tick": (1,), "t": (1,), "pose": (3,), "twist": (3,), "wheel_angle": (4,), "wheel_rate": (4,),
    "q": (7,), "dq": (7,), "phi": (7,), "dphi": (7,), "tau_t": (7,), "ft_pp": (6,), "ee_pose": (7,),
}


SQRT2 = math.sqrt(2.0)


def _field_slices(fields: tuple[tuple[str, int], ...]) -> tuple[tuple[str, slice], ...]:
    """(name, size) in order -> (name, slice into the flat vector)."""
    out, i = [], 0
    for name, n in fields:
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
    def reset(self, scenario: Scenario | None = None) -> PlantState:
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
    def step(self, cmd: PlantCommand) -> PlantState:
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
    def exact_state(self) -> PlantState:
        """Noise-free measurement of the current state."""
        return self._state_from(self._exact_flat())

    # The measured fields in the order of the flat vectors (name, size); the first ten get
    # noise, ee_pose (last) does not.
    _NOISY = (("pose", 3), ("twist", 3), ("wheel_angle", 4), ("wheel_rate", 4), ("q", 7), ("dq", 7),
              ("phi", 7), ("dphi", 7), ("tau_t", 7), ("ft_pp", 6))
    _SLICES = _field_slices(_NOISY + (("ee_pose", 7),))
    _N_NOISY = _SLICES[len(_NOISY)][1].start  # size of the noisy part (ee_pose excluded)
    _N_ALL = _SLICES[-1][1].stop

    def _exact_flat(self) -> np.ndarray:
        """Every measured field, exact, in `_SLICES` order (one fresh float64 vector)."""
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
        # MuJoCo's force/torque sensors give the wrench the parent (platform) applies to
        # the site's body subtree (links 1..7), in site (P_p) axes, torque about the site
        # origin (sign checked against statics in the tests).
        f["ft_pp"][:] = d.sensordata[self._ix_ft]
        ee = f["ee_pose"]
        ee[:3] = d.site_xpos[ix.ee_site]
        mujoco.mju_mat2Quat(ee[3:], d.site_xmat[ix.ee_site])
        return out

    def _state_from(self, flat: np.ndarray) -> PlantState:
        """A PlantState whose arrays are views of `flat` (owned by the state alone)."""
        return PlantState(tick=self.tick, t=self.tick * CONTROL_DT, **{n: flat[sl] for n, sl in self._SLICES})

    def _noise_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-element std and quantum, flattened in `_NOISY` order (one rng call per tick)."""
        nz = self.noise
        std = np.concatenate([nz.pose_std, nz.twist_std, [0.0] * 4, [nz.wheel_rate_std] * 4, [nz.q_std] * 7,
                              [nz.dq_std] * 7, [nz.phi_std] * 7, [nz.dphi_std] * 7, [nz.tau_t_std] * 7,
                              [nz.ft_force_std] * 3 + [nz.ft_torque_std] * 3])
        quantum = np.concatenate([[0.0] * 6, [nz.wheel_angle_quantum] * 4, [0.0] * 4, [nz.q_quantum] * 7,
                                  [0.0] * 7, [nz.phi_quantum] * 7, [0.0] * 7, [nz.tau_t_quantum] * 7, [0.0] * 6])
        return std, quantum

    def _measure(self) -> PlantState:
        flat = self._exact_flat()
        if self.noise.enabled:
            if getattr(self, "_noise_cfg", None) is not self.noise:
                self._noise_cfg = self.noise
                self._std, quantum = self._noise_vectors()
                self._qidx = np.flatnonzero(quantum > 0)
                self._qval = quantum[self._qidx]
            noisy = flat[:self._N_NOISY]
            noisy += self._std * self.rng.standard_normal(self._N_NOISY)
            qi, qv = self._qidx, self._qval
            noisy[qi] = np.round(noisy[qi] / qv) * qv
        return self._state_from(flat)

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
