"""Series-elastic joints: spring torque, gravity equilibrium, base F/T statics."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pinocchio as pin

from plant_sim.physics import Mismatch, Physics
from plant_sim.plant import Plant, PlantCommand
from plant_sim.scenario import Scenario
from tests.plant_sim.conftest import pin_gravity_arm
from vdc_core.hold import HoldController
from vdc_core.model import gen3_chain, pin_chain
from vdc_core.robot_params import ARM_JOINTS


def test_sensed_spring_torque_is_the_applied_spring_force():
    """tau_t = k_f (phi - q) equals the tendon force MuJoCo applies to link and rotor."""
    plant = Plant("ideal", noise=False)
    state = plant.reset()
    rng = np.random.default_rng(3)
    k_f = np.array([j.k_f for j in ARM_JOINTS])
    for _ in range(300):
        tau = state.tau_t + rng.uniform(-3, 3, 7)
        state = plant.step(PlantCommand(tau, rng.uniform(-2, 2, 4)))
        np.testing.assert_allclose(state.tau_t, k_f * (plant.truth.phi - plant.truth.q), rtol=0, atol=1e-9)
        d, ix = plant.data, plant.index
        np.testing.assert_allclose(d.qfrc_spring[ix.q_dof], state.tau_t, rtol=0, atol=1e-9)
        np.testing.assert_allclose(d.qfrc_spring[ix.phi_dof], -state.tau_t, rtol=0, atol=1e-9)
    assert np.abs(plant.truth.phi - plant.truth.q).max() > 1e-5  # the springs were really loaded


def test_motor_torque_acts_on_the_rotor_only():
    plant = Plant("ideal", noise=False)
    state = plant.reset()
    tau = state.tau_t + np.arange(1, 8) * 0.5
    plant.step(PlantCommand(tau, np.zeros(4)))
    d, ix = plant.data, plant.index
    np.testing.assert_allclose(d.qfrc_actuator[ix.phi_dof], tau, atol=1e-12)
    np.testing.assert_allclose(d.qfrc_actuator[ix.q_dof], 0.0, atol=1e-12)


def test_motor_torque_saturates_at_gen3_limits():
    plant = Plant("ideal", noise=False)
    plant.reset()
    plant.step(PlantCommand(np.full(7, 1e3), np.zeros(4)))
    d, ix = plant.data, plant.index
    limits = np.array([j.tau_limit for j in ARM_JOINTS])
    np.testing.assert_allclose(d.actuator_force[ix.arm_act], limits)


def test_arm_held_under_gravity_settles_at_the_gravity_torque(wmm):
    """Hold phi away from the reset equilibrium; at rest tau_t = g(q) (pinocchio)."""
    no_coulomb = Physics(mismatch=Mismatch(coulomb_friction=(0.0,) * 7))
    plant = Plant("ideal", noise=False)
    state = plant.reset(Scenario(physics=no_coulomb, noise=plant.noise))
    hold = HoldController.at(plant.truth)
    hold.phi0 = hold.phi0 + np.array([0.1, -0.15, 0.2, 0.1, -0.2, 0.3, 0.1])  # new set point
    for _ in range(3000):
        state = plant.step(hold(plant.truth))
    assert np.abs(plant.truth.dq).max() < 1e-5 and np.abs(plant.truth.dphi).max() < 1e-5
    assert np.abs(plant.truth.q - np.array(plant.scenario.run.initial_q)).max() > 0.05  # it moved
    g = pin_gravity_arm(wmm, plant, plant.truth.q)
    np.testing.assert_allclose(state.tau_t, g, atol=1e-3)
    # and the rotor is in equilibrium too: spring torque = motor torque
    np.testing.assert_allclose(hold(plant.truth).tau_arm, state.tau_t, atol=1e-3)


def _base_wrench_oracle(q: np.ndarray, f_ext_world: np.ndarray | None = None) -> np.ndarray:
    """Static wrench [f; m] of the base on links 1..7 at P_p (P_p axes = world axes here)."""
    chain = gen3_chain()
    model = pin_chain(chain)
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pin.rnea(model, data, q, np.zeros(7), np.zeros(7))
    F = data.oMi[1].act(data.f[1])  # force of the base on body 1, at P_p
    out = np.concatenate([F.linear, F.angular])
    if f_ext_world is not None:
        pin.framesForwardKinematics(model, data, q)
        p_ee = data.oMf[chain.ee_frame].translation
        f = f_ext_world[:3]
        out -= np.concatenate([f, np.cross(p_ee, f) + f_ext_world[3:]])
    return out


def test_base_ft_sensor_statics():
    plant = Plant("ideal", noise=False)
    state = plant.reset()
    hold = HoldController.at(plant.truth)
    for _ in range(200):
        state = plant.step(hold(plant.truth))
    np.testing.assert_allclose(state.ft_pp, _base_wrench_oracle(plant.truth.q), atol=2e-3)
    assert state.ft_pp[2] > 60.0  # the platform carries the arm's weight (6.5 kg)


def test_external_ee_force_enters_the_base_wrench():
    from plant_sim.scenario import ForceSegment

    f = np.array([5.0, -3.0, -10.0, 0.2, 0.0, -0.1])
    sc = Scenario(ee_force=(ForceSegment(0.0, 100.0, tuple(f[:3]), tuple(f[3:])),),
                  physics=Physics(mismatch=Mismatch(coulomb_friction=(0.0,) * 7)))
    plant = Plant("ideal", noise=False)
    state = plant.reset(replace(sc, noise=plant.noise))
    hold = HoldController.at(plant.truth)
    for _ in range(3000):
        state = plant.step(hold(plant.truth))
    assert np.abs(plant.truth.dq).max() < 1e-5
    # The platform creeps under the push (velocity-servoed wheels): express the world
    # force in P_p axes (tilt ~1e-5 rad is left in the tolerance).
    R = plant.data.site_xmat[plant.index.pp_site].reshape(3, 3)
    f = np.concatenate([R.T @ f[:3], R.T @ f[3:]])
    np.testing.assert_allclose(state.ft_pp, _base_wrench_oracle(plant.truth.q, f), atol=5e-3)
    # The joint torques carry J^T f as well: compare with pinocchio statics.
    chain = gen3_chain()
    model = pin_chain(chain)
    data = model.createData()
    J = pin.computeFrameJacobian(model, data, plant.truth.q, chain.ee_frame, pin.LOCAL_WORLD_ALIGNED)
    g = pin.computeGeneralizedGravity(model, data, plant.truth.q)
    np.testing.assert_allclose(state.tau_t, g - J.T @ f, atol=5e-3)
    assert mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "payload") == -1
