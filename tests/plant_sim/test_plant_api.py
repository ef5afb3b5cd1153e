"""Plant API: determinism, noise switch, wire round trip, measurement types, commands."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from plant_sim.noise import NoiseConfig
from plant_sim.plant import SUBSTEPS, Plant, PlantCommand
from vdc_core.hold import HoldController
from vdc_core.robot_params import PAPER_FRAME_OFFSET, Q_PAPER0
from vdc_core.signals import ROBOT_STATE_ARRAYS, TRUE_STATE_ARRAYS, RobotState, TrueState


def _run(plant: Plant, n: int, seed: int = 5) -> list[RobotState]:
    rng = np.random.default_rng(seed)
    state = plant.reset()
    hold = HoldController.at(plant.exact_state())
    out = [state]
    for _ in range(n):
        cmd = hold(plant.truth)
        cmd.tau_arm = cmd.tau_arm + rng.uniform(-2, 2, 7)
        cmd.wheel_velocity = rng.uniform(-3, 3, 4)
        state = plant.step(cmd)
        out.append(state)
    return out


def _same(a: list[RobotState], b: list[RobotState]) -> bool:
    return all(x.tick == y.tick and all(np.array_equal(getattr(x, k), getattr(y, k)) for k in ROBOT_STATE_ARRAYS)
               for x, y in zip(a, b, strict=True))


def test_deterministic_with_noise():
    a = _run(Plant("ideal", noise=True, seed=7), 200)
    b = _run(Plant("ideal", noise=True, seed=7), 200)
    assert _same(a, b)
    c = _run(Plant("ideal", noise=True, seed=8), 200)
    assert not _same(a, c)
    # reset restarts the noise stream too
    p = Plant("ideal", noise=True, seed=7)
    _run(p, 50)
    assert _same(_run(p, 200), a)


def test_noise_off_is_exact_and_noise_on_is_bounded():
    exact = Plant("ideal", noise=False)
    noisy = Plant("ideal", noise=True, seed=1)
    se, sn = exact.reset(), noisy.reset()
    assert np.array_equal(se.theta, np.array(Q_PAPER0))  # the joints' count starts on the link angle
    for name in ("theta", "tau_t", "motor_current", "ft_pp"):
        diff = np.abs(getattr(sn, name) - getattr(se, name))
        assert diff.max() > 0, name
    nz = NoiseConfig()
    assert np.abs(sn.theta - se.theta).max() < 6 * nz.theta_std + nz.theta_quantum
    assert np.abs(sn.tau_t - se.tau_t).max() < 6 * np.hypot(nz.tau_t_std, nz.tau_t_offset_std) + nz.tau_t_quantum
    # quantised signals sit on their grid
    np.testing.assert_allclose(np.round(sn.theta / nz.theta_quantum) * nz.theta_quantum, sn.theta, atol=1e-15)
    np.testing.assert_array_equal(sn.ee_pose, se.ee_pose)  # monitoring signal is exact


def test_the_joint_position_is_the_motor_side_zeroed_on_the_link_angle_at_reset():
    """theta = phi - (phi_0 - q_0) and dtheta = dphi, exactly with noise off (docs/robot.md §5):
    the spring's torsion at reset stays in theta, and theta parts from q by the torsion since."""
    plant = Plant("ideal", noise=False)
    s0, t0 = plant.reset(), plant.truth
    offset = t0.phi - t0.q
    assert np.abs(offset).max() > 1e-4  # the arm starts with its springs loaded by gravity
    np.testing.assert_array_equal(s0.theta, t0.phi - offset)
    rng = np.random.default_rng(3)
    moved = 0.0
    for _ in range(300):
        s = plant.step(PlantCommand(tau_arm=t0.tau_t + rng.normal(0.0, 2.0, 7), wheel_velocity=np.zeros(4)))
        tr = plant.truth
        np.testing.assert_allclose(s.theta, tr.phi - offset, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(s.dtheta, tr.dphi)
        moved = max(moved, float(np.abs((tr.phi - tr.q) - offset).max()))
    assert moved > 1e-5  # the torsion changed, so theta - q is not a constant


def test_state_layout_follows_the_one_declaration_and_wire_round_trip():
    """Every field of the plant's state has the dtype and shape RobotState declares, and the
    wire message (derived from the same declaration) carries it bit for bit."""
    from services.messages import PlantState as PlantStateMsg
    from services.messages import decode, encode

    plant = Plant("rollers", noise=True)
    state = _run(plant, 5)[-1]
    _truth = plant.truth
    assert isinstance(_truth, TrueState) and _truth.tick == 5
    assert isinstance(state, RobotState) and state.tick == 5
    for k, shape in ROBOT_STATE_ARRAYS.items():
        a = getattr(state, k)
        assert a.dtype == np.float64 and a.shape == shape, k
    assert PlantStateMsg.ARRAYS == ROBOT_STATE_ARRAYS
    msg = PlantStateMsg.make(state.tick, state.t, "plant", **{k: getattr(state, k) for k in ROBOT_STATE_ARRAYS})
    back = decode(encode(msg), PlantStateMsg)
    assert _same([back], [state])
    from services.messages import PlantTruth

    assert PlantTruth.ARRAYS == TRUE_STATE_ARRAYS
    truth = PlantTruth.make(state.tick, state.t, "plant", **{k: getattr(_truth, k) for k in TRUE_STATE_ARRAYS})
    assert decode(encode(truth), PlantTruth).tick == 5


def test_reset_starts_at_rest_in_equilibrium_at_paper_q0():
    plant = Plant("ideal", noise=False)
    state = plant.reset()
    hold = HoldController.at(plant.truth)
    for _ in range(500):
        state = plant.step(hold(plant.truth))
    # the EE starts at the paper's x_ee0 = (0.8435, -0.0246, 0.4921) in paper coordinates
    np.testing.assert_allclose(state.ee_pose[:3] - PAPER_FRAME_OFFSET, [0.8435, -0.0246, 0.4921], atol=1e-3)
    np.testing.assert_allclose(plant.truth.q, Q_PAPER0, atol=1e-6)  # nothing sagged or drifted
    np.testing.assert_allclose(state.theta, Q_PAPER0, atol=1e-6)
    assert np.abs(plant.truth.pose).max() < 1e-6 and np.abs(plant.truth.twist).max() < 1e-6


def test_initial_pose_and_yaw_are_reported():
    from plant_sim.scenario import Scenario
    from vdc_core.run_config import RunConfig

    plant = Plant("ideal", noise=False)
    plant.reset(Scenario(run=RunConfig(initial_pose=(1.0, -2.0, 2.5)), noise=NoiseConfig.off()))
    np.testing.assert_allclose(plant.truth.pose, [1.0, -2.0, 2.5], atol=1e-6)
    # driving forward moves along the heading
    hold = HoldController.at(plant.truth)
    for _ in range(1000):
        cmd = hold(plant.truth)
        cmd.wheel_velocity = np.full(4, 3.0)
        plant.step(cmd)
    d = plant.truth.pose[:2] - [1.0, -2.0]
    assert np.dot(d, [np.cos(2.5), np.sin(2.5)]) > 0.1
    assert abs(np.cos(2.5) * d[1] - np.sin(2.5) * d[0]) < 1e-3  # no sideways drift
    assert plant.truth.twist[0] > 0.2


def test_bad_commands_are_rejected():
    plant = Plant("ideal", noise=False)
    plant.reset()
    with pytest.raises(ValueError, match="shapes"):
        plant.step(PlantCommand(np.zeros(6), np.zeros(4)))
    with pytest.raises(ValueError, match="non-finite"):
        plant.step(PlantCommand(np.full(7, np.nan), np.zeros(4)))


def test_geoms_for_the_dashboard():
    plant = Plant("rollers", noise=False)
    geoms = plant.geoms()
    assert {g["type"] for g in geoms} >= {"plane", "box", "ellipsoid", "capsule"}
    assert sum(g["type"] == "ellipsoid" for g in geoms) == 48
    assert all(np.asarray(g["quat"]).shape == (4,) for g in geoms)


@pytest.mark.parametrize("wheels", ["ideal", "rollers"])
def test_the_split_first_substep_is_bit_for_bit_mj_step(wheels, monkeypatch):
    """Plant.advance starts a tick with mj_step2, reusing the position and velocity stages
    of the last tick's mj_forward. The oracle is the unsplit tick: the same 100 ticks with
    mj_step2 replaced by a whole mj_step give the same bits in every sensor reading and
    in the simulator's state, warm start included."""
    split = Plant(wheels, noise=True, seed=3)
    readings = _run(split, 100)
    nsteps = []
    real_step = mujoco.mj_step

    def counted_step(m, d, nstep=1):
        nsteps.append(nstep)
        real_step(m, d, nstep=nstep)
    monkeypatch.setattr(mujoco, "mj_step", counted_step)
    monkeypatch.setattr(mujoco, "mj_step2", lambda m, d: real_step(m, d))  # the whole first substep
    whole = Plant(wheels, noise=True, seed=3)
    assert _same(readings, _run(whole, 100))
    for f in ("qpos", "qvel", "qacc_warmstart", "sensordata"):
        assert np.array_equal(getattr(split.data, f), getattr(whole.data, f)), f
    assert nsteps.count(SUBSTEPS - 1) == 100  # advance took the split path every tick
