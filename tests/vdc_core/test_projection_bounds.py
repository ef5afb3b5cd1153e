"""The projection bounds (Definition 2, eqs. 27-28) contain the plant's true parameters.

Inequality (28), and with it the law's stability argument, holds for every constant P_c
inside [a, b]: a bound that excludes the truth leaves the estimate nowhere to converge and
pins it there once it gets near. Every shipped scenario's plant (the table times its
mismatch factors, plant_sim/mjcf.py) must therefore lie inside the bounds the law is built
with (vdc_core/arm.py: make_arm_params, vdc_core/platform.py: make_platform_params). The
first moments m c of realistic's links 2, 3, 4, 6 and 7, whose centres of mass the
scenario moves by 1-2 cm, were outside before docs/decisions.md 39.
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

import scenarios
from plant_sim.physics import PAYLOAD_RADIUS
from plant_sim.scenario import load_scenario
from vdc_core.arm import COM_MARGIN, make_arm_params
from vdc_core.model import (
    PLATFORM_O_A,
    PLATFORM_O_C,
    dynamic_parameters,
    gen3_chain,
    inertia_matrix,
    platform_body_inertia,
)
from vdc_core.platform import make_platform_params
from vdc_core.robot_params import ROBOT

ARM = make_arm_params(gen3_chain())
PLATFORM = make_platform_params(ROBOT)


def _true_arm(physics) -> tuple[np.ndarray, np.ndarray]:
    """The plant's arm parameters in the law's layout (ThetaLayout), and which are known
    (False: the stiffness of non-linear springs, which has no single value)."""
    mm, n = physics.mismatch, ROBOT.dof_arm
    links = [dynamic_parameters(pin.Inertia(link.mass * mm.link_mass[i],
                                            np.array(link.com) + np.array(mm.link_com_offset[i]),
                                            inertia_matrix([v * mm.link_inertia[i] for v in link.inertia])))
             for i, link in enumerate(ROBOT.arm_links)]
    pl = physics.payload
    if pl.mass > 0.0:
        i_c = pl.inertia if pl.inertia is not None else (0.4 * pl.mass * PAYLOAD_RADIUS**2,) * 3
        ee = dynamic_parameters(pin.Inertia(pl.mass, np.array(pl.com), np.diag(i_c)))
    else:
        ee = np.zeros(10)  # the Gen3's end_effector_link is massless
    j = ROBOT.arm_joints
    q = [(j[i].f_vq * mm.viscous_friction[i], j[i].f_cq * mm.coulomb_friction[i]) for i in range(n)]
    phi = [(j[i].rotor_inertia * mm.rotor_inertia[i], j[i].f_vphi * mm.viscous_friction[i],
            j[i].f_cphi * mm.coulomb_friction[i]) for i in range(n)]
    k_f = [j[i].k_f * mm.k_f[i] for i in range(n)]
    true = np.concatenate([np.ravel(links), ee, np.ravel(q), np.ravel(phi), k_f, np.zeros(3)])  # no contact
    known = np.ones(true.size, bool)
    if physics.springs != "linear":
        known[ARM.slices["kf"]] = False
    return true, known


@pytest.mark.parametrize("name", scenarios.names())
def test_every_true_arm_parameter_lies_inside_its_bounds(name):
    phys = load_scenario(scenarios.resolve(name)).physics
    true, known = _true_arm(phys)
    assert true.shape == ARM.lower.shape
    outside = known & ((true < ARM.lower) | (true > ARM.upper))
    assert not outside.any(), {int(k): (true[k], ARM.lower[k], ARM.upper[k]) for k in np.flatnonzero(outside)}


@pytest.mark.parametrize("name", scenarios.names())
def test_the_platform_bodys_and_wheel_joints_truths_lie_inside_their_bounds(name):
    """The chassis (mass and inertia scaled by the scenario, plant_sim/mjcf.py), the wheel
    joints, whose plant is the admittance M dw + D w = tau with no Coulomb term (so that
    estimate's truth, 0, is its lower bound: it touches it whenever its signal is negative),
    and the contacts' roller resistance (the scenario's [floor] roller_viscous / _coulomb)."""
    s = platform_body_inertia(ROBOT)
    phys = load_scenario(scenarios.resolve(name)).physics
    k = phys.mismatch.platform_mass
    pc = dynamic_parameters(pin.Inertia(s.mass * k, np.asarray(s.lever), np.asarray(s.inertia) * k))
    wheel_joint = np.array([ROBOT.admittance.inertia, ROBOT.admittance.damping, 0.0])
    contact = np.tile([phys.roller_viscous, phys.roller_coulomb], 4)
    for true, sl in ((pc, slice(0, 10)), (np.tile(wheel_joint, 4), slice(PLATFORM_O_A, PLATFORM_O_C)),
                     (contact, slice(PLATFORM_O_C, None))):
        lo, hi = PLATFORM.lower[sl], PLATFORM.upper[sl]
        assert np.all((lo <= true) & (true <= hi)), (true, lo, hi)


def test_first_moment_bounds_take_any_com_within_the_margin_at_any_mass_in_range():
    """m' c' for m' in [0.5, 1.5] m and c' = c + dc, |dc_x|, |dc_y|, |dc_z| <= COM_MARGIN
    (every corner of that box): inside the link's bounds, mass and first moments."""
    for i, link in enumerate(ROBOT.arm_links):
        lo, hi = ARM.lower[10 * i:10 * i + 4], ARM.upper[10 * i:10 * i + 4]
        for a, dc in itertools.product((0.5, 1.5), itertools.product((-COM_MARGIN, COM_MARGIN), repeat=3)):
            m = a * link.mass
            th = np.concatenate([[m], m * (np.array(link.com) + np.array(dc))])
            assert np.all((lo <= th + 1e-12) & (th - 1e-12 <= hi)), (i, a, dc, th, lo, hi)
