"""The MuJoCo model of the WMM, generated with `mujoco.MjSpec` from `vdc_core.robot_params`.

Nothing here is hand-copied: every length, mass and limit comes from the parameter
table (`ROBOT`), and the platform inertia from `vdc_core.model.platform_body_inertia`,
so the controller's pinocchio model and the plant agree by construction (checked by
tests/plant_sim/test_model_consistency.py).

Tree (world z up):
  platform   free joint; body frame = Pc (platform centre at axle height); inertia =
             chassis + Gen3 base_link (rigid), as `platform_body_inertia`.
    Pp       massless welded body at `PLATFORM.arm_mount`: the arm base frame. Its site
             carries the base F/T sensor (wrench of the platform onto links 1..7).
      rotor_1, shoulder_link ...  for joint i: link body B_i (hinge `joint_i`, link
             side q_i) and a near-massless rotor body (hinge `motor_i`, armature B_i,
             motor side phi_i), both children of B_{i-1}, coaxial. A fixed tendon
             L = phi_i - q_i with stiffness k_f and spring length 0 gives the
             series-elastic torque k_f (phi - q) [docs/robot.md §4].
    wheel_fl, wheel_fr, wheel_bl, wheel_br   "ideal" (a sphere on a driven hinge and a
             free hinge, exact Mecanum kinematics) or "rollers" (hub + 12 passive
             rollers) Mecanum wheels, each with a velocity servo (kv = 20) whose
             armature is the drive's rotor inertia.

Time step 0.25 ms, implicitfast, 4 substeps per 1 ms control tick [docs/robot.md §4].

Visuals (group 1, no contact, no mass): capsules and boxes, or, once `wmm meshes fetch` has
put them in place, Kinova's Gen3 meshes on Pp and the seven link bodies (vdc_core/meshes.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from plant_sim.physics import PAYLOAD_RADIUS, Physics, SpringCurve, harmonic_drive_curve
from vdc_core.meshes import available, mesh_dir
from vdc_core.model import platform_body_inertia
from vdc_core.robot_params import GRAVITY, PLANT_DT, ROBOT, RobotParams, rpy_to_matrix

Wheels = Literal["ideal", "rollers"]
WHEEL_NAMES = ("fl", "fr", "bl", "br")

# Wheel velocity servo gain [N m s/rad]: kv ~ 20 avoids the acceleration-proportional
# slip that a stiff servo (kv = 300) produced on the light wheel [docs/robot.md §4].
WHEEL_KV = 20.0
# Friction-loss constraint softness: "0.002 1" cuts stick-slip creep tenfold [docs/robot.md §4].
SOLREF_FRICTION = (0.002, 1.0)
# Wheel-floor contact softness: time constant 2 ms (8 steps, above the 2-step minimum
# of the MuJoCo docs) instead of the default 20 ms; the default let the 50 g rollers
# sink ~10 mm under the 200 kg robot (penetration scales with tc^2) [D, measured here].
SOLREF_CONTACT = (0.002, 1.0)
# Rotor bodies are near-massless: the rotor inertia lives in the joint armature B [docs/robot.md §4].
ROTOR_MASS = 1e-6  # [kg] [D] (adds < 1e-5 N m of gravity torque)
ROTOR_INERTIA = 1e-9  # [kg m^2] [D]

# 12-roller wheel geometry [D]: not published for the Ridgeback. The roller axis passes
# ROLLER_AXIS_RADIUS from the wheel axis; the roller's mid radius is R_w minus that.
N_ROLLERS = 12
ROLLER_AXIS_RADIUS_FRAC = 0.70  # r_c / R_w [D]: roller mid radius 0.3 R_w = 22.8 mm
ROLLER_MASS = 0.05  # [kg] each [D]: 12 x 50 g of the 2.3 kg wheel

# Collision bits: floor (contype 1, conaffinity 2) touches wheels/rollers (contype 2,
# conaffinity 1); wheels and rollers never touch each other; visuals touch nothing.
_FLOOR_BITS = (1, 2)
_WHEEL_BITS = (2, 1)
MESH_RGBA = (0.75, 0.75, 0.77, 1.0)  # the Gen3 meshes' colour [D] (robot.xml's 0.75294 grey)


@dataclass(frozen=True)
class PlantIndex:
    """Addresses into MjModel/MjData arrays, resolved once after compilation.

    Attributes:
        free_qpos, free_dof: first qpos / dof address of the platform free joint.
        q_qpos, q_dof: link-side joint addresses, shape (7,).
        phi_qpos, phi_dof: motor-side (rotor) joint addresses, shape (7,).
        arm_act: actuator ids of the 7 motors; wheel_act: the 4 wheel servos.
        wheel_qpos, wheel_dof: wheel hinge addresses ("rollers" only, else empty).
        ball_qpos: ideal-wheel hinge qpos addresses, shape (4, 2) [drive, free] ("ideal"
            only, else empty); drive_gear: the ideal drive's gear sqrt(2).
        ee_site, pp_site: site ids; bracelet_body: body id of the last link.
        ft_force_adr, ft_torque_adr: sensordata addresses of the base F/T sensor.
        k_f: the plant's (true) joint stiffnesses [N m/rad], shape (7,); with the
            "harmonic_drive" springs the high-torque slope K3.
        tau_limit: motor torque bounds [N m], shape (7,).
        spring_curves: with the "harmonic_drive" springs each joint's three-slope curve
            (plant_sim.physics.SpringCurve); empty for linear springs.
    """

    free_qpos: int
    free_dof: int
    q_qpos: np.ndarray
    q_dof: np.ndarray
    phi_qpos: np.ndarray
    phi_dof: np.ndarray
    arm_act: np.ndarray
    wheel_act: np.ndarray
    wheel_qpos: np.ndarray
    wheel_dof: np.ndarray
    ball_qpos: np.ndarray
    ee_site: int
    pp_site: int
    bracelet_body: int
    ft_force_adr: int
    ft_torque_adr: int
    k_f: np.ndarray
    tau_limit: np.ndarray
    spring_curves: tuple[SpringCurve, ...] = ()


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to a MuJoCo quaternion (w, x, y, z)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def roller_profile(R: float, r_c: float, alpha: float, s: np.ndarray) -> np.ndarray:
    """Exact Mecanum roller radius rho(s) at station s along the bottom roller's axis.

    The roller axis is P(s) = (s cos a, s sin a, -r_c) in the wheel frame (wheel axis
    y); the roller is the surface of revolution whose every cross-section circle just
    reaches the wheel's envelope cylinder x^2 + z^2 = R^2. Solved by bisection.

    Args:
        R: wheel radius [m]; r_c: roller-axis distance from the wheel axis [m];
        alpha: roller angle from +x [rad]; s: stations [m], shape (k,).

    Returns:
        rho: roller radius at each station [m], shape (k,).
    """
    t = np.linspace(-math.pi, math.pi, 721)
    sa, ca = math.sin(alpha), math.cos(alpha)

    def reach(rho: np.ndarray) -> np.ndarray:
        x = s[:, None] * ca + rho[:, None] * np.sin(t)[None, :] * sa
        z = -r_c + rho[:, None] * np.cos(t)[None, :]
        return np.sqrt(x * x + z * z).max(axis=1)

    lo, hi = np.zeros_like(s), np.full_like(s, R)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = reach(mid) <= R
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return lo


def roller_ellipsoid(robot: RobotParams = ROBOT) -> tuple[float, float, float]:
    """Ellipsoid (half-length a, radius b, axis radius r_c) fitted to the exact profile.

    b = R - r_c (exact at the roller centre); a minimises the squared radius error
    over the stations the contact visits (wheel angle within +-pi/N_ROLLERS of the
    roller, plus 20 % overlap) [D].
    """
    R = robot.platform.wheel_radius
    r_c = ROLLER_AXIS_RADIUS_FRAC * R
    b = R - r_c
    alpha = abs(robot.platform.roller_angles[0])
    s_max = 1.2 * r_c * math.tan(math.pi / N_ROLLERS) / math.cos(alpha)
    s = np.linspace(0.0, s_max, 40)
    rho = roller_profile(R, r_c, alpha, s)
    best, best_err = s_max, math.inf
    for a in np.linspace(1.05 * s_max, 6.0 * s_max, 400):
        err = float(np.sum((b * np.sqrt(np.clip(1 - (s / a) ** 2, 0, None)) - rho) ** 2))
        if err < best_err:
            best, best_err = float(a), err
    return best, b, r_c


def _add_mesh_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, link: str, path: Path) -> None:
    """A Gen3 mesh at the identity in its link frame (vdc_core/meshes.py): visual only (no
    contact, group 1 as the other visuals). The body's inertia is explicit and the compiler
    takes none from geoms, so the mesh changes no mass, inertia or state."""
    spec.add_mesh(name=f"mesh_{link}", file=str(path))
    body.add_geom(name=f"visual_{link}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"mesh_{link}",
                  contype=0, conaffinity=0, group=1, mass=0.0, rgba=list(MESH_RGBA))


def _add_arm(spec: mujoco.MjSpec, pp: mujoco.MjsBody, robot: RobotParams, phys: Physics,
             meshes: dict[str, Path] | None = None) -> None:
    mm = phys.mismatch
    parent = pp
    for i, (link, jp) in enumerate(zip(robot.arm_links, robot.arm_joints, strict=True)):
        n = i + 1
        pos, quat = list(link.xyz), mat_to_quat(rpy_to_matrix(link.rpy))
        # Link body B_i: link-side joint q_i.
        body = parent.add_body(name=link.name, pos=pos, quat=quat)
        body.explicitinertial = True
        body.mass = link.mass * mm.link_mass[i]
        body.ipos = [c + dc for c, dc in zip(link.com, mm.link_com_offset[i], strict=True)]
        body.fullinertia = [v * mm.link_inertia[i] for v in link.inertia]
        limited = math.isfinite(jp.q_limit)
        body.add_joint(
            name=f"joint_{n}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
            damping=[jp.f_vq * mm.viscous_friction[i], 0.0, 0.0], frictionloss=jp.f_cq * mm.coulomb_friction[i],
            solref_friction=list(SOLREF_FRICTION),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE if limited else mujoco.mjtLimited.mjLIMITED_FALSE,
            range=[-jp.q_limit, jp.q_limit] if limited else [0.0, 0.0],
        )
        # Rotor: coaxial, child of the same parent, armature = B (link-side units).
        rotor = parent.add_body(name=f"rotor_{n}", pos=pos, quat=quat)
        rotor.explicitinertial = True
        rotor.mass = ROTOR_MASS
        rotor.inertia = [ROTOR_INERTIA] * 3
        rotor.add_joint(
            name=f"motor_{n}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
            armature=jp.rotor_inertia * mm.rotor_inertia[i],
            damping=[jp.f_vphi * mm.viscous_friction[i], 0.0, 0.0], frictionloss=jp.f_cphi * mm.coulomb_friction[i],
            solref_friction=list(SOLREF_FRICTION),
        )
        # Series-elastic spring: L = phi - q, force -k_f L on L [docs/robot.md §4].
        tendon = spec.add_tendon(name=f"spring_{n}")
        tendon.wrap_joint(f"motor_{n}", 1.0)
        tendon.wrap_joint(f"joint_{n}", -1.0)
        tendon.stiffness = [jp.k_f * mm.k_f[i], 0.0, 0.0]  # linear term only
        tendon.springlength = [0.0, 0.0]
        if phys.springs == "harmonic_drive":
            # The catalogues' three slopes (plant_sim/physics.py): K1 everywhere, plus K2 - K1
            # outside +-d1 and K3 - K2 outside +-d2 (MuJoCo's dead-band springs: no force
            # while the length is within [lo, hi], a linear spring to the nearer bound outside).
            c = harmonic_drive_curve(jp.k_f * mm.k_f[i])
            tendon.stiffness = [c.k1, 0.0, 0.0]
            for tag, k, d in (("k2", c.k2 - c.k1, c.d1), ("k3", c.k3 - c.k2, c.d2)):
                extra = spec.add_tendon(name=f"spring_{n}_{tag}")
                extra.wrap_joint(f"motor_{n}", 1.0)
                extra.wrap_joint(f"joint_{n}", -1.0)
                extra.stiffness = [k, 0.0, 0.0]
                extra.springlength = [-d, d]
        act = spec.add_actuator(name=f"tau_{n}", target=f"motor_{n}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-jp.tau_limit, jp.tau_limit]
        # Visual: the Gen3 mesh when fetched, else a capsule from the joint origin towards
        # the link's COM (dashboard only).
        com = np.array(link.com)
        if meshes is not None:
            _add_mesh_geom(spec, body, link.name, meshes[link.name])
        elif np.linalg.norm(com) > 1e-3:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.035, 0, 0],
                          fromto=[0, 0, 0, *(2 * com)], contype=0, conaffinity=0, group=1,
                          rgba=[0.6, 0.6, 0.65, 1])
        parent = body
    ee_pos, ee_quat = list(robot.ee_xyz), mat_to_quat(rpy_to_matrix(robot.ee_rpy))
    parent.add_site(name="ee", pos=ee_pos, quat=ee_quat, size=[0.01, 0, 0])
    pl = phys.payload
    if pl.mass > 0.0:
        payload = parent.add_body(name="payload", pos=ee_pos, quat=ee_quat)
        payload.explicitinertial = True
        payload.mass = pl.mass
        payload.ipos = list(pl.com)
        i_sphere = 0.4 * pl.mass * PAYLOAD_RADIUS**2
        payload.inertia = list(pl.inertia) if pl.inertia is not None else [i_sphere] * 3
        payload.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PAYLOAD_RADIUS, 0, 0], pos=list(pl.com),
                         contype=0, conaffinity=0, group=1, rgba=[0.9, 0.5, 0.1, 1])


# Ideal wheel: inertia of the sphere about the free (roller) axis. In the real wheel only
# the contact roller spins, at v / rho instead of v / R: one 50 g roller reflected to
# the wheel radius, 0.4 m_r R_w^2 = 1.15e-4 kg m^2 [D].
IDEAL_FREE_AXIS_INERTIA = 0.4 * 0.05 * 0.0759**2
# Near-massless drive body between the chassis and the sphere [D].
IDEAL_DRIVE_BODY_MASS = 1e-6
IDEAL_DRIVE_BODY_INERTIA = 1e-9


def _add_ideal_wheel(spec: mujoco.MjSpec, platform: mujoco.MjsBody, k: int, robot: RobotParams,
                     phys: Physics) -> None:
    """Exact Mecanum kinematics: a sphere of radius R_w on two hinges at the wheel centre.

    Rolling without slip, hub velocity v means sphere rates w = (-v_y, v_x)/R; the
    Mecanum constraint v . a = R w_wheel cos(alpha) (a = contact-roller axis) becomes
    w_wheel = sqrt(2) (n . w) with n = (-sin alpha, cos alpha, 0). So the sphere turns
    about n (driven hinge `wheel_<k>_drive`, joint transmission gear sqrt(2): actuator
    velocity = wheel spin rate) and freely about a (hinge `wheel_<k>_free`, the roller).
    The drive hinge carries the real wheel's spin inertia plus the drive's rotor inertia,
    reflected: 1/2 (I_s + J_d) w_wheel^2 = 1/2 * 2 (I_s + J_d) * dtheta_n^2 [D].

    This replaces the ball joint + site-to-refsite transmission of docs/robot.md §4: measured
    here, that transmission's gear drifts as the sphere turns (its rotation-vector
    Jacobian equals the angular velocity only near zero rotation), giving +-3 % twist
    error with the period of half a wheel turn. The two hinges are re-zeroed every tick
    by the plant (the sphere is round, so its orientation is irrelevant), which keeps
    the free axis in the ground plane.
    """
    pf = robot.platform
    name = WHEEL_NAMES[k]
    pos = list(pf.wheel_positions[k])
    alpha = pf.roller_angles[k]
    n_axis = [-math.sin(alpha), math.cos(alpha), 0.0]
    a_axis = [math.cos(alpha), math.sin(alpha), 0.0]
    drive = platform.add_body(name=f"wheel_{name}_hub", pos=pos)
    drive.explicitinertial = True
    drive.mass = IDEAL_DRIVE_BODY_MASS
    drive.inertia = [IDEAL_DRIVE_BODY_INERTIA] * 3
    drive.add_joint(name=f"wheel_{name}_drive", type=mujoco.mjtJoint.mjJNT_HINGE, axis=n_axis,
                    armature=2.0 * (pf.drive_armature + pf.wheel_spin_inertia))
    wheel = drive.add_body(name=f"wheel_{name}")
    wheel.explicitinertial = True
    wheel.mass = pf.wheel_mass
    wheel.inertia = [IDEAL_FREE_AXIS_INERTIA] * 3
    # Roller resistance: the free hinge turns at v / R for a contact velocity v along the free
    # direction, so a force f_v v + f_c sign(v) at the contact is a hinge damping f_v R^2 and a
    # frictionloss f_c R.
    R = pf.wheel_radius
    wheel.add_joint(name=f"wheel_{name}_free", type=mujoco.mjtJoint.mjJNT_HINGE, axis=a_axis,
                    damping=[phys.roller_viscous * R * R, 0.0, 0.0], frictionloss=phys.roller_coulomb * R)
    wheel.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[pf.wheel_radius * phys.mismatch.wheel_radius[k], 0, 0],
                   contype=_WHEEL_BITS[0], conaffinity=_WHEEL_BITS[1],
                   friction=[phys.floor_friction, 0.005, 0.0001], solref=list(SOLREF_CONTACT),
                   rgba=[0.15, 0.15, 0.15, 1])
    act = spec.add_actuator(name=f"wheel_{name}_vel", target=f"wheel_{name}_drive",
                            trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_velocity(kv=WHEEL_KV)
    act.gear = [math.sqrt(2.0), 0, 0, 0, 0, 0]


def _add_roller_wheel(spec: mujoco.MjSpec, platform: mujoco.MjsBody, k: int, robot: RobotParams,
                      phys: Physics, ellipsoid: tuple[float, float, float]) -> None:
    """Hub on a hinge about body +y, 12 passive rollers (ellipsoids on free hinges) [docs/robot.md §4]."""
    pf = robot.platform
    name = WHEEL_NAMES[k]
    alpha = pf.roller_angles[k]
    a_len, b, r_c = ellipsoid
    m_r = ROLLER_MASS
    I_r_axis, I_r_perp = 0.4 * m_r * b * b, 0.2 * m_r * (a_len * a_len + b * b)
    axis0 = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    # Orientation of the bottom roller: local x along its axis.
    x0, z0 = axis0, np.array([0.0, 0.0, 1.0])
    R0 = np.column_stack([x0, np.cross(z0, x0), z0])
    # Hub spin inertia = published wheel inertia minus the rollers' share about y [D].
    I_roll_y = 0.0
    rollers = []
    for j in range(N_ROLLERS):
        Ry = _rot_y(2 * math.pi * j / N_ROLLERS)
        Rj = Ry @ R0
        pj = Ry @ np.array([0.0, 0.0, -r_c])
        I_local = np.diag([I_r_axis, I_r_perp, I_r_perp])
        I_roll_y += (Rj @ I_local @ Rj.T)[1, 1] + m_r * (pj[0] ** 2 + pj[2] ** 2)
        rollers.append((pj, Rj))
    I_hub_y = pf.wheel_spin_inertia - I_roll_y
    if I_hub_y <= 0:
        raise ValueError(f"roller inertia {I_roll_y:.3g} exceeds the wheel spin inertia")
    wheel = platform.add_body(name=f"wheel_{name}", pos=list(pf.wheel_positions[k]))
    wheel.explicitinertial = True
    wheel.mass = pf.wheel_mass - N_ROLLERS * m_r
    it = pf.wheel_transverse_inertia
    wheel.inertia = [it, I_hub_y, it]
    wheel.add_joint(name=f"wheel_{name}_spin", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                    armature=pf.drive_armature)
    wheel.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.6 * r_c, 0.03, 0],
                   quat=mat_to_quat(rpy_to_matrix((math.pi / 2, 0, 0))), contype=0, conaffinity=0,
                   group=1, rgba=[0.3, 0.3, 0.3, 1])
    for j, (pj, Rj) in enumerate(rollers):
        roller = wheel.add_body(name=f"roller_{name}_{j}", pos=list(pj), quat=mat_to_quat(Rj))
        roller.explicitinertial = True
        roller.mass = m_r
        roller.inertia = [I_r_axis, I_r_perp, I_r_perp]
        roller.add_joint(name=f"roller_{name}_{j}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0])
        roller.add_geom(type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[a_len, b, b],
                        contype=_WHEEL_BITS[0], conaffinity=_WHEEL_BITS[1],
                        friction=[phys.floor_friction, 0.005, 0.0001], solref=list(SOLREF_CONTACT),
                        rgba=[0.15, 0.15, 0.15, 1])
    act = spec.add_actuator(name=f"wheel_{name}_vel", target=f"wheel_{name}_spin",
                            trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_velocity(kv=WHEEL_KV)


def build_spec(wheels: Wheels = "ideal", physics: Physics | None = None,
               robot: RobotParams = ROBOT, visual_meshes: bool | None = None) -> mujoco.MjSpec:
    """Generate the WMM MjSpec from the parameter table.

    Args:
        wheels: "ideal" (sphere on two hinges, exact Mecanum kinematics) or "rollers"
            (12 passive rollers per wheel).
        physics: payload, mismatch scale factors and floor friction (None = nominal).
        robot: the parameter table.
        visual_meshes: draw the Gen3 base and links with Kinova's meshes instead of the
            capsules (visual only: masses, inertias and states are the same). None: when
            `wmm meshes fetch` has put them in place (vdc_core.meshes.available()); True
            without them is an error.
    """
    physics = Physics() if physics is None else physics
    meshes = None if visual_meshes is False else available()
    if visual_meshes and meshes is None:
        raise ValueError(f"visual_meshes=True but no Gen3 meshes in {mesh_dir()} (wmm meshes fetch)")
    if wheels not in ("ideal", "rollers"):
        raise ValueError(f"wheels must be 'ideal' or 'rollers', got {wheels!r}")
    pf = robot.platform
    spec = mujoco.MjSpec()
    spec.modelname = f"wmm_{wheels}"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.fusestatic = False
    spec.compiler.degree = False  # joint ranges in radians (MJCF default is degrees)
    spec.option.timestep = PLANT_DT
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Solver tolerance 1e-6 (MuJoCo default 1e-8). Measured in the closed loop of the
    # eq. (87) trajectory: the default spends a second Newton iteration on most substeps,
    # so one tick costs 326 us. With 1e-6 it costs 156 us, and the tracking error is
    # unchanged to 1e-7 rad. The plant tests hold at the tighter tolerance too.
    spec.option.tolerance = 1e-6
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            contype=_FLOOR_BITS[0], conaffinity=_FLOOR_BITS[1],
                            friction=[phys_floor(physics), 0.005, 0.0001], solref=list(SOLREF_CONTACT),
                            rgba=[0.8, 0.8, 0.8, 1])
    # Platform: body frame = Pc at axle height.
    platform = spec.worldbody.add_body(name="platform", pos=[0.0, 0.0, pf.wheel_radius])
    platform.add_freejoint(name="platform_free")
    inertia = platform_body_inertia(robot)
    scale = physics.mismatch.platform_mass
    platform.explicitinertial = True
    platform.mass = float(inertia.mass) * scale
    platform.ipos = list(np.asarray(inertia.lever))
    I = np.asarray(inertia.inertia) * scale
    platform.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    box = pf.chassis_box
    platform.add_geom(name="chassis", type=mujoco.mjtGeom.mjGEOM_BOX, size=[box[0] / 2, box[1] / 2, box[2] / 2],
                      pos=[0.0, 0.0, pf.com_height - pf.wheel_radius], contype=0, conaffinity=0, group=1,
                      rgba=[0.85, 0.75, 0.2, 1])
    platform.add_site(name="Pc")
    # Arm base P_p: massless welded body carrying the F/T site (base_link's inertia is
    # in the platform body, as in the controller model).
    pp = platform.add_body(name="Pp", pos=list(pf.arm_mount), quat=mat_to_quat(rpy_to_matrix(robot.arm_base.rpy)))
    pp.add_site(name="Pp")
    if meshes is not None:
        _add_mesh_geom(spec, pp, robot.arm_base.name, meshes[robot.arm_base.name])
    else:
        pp.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.045, 0.078, 0], pos=[0, 0, 0.078],
                    contype=0, conaffinity=0, group=1, rgba=[0.6, 0.6, 0.65, 1])
    _add_arm(spec, pp, robot, physics, meshes)
    if wheels == "ideal":
        for k in range(4):
            _add_ideal_wheel(spec, platform, k, robot, physics)
    else:
        if any(r != 1.0 for r in physics.mismatch.wheel_radius):
            raise ValueError("mismatch.wheel_radius applies to the ideal wheels only")
        if physics.roller_viscous or physics.roller_coulomb:
            # a damped 12-roller wheel took less drive power than a free one (measured): its
            # contacts slip, so the resistance is not a force along the free direction there
            raise ValueError("floor.roller_viscous / roller_coulomb apply to the ideal wheels only")
        ellipsoid = roller_ellipsoid(robot)
        for k in range(4):
            _add_roller_wheel(spec, platform, k, robot, physics, ellipsoid)
    spec.add_sensor(name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="Pp")
    spec.add_sensor(name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="Pp")
    return spec


def phys_floor(physics: Physics) -> float:
    """Floor friction coefficient, validated."""
    if not physics.floor_friction > 0.0:
        raise ValueError(f"floor_friction must be > 0, got {physics.floor_friction}")
    return physics.floor_friction


def build_model(wheels: Wheels = "ideal", physics: Physics | None = None,
                robot: RobotParams = ROBOT, visual_meshes: bool | None = None) -> tuple[mujoco.MjModel, PlantIndex]:
    """Compile the model and resolve the addresses the plant needs (`visual_meshes`: as build_spec)."""
    physics = Physics() if physics is None else physics
    m = build_spec(wheels, physics, robot, visual_meshes).compile()

    def jid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    def aid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    def sid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)

    n = robot.dof_arm
    qj = [jid(f"joint_{i + 1}") for i in range(n)]
    pj = [jid(f"motor_{i + 1}") for i in range(n)]
    fj = jid("platform_free")
    wj = [jid(f"wheel_{w}_spin") for w in WHEEL_NAMES] if wheels == "rollers" else []
    bj = [[jid(f"wheel_{w}_drive"), jid(f"wheel_{w}_free")] for w in WHEEL_NAMES] if wheels == "ideal" else []
    return m, PlantIndex(
        free_qpos=int(m.jnt_qposadr[fj]), free_dof=int(m.jnt_dofadr[fj]),
        q_qpos=m.jnt_qposadr[qj].copy(), q_dof=m.jnt_dofadr[qj].copy(),
        phi_qpos=m.jnt_qposadr[pj].copy(), phi_dof=m.jnt_dofadr[pj].copy(),
        arm_act=np.array([aid(f"tau_{i + 1}") for i in range(n)]),
        wheel_act=np.array([aid(f"wheel_{w}_vel") for w in WHEEL_NAMES]),
        wheel_qpos=m.jnt_qposadr[wj].copy() if wj else np.zeros(0, int),
        wheel_dof=m.jnt_dofadr[wj].copy() if wj else np.zeros(0, int),
        ball_qpos=m.jnt_qposadr[np.array(bj)].copy() if bj else np.zeros((0, 2), int),
        ee_site=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee"),
        pp_site=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "Pp"),
        bracelet_body=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.arm_links[-1].name),
        ft_force_adr=int(m.sensor_adr[sid("ft_force")]), ft_torque_adr=int(m.sensor_adr[sid("ft_torque")]),
        k_f=np.array([j.k_f * s for j, s in zip(robot.arm_joints, physics.mismatch.k_f, strict=True)]),
        tau_limit=np.array([j.tau_limit for j in robot.arm_joints]),
        spring_curves=(tuple(harmonic_drive_curve(j.k_f * s) for j, s in
                             zip(robot.arm_joints, physics.mismatch.k_f, strict=True))
                       if physics.springs == "harmonic_drive" else ()),
    )
