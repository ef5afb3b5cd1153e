"""Mecanum kinematics: commanded wheel rates give the body twist of eq. (2)."""

from __future__ import annotations

import numpy as np
import pytest

from plant_sim.physics import Physics
from plant_sim.plant import Plant
from vdc_core.hold import HoldController
from vdc_core.mecanum import N_FREE
from vdc_core.robot_params import PLATFORM

R, L = PLATFORM.wheel_radius, PLATFORM.l
# eq. (2), forward kinematics: [vx, vy, wz] = R/4 F [w_fl, w_fr, w_bl, w_br] (docs/robot.md §2)
FK = R / 4 * np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [-1 / L, 1 / L, -1 / L, 1 / L]])
# Inverse kinematics (body twist -> wheel rates), docs/robot.md §2.
IK = np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]]) / R

CASES = {"forward": (0.3, 0.0, 0.0), "sideways": (0.0, 0.3, 0.0), "rotation": (0.0, 0.0, 0.5)}
TOL = {"ideal": 0.01, "rollers": 0.06}


def test_ik_and_fk_are_inverse():
    np.testing.assert_allclose(FK @ IK, np.eye(3), atol=1e-12)


@pytest.fixture(scope="module", params=["ideal", "rollers"])
def plant(request):
    return Plant(request.param, noise=False)


@pytest.mark.parametrize("case", list(CASES))
def test_twist_follows_eq2(plant, case):
    twist_cmd = np.array(CASES[case])
    rates = IK @ twist_cmd
    predicted = FK @ rates
    state = plant.reset()
    hold = HoldController.at(plant.truth)
    twists, rates_meas = [], []
    for k in range(1500):  # 1 s to reach steady state, then average 0.5 s
        cmd = hold(plant.truth)
        cmd.wheel_velocity = rates
        state = plant.step(cmd)
        if k >= 1000:
            twists.append(plant.truth.twist)
            rates_meas.append(state.wheel_rate)
    twist = np.mean(twists, axis=0)
    # Compare in velocity units at the wheels: yaw rate times l (eq. 2's lever).
    scale = np.array([1.0, 1.0, L])
    err = np.abs((twist - predicted) * scale)
    ref = np.max(np.abs(predicted * scale))
    assert np.all(err <= TOL[plant.wheels] * ref), (plant.wheels, case, twist, predicted)
    # The velocity servo tracks the commanded wheel rates.
    np.testing.assert_allclose(np.mean(rates_meas, axis=0), rates, rtol=0.02, atol=1e-3 * np.abs(rates).max())


@pytest.mark.parametrize("wheels", ["ideal", "rollers"])
def test_wheel_angle_integrates_wheel_rate(wheels):
    """The encoder angle is the time integral of the wheel rate (trapezoid oracle)."""
    plant = Plant(wheels, noise=False)
    state = plant.reset()
    hold = HoldController.at(plant.truth)
    rates = IK @ np.array([0.2, -0.1, 0.3])
    for _ in range(100):  # spin-up (steps of the rate are not resolved by a trapezoid)
        cmd = hold(plant.truth)
        cmd.wheel_velocity = rates
        state = plant.step(cmd)
    angle = state.wheel_angle.copy()
    prev = state.wheel_rate
    for _ in range(400):
        cmd = hold(plant.truth)
        cmd.wheel_velocity = rates
        state = plant.step(cmd)
        angle += 0.5e-3 * (prev + state.wheel_rate)
        prev = state.wheel_rate
    # trapezoid vs exact integral: O(dt^2) x wheel acceleration, sampled at 1 kHz
    np.testing.assert_allclose(state.wheel_angle, angle, atol=2e-4)
    assert np.all(np.abs(state.wheel_angle) > 0.3 * np.abs(rates) * 0.5)


def _drive_power(resistance: tuple[float, float], wheels: str = "ideal") -> tuple[float, float]:
    """Mean drive power [W] and mean |chi| [m/s] at a steady forward 0.3 m/s (1 s to settle,
    0.5 s averaged), with the rollers' resistance (viscous, Coulomb) along each contact's
    free direction."""
    from dataclasses import replace

    from plant_sim.scenario import Scenario

    plant = Plant(wheels, noise=False)
    phys = replace(Physics(), roller_viscous=resistance[0], roller_coulomb=resistance[1])
    plant.reset(Scenario(wheels=wheels, physics=phys))
    rates = IK @ np.array([0.3, 0.0, 0.0])
    hold = HoldController.at(plant.truth)
    act = [plant.model.actuator(f"wheel_{w}_vel").id for w in ("fl", "fr", "bl", "br")]
    power, chi = [], []
    for k in range(1500):
        cmd = hold(plant.truth)
        cmd.wheel_velocity = rates
        plant.step(cmd)
        if k >= 1000:
            d = plant.data
            power.append(float(d.actuator_force[act] @ d.actuator_velocity[act]))
            tw = plant.truth.twist
            chi.append(np.abs(N_FREE[:, :2] @ tw[:2]).mean())
    return float(np.mean(power)), float(np.mean(chi))


def test_roller_resistance_dissipates_its_force_times_the_free_velocity():
    """[floor] roller_viscous / roller_coulomb: at a steady forward speed the drives supply,
    on top of what free rollers take, exactly sum_i (f_v chi_i + f_c) |chi_i| (the power
    balance at constant kinetic energy; each contact moves along its free direction at
    |chi| = v / sqrt(2))."""
    f_v, f_c = 20.0, 4.0
    p_free, chi = _drive_power((0.0, 0.0))
    p_res, _ = _drive_power((f_v, f_c))
    assert chi == pytest.approx(0.3 / np.sqrt(2.0), rel=0.02)
    want = 4 * (f_v * chi + f_c) * chi
    assert p_res - p_free == pytest.approx(want, rel=0.02), (p_res, p_free, want)  # measured 0.9 % off


def test_roller_resistance_on_the_12_roller_wheel_is_refused():
    from plant_sim.mjcf import build_model

    with pytest.raises(ValueError, match="ideal wheels only"):
        build_model("rollers", Physics(roller_viscous=1.0))
