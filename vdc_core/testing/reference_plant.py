"""A small pinocchio-based plant: the flexible-joint arm on a velocity-driven platform.

For oracles, the single-process demo and fast experiments, not for the product (the
MuJoCo plant in `plant_sim` has contact, rollers, sensors and noise). Model:

* Platform: ideal Mecanum rolling; each wheel's rate follows its velocity command
  through a first-order servo (time constant `wheel_tau`); the body twist is eq. (2).
* Arm: rigid links (pinocchio, the arm's true inertias, optionally scaled) on the
  moving deck, link dynamics M q'' + h = tau_t - tau_fq - external, with the base
  motion prescribed by the platform.
* Series-elastic joints (eq. 10): tau_t = k_f (phi - q), B phi'' = tau - tau_t - tau_fphi,
  friction viscous + smoothed Coulomb (tanh, 0.01 rad/s) on both sides.
* Semi-implicit Euler with `substeps` per control tick (the stiff wrist mode needs
  dt_sub < 2 / omega_max ~ 0.5 ms).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from vdc_core.mecanum import forward_matrix
from vdc_core.model import ChainModel, gen3_chain, pin_chain
from vdc_core.platform import planar_twist
from vdc_core.robot_params import CONTROL_DT, PLATFORM, Q_PAPER0, PlatformParams
from vdc_core.signals import ArmMeasurement, PlatformMeasurement


@dataclass
class RefPlantState:
    """t [s], pose (3), wheel_angle (4), wheel_rate (4), q, dq, phi, dphi (n)."""

    t: float
    pose: np.ndarray
    wheel_angle: np.ndarray
    wheel_rate: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddq: np.ndarray = field(default_factory=lambda: np.zeros(7))
    base_acc: np.ndarray = field(default_factory=lambda: np.zeros(6))


class ReferencePlant:
    """Flexible-joint arm on an ideal Mecanum platform, simulated with pinocchio.

    Args:
        chain: the true arm (inertias may differ from the controller's nominal).
        platform: platform geometry.
        substeps: integration substeps per control tick.
        wheel_tau: wheel servo time constant [s].
        friction: scale of the table's friction values (0 = frictionless).
    """

    def __init__(self, chain: ChainModel | None = None, platform: PlatformParams = PLATFORM, dt: float = CONTROL_DT,
                 substeps: int = 10, wheel_tau: float = 0.02, friction: float = 1.0):
        self.chain = chain or gen3_chain()
        self.platform = platform
        self.dt, self.substeps, self.wheel_tau = dt, substeps, wheel_tau
        self.model = pin_chain(self.chain, pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        self.F = forward_matrix(platform)
        self.fr = friction
        self.mount = platform.arm_mount
        self._qq = np.zeros(7 + self.chain.n)  # free-flyer q at the identity, then the arm
        self._qq[6] = 1.0
        self._chain_data = self.chain.pin_model.createData()

    def reset(self, q0=None, pose0=None) -> RefPlantState:
        """At rest; motor side pre-loaded so the arm starts in static equilibrium."""
        q = np.array(Q_PAPER0 if q0 is None else q0, dtype=float)
        g = self._bias(q, np.zeros_like(q), np.zeros(6), np.zeros(6))
        phi = q + g / self.chain.k_f
        n = q.size
        self.state = RefPlantState(0.0, np.zeros(3) if pose0 is None else np.asarray(pose0, float), np.zeros(4),
                                   np.zeros(4), q, np.zeros(n), phi, np.zeros(n), np.zeros(n), np.zeros(6))
        return self.state

    def _bias(self, q, dq, V_base, A_base) -> np.ndarray:
        """Link-side torques for zero joint acceleration (gravity, Coriolis, base motion)."""
        self._qq[7:] = q
        return pin.rnea(self.model, self.data, self._qq, np.concatenate([V_base, dq]),
                        np.concatenate([A_base, np.zeros_like(q)]))[6:]

    def base_twist(self, wheel_rate: np.ndarray) -> np.ndarray:
        """^Pp V of the arm base (6,) from the wheel rates (ideal rolling, eq. 2)."""
        V_pc = planar_twist(self.F @ wheel_rate)
        (w0, w1, w2), (m0, m1, m2) = V_pc[3:], self.mount  # w x mount as np.cross forms it, without its overhead
        v = V_pc[:3] + np.array([w1 * m2 - w2 * m1, w2 * m0 - w0 * m2, w0 * m1 - w1 * m0])
        return np.concatenate([v, V_pc[3:]])

    def _derivatives(self, q, dq, phi, dphi, w, tau, wheel_cmd, f_ext_ee=None):
        """ddq, ddphi, dw, base twist and base acceleration at one instant (eqs. 10, 2)."""
        ch = self.chain
        dw = (wheel_cmd - w) / self.wheel_tau
        V_b = self.base_twist(w)
        A_b = self.base_twist(dw)  # d/dt of ^Pp V: a constant, linear map of the wheel rates
        tau_t = ch.k_f * (phi - q)  # eq. (10b)
        f_q = self.fr * (ch.f_vq * dq + ch.f_cq * np.tanh(dq / 0.01))
        f_p = self.fr * (ch.f_vphi * dphi + ch.f_cphi * np.tanh(dphi / 0.01))
        bias = self._bias(q, dq, V_b, A_b)
        if f_ext_ee is not None:
            bias = bias - self._ee_jacobian(q).T @ f_ext_ee
        M = pin.crba(self.model, self.data, self._qq)[6:, 6:]  # _bias set _qq to q
        ddq = np.linalg.solve(M, tau_t - f_q - bias)  # link side, eq. (10a)
        ddphi = (tau - tau_t - f_p) / ch.rotor_inertia  # motor side, eq. (10c)
        return ddq, ddphi, dw, V_b, A_b

    def step(self, tau: np.ndarray, wheel_cmd: np.ndarray, f_ext_ee: np.ndarray | None = None) -> RefPlantState:
        """Advance one control tick with motor torques tau (n,) and wheel commands (4,)."""
        s, h = self.state, self.dt / self.substeps
        q, dq, phi, dphi = s.q.copy(), s.dq.copy(), s.phi.copy(), s.dphi.copy()
        w, ang, pose = s.wheel_rate.copy(), s.wheel_angle.copy(), s.pose.copy()
        for _ in range(self.substeps):
            ddq, ddphi, dw, _, A_b = self._derivatives(q, dq, phi, dphi, w, tau, wheel_cmd, f_ext_ee)
            dq, dphi, w = dq + h * ddq, dphi + h * ddphi, w + h * dw
            q, phi, ang = q + h * dq, phi + h * dphi, ang + h * w
            xi = self.F @ w
            c, s_ = np.cos(pose[2]), np.sin(pose[2])
            pose = pose + h * np.array([c * xi[0] - s_ * xi[1], s_ * xi[0] + c * xi[1], xi[2]])
        self.state = RefPlantState(s.t + self.dt, pose, ang, w, q, dq, phi, dphi, ddq, A_b)
        return self.state

    def accelerations(self, tau: np.ndarray, wheel_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True ddq (n,), base twist ^Pp V and its derivative (6,) at the current state
        under the given commands (what the first substep of `step` integrates)."""
        s = self.state
        ddq, _, _, V_b, A_b = self._derivatives(s.q, s.dq, s.phi, s.dphi, s.wheel_rate, tau, wheel_cmd)
        return ddq, V_b, A_b

    def _ee_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Linear EE Jacobian of the arm in P_p axes (3, n)."""
        J = pin.computeFrameJacobian(self.chain.pin_model, self._chain_data, q, self.chain.ee_frame,
                                     pin.LOCAL_WORLD_ALIGNED)
        return J[:3]

    # --- measurements in the controllers' types ------------------------------------
    def arm_measurement(self) -> ArmMeasurement:
        s = self.state
        return ArmMeasurement(q=s.q.copy(), dq=s.dq.copy(), phi=s.phi.copy(), dphi=s.dphi.copy())

    def platform_measurement(self) -> PlatformMeasurement:
        s = self.state
        return PlatformMeasurement(t=s.t, pose=s.pose.copy(), twist=self.F @ s.wheel_rate,
                                   wheel_angle=s.wheel_angle.copy(), wheel_rate=s.wheel_rate.copy(),
                                   q=s.q.copy(), dq=s.dq.copy())
