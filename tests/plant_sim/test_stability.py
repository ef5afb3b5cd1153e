"""Long runs: random bounded commands never blow up the plant."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from plant_sim.plant import Plant
from vdc_core.hold import HoldController

pytestmark = pytest.mark.cpu  # in one process, no clocks: `make test` runs two at a time


@pytest.mark.slow
@pytest.mark.parametrize("wheels", ["ideal", "rollers"])
def test_60s_of_random_bounded_commands(wheels):
    plant = Plant(wheels, noise=True, seed=11)
    state = plant.reset()
    plant.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    hold = HoldController.at(plant.exact_state())
    rng = np.random.default_rng(11)
    limits = plant.index.tau_limit
    tau_rand, wheel = np.zeros(7), np.zeros(4)
    e_kin_max = 0.0
    for k in range(60_000):
        if k % 500 == 0:  # new random command every 0.5 s
            tau_rand = rng.uniform(-0.3, 0.3, 7) * limits
            wheel = rng.uniform(-8.0, 8.0, 4)
        cmd = hold(plant.truth)
        cmd.tau_arm = cmd.tau_arm + tau_rand
        cmd.wheel_velocity = wheel
        state = plant.step(cmd)
        if k % 100 == 0:
            d = plant.data
            assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)), k
            e_kin_max = max(e_kin_max, float(d.energy[1]))
            # wheel rates stay near the commands, joints within their physical rates
            assert np.abs(state.wheel_rate).max() < 25.0, k
            assert np.abs(plant.truth.dq).max() < 20.0 and np.abs(state.dtheta).max() < 20.0, k
    # Platform at 8 rad/s wheel rates: 1/2 * 200 kg * (8 * 0.0759 * sqrt 2)^2 ~ 74 J, plus
    # the rotating drives and the arm; a blow-up is orders of magnitude above.
    assert e_kin_max < 300.0
    assert abs(plant.data.qpos[2] - 0.0759) < 2e-3  # still on the floor, not launched
