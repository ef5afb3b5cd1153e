"""What a scenario may change in the plant's physics (payload, mismatch, floor).

These frozen dataclasses are the inputs of the model builder (`plant_sim.mjcf`); the
scenario file (`plant_sim.scenario`) fills them. The nominal values reproduce the
parameter table `vdc_core.robot_params` exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_ARM = 7

# Default floor friction coefficient (Coulomb, sliding). Rubber on dry concrete is
# about 0.6-0.85 (Engineering ToolBox, "Friction and friction coefficients"); the
# Ridgeback's rollers are polyurethane. Not in the parameter table: a plant choice [D].
FLOOR_FRICTION = 0.8


@dataclass(frozen=True)
class Payload:
    """A rigid payload fixed to the EE frame.

    Attributes:
        mass: payload mass [kg] (0 = none).
        com: centre of mass in the EE frame [m], shape (3,).
        inertia: (ixx, iyy, izz) about the COM, EE axes [kg m^2]; None = a solid
            sphere of radius `PAYLOAD_RADIUS` (2/5 m r^2).
    """

    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float] | None = None


# Default payload radius for the sphere inertia estimate: a 10 cm object [D].
PAYLOAD_RADIUS = 0.05


@dataclass(frozen=True)
class Mismatch:
    """Plant-vs-nominal scale factors (1.0 = the table's value), per arm link/joint.

    Attributes:
        link_mass: scale of each link's mass, shape (7,).
        link_inertia: scale of each link's rotational inertia about its COM, (7,).
        k_f: scale of each joint's series-elastic stiffness, (7,).
        rotor_inertia: scale of each rotor inertia B, (7,).
        viscous_friction: scale of f_vq and f_vphi, (7,).
        coulomb_friction: scale of f_cq and f_cphi, (7,).
        platform_mass: scale of the chassis mass and inertia (scalar).
        link_com_offset: shift of each link's centre of mass, link axes [m], (7, 3).
        wheel_radius: scale of each wheel's rolling radius, fl, fr, bl, br, (4,)
            (ideal wheels only; the odometry keeps the nominal radius).
    """

    link_mass: tuple[float, ...] = (1.0,) * N_ARM
    link_inertia: tuple[float, ...] = (1.0,) * N_ARM
    k_f: tuple[float, ...] = (1.0,) * N_ARM
    rotor_inertia: tuple[float, ...] = (1.0,) * N_ARM
    viscous_friction: tuple[float, ...] = (1.0,) * N_ARM
    coulomb_friction: tuple[float, ...] = (1.0,) * N_ARM
    platform_mass: float = 1.0
    link_com_offset: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),) * N_ARM
    wheel_radius: tuple[float, ...] = (1.0,) * 4


# Joint spring models (scenario key [springs] model, plant_sim/scenario.py).
#   "linear": tau_t = k_f (phi - q), the paper's model (the default).
#   "harmonic_drive": the three-slope torque-torsion curve of the Harmonic Drive catalogues
#       (`spring_torque`), with K3 = the table's k_f times the scenario's k_f factor.
SPRING_MODELS = ("linear", "harmonic_drive")

# The catalogues' three-slope curve: slope K1 for |torque| up to T1, K2 up to T2, K3 above
# (Harmonic Drive LLC, "CSF & CSG Series" catalogue, Engineering data, Torsional stiffness,
# figure 11 and tables 41-43; the torsion angle, Harmonic Drive AG CHA series manual
# 1018854 12/2015, section 4.2, equations 68.1-68.4). The shape here is one complete row:
# size 14, ratio 1:50 (Harmonic Drive RSF-B mini series manual, section 1-8 "Torsional
# stiffness", RSF-14B, 1:50; its K1, K2, T1, T2 are the CSF catalogue's table 42, size 14):
# T1 = 2.0 N m, K1 = 0.34e4 N m/rad, theta1 = 5.8e-4 rad, T2 = 6.9 N m, K2 = 0.47e4 N m/rad,
# theta2 = 16e-4 rad, K3 = 0.57e4 N m/rad (the angles below are T1 / K1 and T1 / K1 + (T2 - T1)
# / K2, which the table prints rounded). Scaled to a Gen3 actuator: K3 = its k_f
# (docs/robot.md §1.4), K1 and K2 in the catalogue's ratio to K3, and the breakpoints at the
# catalogue's torsion angles theta1, theta2 (the angle at T1 is 4.9-5.8e-4 rad for every
# size 14-32 of table 42, so an angle, not a torque, carries over between sizes).
HD_T1, HD_K1, HD_T2, HD_K2, HD_K3 = 2.0, 0.34e4, 6.9, 0.47e4, 0.57e4  # [N m], [N m/rad]
HD_K1_OVER_K3 = HD_K1 / HD_K3
HD_K2_OVER_K3 = HD_K2 / HD_K3
HD_THETA1 = HD_T1 / HD_K1  # 5.9e-4 rad (printed 5.8e-4)
HD_THETA2 = HD_THETA1 + (HD_T2 - HD_T1) / HD_K2  # 16.3e-4 rad (printed 16e-4)


@dataclass(frozen=True)
class SpringCurve:
    """One joint's torque-torsion curve, odd in the deflection delta = phi - q [rad]:
    slope k1 for |delta| <= d1, k2 for d1 < |delta| <= d2, k3 beyond [N m/rad]."""

    k1: float
    k2: float
    k3: float
    d1: float
    d2: float

    @property
    def t1(self) -> float:
        """Torque at the first breakpoint [N m] (the catalogues' T1)."""
        return self.k1 * self.d1

    @property
    def t2(self) -> float:
        """Torque at the second breakpoint [N m] (the catalogues' T2)."""
        return self.t1 + self.k2 * (self.d2 - self.d1)


def harmonic_drive_curve(k3: float) -> SpringCurve:
    """The catalogue shape (HD_*) with high-torque slope k3 [N m/rad]."""
    return SpringCurve(k1=HD_K1_OVER_K3 * k3, k2=HD_K2_OVER_K3 * k3, k3=k3, d1=HD_THETA1, d2=HD_THETA2)


def spring_torque(c: SpringCurve, delta: np.ndarray | float) -> np.ndarray:
    """tau_t(delta) [N m]: k1 delta + (k2 - k1) dz(delta, d1) + (k3 - k2) dz(delta, d2), with
    dz(x, d) = x - clip(x, -d, d) (what MuJoCo's dead-band tendon springs add up to)."""
    x = np.asarray(delta, dtype=float)
    return (c.k1 * x + (c.k2 - c.k1) * (x - np.clip(x, -c.d1, c.d1))
            + (c.k3 - c.k2) * (x - np.clip(x, -c.d2, c.d2)))


def spring_deflection(c: SpringCurve, tau: np.ndarray | float) -> np.ndarray:
    """The inverse, delta(tau_t) [rad]: the catalogues' torsion angle (CHA manual eqs.
    68.1-68.4: T / K1 up to T1, T1 / K1 + (T - T1) / K2 up to T2, then + (T - T2) / K3)."""
    t = np.asarray(tau, dtype=float)
    a = np.abs(t)
    phi = np.where(a <= c.t1, a / c.k1,
                   np.where(a <= c.t2, c.d1 + (a - c.t1) / c.k2, c.d2 + (a - c.t2) / c.k3))
    return np.sign(t) * phi


@dataclass(frozen=True)
class Physics:
    """Everything that changes the compiled MuJoCo model."""

    payload: Payload = Payload()
    mismatch: Mismatch = Mismatch()
    floor_friction: float = FLOOR_FRICTION
    springs: str = "linear"  # one of SPRING_MODELS
    # The rollers' bearing resistance, as the force along each contact's free direction
    # (perpendicular to the contact roller's axis): viscous [N s/m] and Coulomb [N]. 0: the
    # nominal rollers turn freely. The law's theta_c (eq. 45) estimates exactly these. Ideal
    # wheels only (plant_sim/mjcf.py).
    roller_viscous: float = 0.0
    roller_coulomb: float = 0.0
