"""A payload scenario changes the static joint torques by the payload's m g l terms."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from plant_sim.physics import Mismatch, Payload, Physics
from plant_sim.plant import Plant
from plant_sim.scenario import SCENARIO_DIR, load_scenario
from tests.plant_sim.conftest import pin_gravity_arm
from vdc_core.hold import HoldController


def _settled(plant: Plant, scenario):
    """The exact state (noise is off: its tau_t is the sensors') after 1.5 s of holding."""
    plant.reset(scenario)
    hold = HoldController.at(plant.truth)
    for _ in range(1500):
        plant.step(hold(plant.truth))
    assert np.abs(plant.truth.dq).max() < 1e-5
    return plant.truth


def test_payload_changes_static_torques_by_mgl(wmm):
    nominal = load_scenario(SCENARIO_DIR / "nominal.toml")
    base = replace(nominal, noise=replace(nominal.noise, enabled=False))
    no_coulomb = Mismatch(coulomb_friction=(0.0,) * 7)
    payload = Payload(mass=1.5, com=(0.02, -0.01, 0.05))
    plant = Plant("ideal", noise=False)
    s0 = _settled(plant, replace(base, physics=Physics(mismatch=no_coulomb)))
    g0 = pin_gravity_arm(wmm, plant, s0.q)
    s1 = _settled(plant, replace(base, physics=Physics(payload=payload, mismatch=no_coulomb)))
    inertia = pin.Inertia(payload.mass, np.array(payload.com), np.eye(3) * 1e-4)
    g1 = pin_gravity_arm(wmm, plant, s1.q, payload=inertia)
    # Each run agrees with its own pinocchio model...
    np.testing.assert_allclose(s0.tau_t, g0, atol=1e-3)
    np.testing.assert_allclose(s1.tau_t, g1, atol=1e-3)
    # ...and the change is the payload's term, J_c^T m g at its COM (a point mass).
    model = wmm.model
    data = model.createData()
    q = wmm.q_of(*s1.pose, s1.q)
    pin.framesForwardKinematics(model, data, q)
    ee = model.frames[wmm.ee_frame]
    com_frame = model.addFrame(pin.Frame("payload_com", ee.parentJoint, 0,
                                         ee.placement * pin.SE3(np.eye(3), np.array(payload.com)),
                                         pin.FrameType.OP_FRAME))
    data = model.createData()
    J = pin.computeFrameJacobian(model, data, q, com_frame, pin.LOCAL_WORLD_ALIGNED)[:3, 3:]
    dtau_expected = -J.T @ np.array([0.0, 0.0, -9.81 * payload.mass])
    dtau_measured = s1.tau_t - pin_gravity_arm(wmm, plant, s1.q)
    np.testing.assert_allclose(dtau_measured, dtau_expected, atol=1e-3)
    assert abs(dtau_expected[1]) > 1.0  # joint 2 carries several N m of it


def test_shipped_payload_scenario_builds_a_heavier_plant():
    sc = load_scenario(SCENARIO_DIR / "payload.toml")
    assert sc.physics.payload.mass > 0
    plant = Plant("ideal", noise=False)
    nominal = plant.model.body_mass.sum()
    plant.reset(sc)
    assert plant.model.body_mass.sum() - nominal > sc.physics.payload.mass  # + heavier links
    np.testing.assert_allclose(plant.index.k_f[1], 16000.0 * sc.physics.mismatch.k_f[1])
