"""What a scenario may change in the plant's physics (payload, mismatch, floor).

These frozen dataclasses are the inputs of the model builder (`plant_sim.mjcf`); the
scenario file (`plant_sim.scenario`) fills them. The nominal values reproduce the
parameter table `vdc_core.robot_params` exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class Physics:
    """Everything that changes the compiled MuJoCo model."""

    payload: Payload = Payload()
    mismatch: Mismatch = Mismatch()
    floor_friction: float = FLOOR_FRICTION
