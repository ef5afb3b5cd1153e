"""Controller-side robot model, built with pinocchio from `vdc_core.robot_params`.

Two views of the same table:

* `ChainModel`: the arm as the VDC arm controller sees it, a serial chain of revolute
  joints about local +z rooted at the cutting point P_p, with the constant joint
  placements (the frames T_i of the paper), the nominal dynamic parameters of every
  link and of the EE, and a fixed-base pinocchio model for kinematics.
* `build_wmm_model`: the whole wheeled mobile manipulator for pinocchio (planar root
  joint x, y, yaw moving frame Pc; the arm on the deck at P_p; the EE frame), used by
  the task level (Jacobian J of eq. 7), by oracles and by the plant-consistency tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from vdc_core.robot_params import (
    ROBOT,
    LinkParams,
    RobotParams,
    inertia_matrix,
    rpy_to_matrix,
)

N_THETA = 10  # standard dynamic parameters per rigid body (docs/design.md §1.2)
# The platform's flat estimates: Pc and the four wheels (N_THETA each), the wheel joints'
# theta_A (4 x 3: inertia, viscous, Coulomb; eq. 46), the contacts' theta_c (4 x 2; eq. 45).
PLATFORM_O_A = 5 * N_THETA
PLATFORM_O_C = PLATFORM_O_A + 12
N_PLATFORM_THETA = PLATFORM_O_C + 8


def link_inertia(link: LinkParams) -> pin.Inertia:
    """pinocchio spatial inertia of a link about its own frame origin."""
    return pin.Inertia(link.mass, np.array(link.com), inertia_matrix(link.inertia))


def dynamic_parameters(inertia: pin.Inertia) -> np.ndarray:
    """The 10 dynamic parameters (m, m c, I_o: xx, xy, yy, xz, yz, zz), shape (10,)."""
    return np.asarray(inertia.toDynamicParameters(), dtype=float).copy()


@dataclass(frozen=True)
class ChainModel:
    """A serial chain of n revolute-z joints rooted at P_p.

    Attributes:
        R_parent_T: rotation of T_i in B_{i-1} (B_0 = P_p), shape (n, 3, 3).
        p_parent_T: origin of T_i in B_{i-1} [m], shape (n, 3).
        R_last_ee, p_last_ee: EE frame in B_n, shapes (3, 3), (3,).
        theta_links: nominal dynamic parameters of link i in B_i, shape (n, 10).
        theta_ee: nominal dynamic parameters of the EE body in the EE frame, (10,).
        k_f, rotor_inertia, f_vq, f_cq, f_vphi, f_cphi: joint parameters, shape (n,).
        tau_limit, dq_limit, q_limit: saturation and limits, shape (n,).
        gravity_root: gravity acceleration in P_p [m/s^2], shape (3,) (flat floor:
            P_p's z axis is vertical, so this is constant).
        pin_model: fixed-base pinocchio model of the chain, universe = P_p.
        ee_frame: frame id of the EE in `pin_model`.
    """

    R_parent_T: np.ndarray
    p_parent_T: np.ndarray
    R_last_ee: np.ndarray
    p_last_ee: np.ndarray
    theta_links: np.ndarray
    theta_ee: np.ndarray
    k_f: np.ndarray
    rotor_inertia: np.ndarray
    f_vq: np.ndarray
    f_cq: np.ndarray
    f_vphi: np.ndarray
    f_cphi: np.ndarray
    tau_limit: np.ndarray
    dq_limit: np.ndarray
    q_limit: np.ndarray
    gravity_root: np.ndarray
    pin_model: pin.Model
    ee_frame: int

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.R_parent_T.shape[0]


def _pin_chain(R: np.ndarray, p: np.ndarray, theta: np.ndarray, R_ee: np.ndarray,
               p_ee: np.ndarray, root: pin.JointModel | None = None) -> tuple[pin.Model, int]:
    model = pin.Model()
    parent = 0
    if root is not None:
        parent = model.addJoint(0, root, pin.SE3.Identity(), "root")
    for i in range(R.shape[0]):
        parent = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(R[i], p[i]), f"joint_{i + 1}")
        model.appendBodyToJoint(parent, pin.Inertia.FromDynamicParameters(theta[i]), pin.SE3.Identity())
    ee = model.addFrame(pin.Frame("ee", parent, 0, pin.SE3(R_ee, p_ee), pin.FrameType.OP_FRAME))
    return model, ee


def pin_chain(chain: ChainModel, root: pin.JointModel | None = None) -> pin.Model:
    """pinocchio model of the chain with an optional root joint at P_p (e.g. free-flyer).

    The EE body inertia is attached to the last joint, so RNEA of this model is the
    oracle for the VDC backward pass (EE + links).
    """
    model, _ = _pin_chain(chain.R_parent_T, chain.p_parent_T, chain.theta_links,
                          chain.R_last_ee, chain.p_last_ee, root)
    if chain.theta_ee[0] > 0.0:  # a massless EE would give pinocchio a NaN COM
        ee_inertia = pin.Inertia.FromDynamicParameters(chain.theta_ee)
        model.appendBodyToJoint(model.njoints - 1, ee_inertia, pin.SE3(chain.R_last_ee, chain.p_last_ee))
    return model


def gen3_chain(robot: RobotParams = ROBOT, ee_theta: np.ndarray | None = None) -> ChainModel:
    """The Gen3 7-DoF chain from the parameter table.

    Args:
        robot: the parameter table.
        ee_theta: nominal EE dynamic parameters (payload, gripper); zero by default
            (the Gen3 end_effector_link is massless in the URDF).
    """
    R = np.stack([rpy_to_matrix(link.rpy) for link in robot.arm_links])
    p = np.array([link.xyz for link in robot.arm_links], dtype=float)
    theta = np.stack([dynamic_parameters(link_inertia(link)) for link in robot.arm_links])
    R_ee, p_ee = rpy_to_matrix(robot.ee_rpy), np.array(robot.ee_xyz, dtype=float)
    joints = robot.arm_joints
    model, ee = _pin_chain(R, p, theta, R_ee, p_ee)
    return ChainModel(
        R_parent_T=R, p_parent_T=p, R_last_ee=R_ee, p_last_ee=p_ee, theta_links=theta,
        theta_ee=np.zeros(N_THETA) if ee_theta is None else np.asarray(ee_theta, float),
        k_f=np.array([j.k_f for j in joints]), rotor_inertia=np.array([j.rotor_inertia for j in joints]),
        f_vq=np.array([j.f_vq for j in joints]), f_cq=np.array([j.f_cq for j in joints]),
        f_vphi=np.array([j.f_vphi for j in joints]), f_cphi=np.array([j.f_cphi for j in joints]),
        tau_limit=np.array([j.tau_limit for j in joints]), dq_limit=np.array([j.dq_limit for j in joints]),
        q_limit=np.array([j.q_limit for j in joints]),
        gravity_root=np.array([0.0, 0.0, -9.81]), pin_model=model, ee_frame=ee,
    )


def random_chain(n: int, seed: int = 0) -> ChainModel:
    """A random serial chain of n revolute joints with plausible link inertias.

    Used by the scaling benchmark and by property tests; lengths 0.1-0.3 m, masses
    0.5-2 kg, random axes orientation per joint.
    """
    rng = np.random.default_rng(seed)
    R = np.stack([pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3)) for _ in range(n)])
    p = rng.uniform(-0.15, 0.15, (n, 3))
    theta = np.empty((n, N_THETA))
    for i in range(n):
        mass = rng.uniform(0.5, 2.0)
        com = rng.uniform(-0.05, 0.05, 3)
        d = rng.uniform(1e-3, 1e-2, 3)
        theta[i] = dynamic_parameters(pin.Inertia(mass, com, np.diag(d)))
    R_ee, p_ee = np.eye(3), np.array([0.0, 0.0, 0.05])
    model, ee = _pin_chain(R, p, theta, R_ee, p_ee)
    one = np.ones(n)
    return ChainModel(
        R_parent_T=R, p_parent_T=p, R_last_ee=R_ee, p_last_ee=p_ee, theta_links=theta,
        theta_ee=dynamic_parameters(pin.Inertia(0.3, np.array([0, 0, 0.02]), np.diag([1e-4] * 3))),
        k_f=1e4 * one, rotor_inertia=0.3 * one, f_vq=1.0 * one, f_cq=0.2 * one, f_vphi=1.0 * one,
        f_cphi=0.2 * one, tau_limit=100.0 * one, dq_limit=2.0 * one, q_limit=np.inf * one,
        gravity_root=np.array([0.0, 0.0, -9.81]), pin_model=model, ee_frame=ee,
    )


@dataclass(frozen=True)
class WmmModel:
    """The whole WMM in pinocchio: q = [x, y, cos yaw, sin yaw, q_arm(7)], v = [vx, vy, wz (body), dq_arm].

    Attributes:
        model: pinocchio model (planar root at height R_w, so the root frame is Pc).
        ee_frame: frame id of the EE.
        pp_frame: frame id of P_p (arm base) on the platform body.
    """

    model: pin.Model
    ee_frame: int
    pp_frame: int

    @staticmethod
    def q_of(x: float, y: float, yaw: float, q_arm: np.ndarray) -> np.ndarray:
        """pinocchio configuration from the platform pose and the arm joints."""
        return np.concatenate([[x, y, np.cos(yaw), np.sin(yaw)], q_arm])


def platform_body_inertia(robot: RobotParams = ROBOT) -> pin.Inertia:
    """Chassis inertia about Pc (wheels excluded, Gen3 base_link included).

    The published inertia is the rigid total about the COM [R]; we keep it for the
    chassis (wheel share is < 3 %) and put the COM at the chassis box centre [D].
    """
    pf = robot.platform
    com = np.array([0.0, 0.0, pf.com_height - pf.wheel_radius])
    chassis = pin.Inertia(pf.body_mass, com, np.diag(pf.inertia_com))
    base = robot.arm_base
    base_in_pc = pin.SE3(rpy_to_matrix(base.rpy), pf.arm_mount).act(link_inertia(base))
    return chassis + base_in_pc


def wheel_inertia(robot: RobotParams = ROBOT) -> pin.Inertia:
    """One wheel about its centre, in a frame whose z axis is the spin axis."""
    pf = robot.platform
    it = pf.wheel_transverse_inertia
    return pin.Inertia(pf.wheel_mass, np.zeros(3), np.diag([it, it, pf.wheel_spin_inertia]))


def build_wmm_model(robot: RobotParams = ROBOT, with_wheels_mass: bool = True) -> WmmModel:
    """pinocchio model of the WMM (wheels lumped into the platform body as rigid masses)."""
    pf = robot.platform
    model = pin.Model()
    root = model.addJoint(0, pin.JointModelPlanar(), pin.SE3(np.eye(3), np.array([0, 0, pf.wheel_radius])), "platform")
    body = platform_body_inertia(robot)
    if with_wheels_mass:
        R_pc_a = rpy_to_matrix((-np.pi / 2, 0.0, 0.0))
        for p_w in pf.wheel_positions:
            body = body + pin.SE3(R_pc_a, p_w).act(wheel_inertia(robot))
    model.appendBodyToJoint(root, body, pin.SE3.Identity())
    pp = model.addFrame(pin.Frame("Pp", root, 0, pin.SE3(np.eye(3), pf.arm_mount), pin.FrameType.OP_FRAME))
    chain = gen3_chain(robot)
    parent = root
    for i in range(chain.n):
        placement = pin.SE3(np.eye(3), pf.arm_mount) if i == 0 else pin.SE3.Identity()
        placement = placement * pin.SE3(chain.R_parent_T[i], chain.p_parent_T[i])
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint_{i + 1}")
        model.appendBodyToJoint(parent, pin.Inertia.FromDynamicParameters(chain.theta_links[i]), pin.SE3.Identity())
    ee = model.addFrame(pin.Frame("ee", parent, 0, pin.SE3(chain.R_last_ee, chain.p_last_ee), pin.FrameType.OP_FRAME))
    return WmmModel(model=model, ee_frame=ee, pp_frame=pp)
