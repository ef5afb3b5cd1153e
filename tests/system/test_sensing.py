"""The sensing layer: controllers get only what a Gen3 and a Ridgeback measure, never the
simulator's exact state (docs/design.md §1.9, docs/decisions.md "Sensing")."""

import numpy as np

import scenarios
from plant_sim.noise import DQ_STD_IMPLIED, NoiseConfig
from plant_sim.plant import Plant
from plant_sim.scenario import load_scenario
from services.nodes.plant import state_msg
from services.nodes.signals import arm_measurement, platform_measurement
from vdc_core.controllers import ArmController, PlatformController
from vdc_core.hold import HoldController
from vdc_core.signals import ArmSensors, PlatformSensors, TrueState


def _hold_run(ticks: int = 2000):
    sc = load_scenario(scenarios.resolve("realistic"))
    plant = Plant(noise=True, seed=3)
    plant.reset(sc)
    hold = HoldController.at(plant.truth)
    arm, plat = ArmController(), PlatformController("hold")
    rows = []
    for _ in range(ticks):
        cmd = hold(plant.truth)
        cmd.wheel_velocity = np.array([1.0, 1.2, 0.8, 1.1])  # drive: the platform moves
        st = state_msg(plant.step(cmd))
        tr: TrueState = plant.truth
        am, pm = arm_measurement(st), platform_measurement(st)
        phi_hat, dphi_hat = arm.motor.step(am.q, am.dq, am.tau_t, arm.state.theta[arm.params.slices["kf"]])
        est = plat.estimate(pm)
        rows.append((am, pm, tr, phi_hat, dphi_hat, est))
    return sc, rows


def test_controller_inputs_carry_the_configured_noise_and_no_exact_value():
    sc, rows = _hold_run()
    nz = NoiseConfig()
    am, pm = rows[-1][0], rows[-1][1]
    assert isinstance(am, ArmSensors) and isinstance(pm, PlatformSensors)
    assert not hasattr(am, "phi") and not hasattr(pm, "twist")  # the Gen3 has no motor-side sensor
    q_err = np.array([r[0].q - r[2].q for r in rows])
    dq_err = np.array([r[0].dq - r[2].dq for r in rows[10:]])
    tau_err = np.array([r[0].tau_t - r[2].tau_t for r in rows])
    # position: 20 urad white noise plus the 24 urad quantum (std q_std^2 + quantum^2 / 12)
    expect_q = np.hypot(nz.q_std, nz.q_quantum / np.sqrt(12))
    assert np.all(np.abs(q_err.std(0) / expect_q - 1) < 0.15), q_err.std(0)
    # rate: the position differenced over one tick, ~3e-2 rad/s (not an independent 1e-3)
    assert np.all(np.abs(dq_err.std(0) / DQ_STD_IMPLIED - 1) < 0.25), dq_err.std(0)
    # torque: offset per joint (constant) plus 0.05 N m noise and the 0.01 N m quantum
    assert np.all(np.abs(tau_err.std(0) / np.hypot(nz.tau_t_std, nz.tau_t_quantum / np.sqrt(12)) - 1) < 0.15)
    assert np.abs(tau_err.mean(0)).max() > 0.02  # the offsets are there
    # the localisation fix is noisy and late, not the pose
    fixes = np.array([r[1].pose for r in rows if r[1].pose_stamp >= 0])
    truth_pose = np.array([r[2].pose for r in rows if r[1].pose_stamp >= 0])
    assert np.all(np.abs(fixes - truth_pose).max(0) > 0) and len(fixes) > 1500


def test_motor_side_and_platform_state_are_estimates_not_plant_truth():
    sc, rows = _hold_run()
    phi_err = np.array([r[3] - r[2].phi for r in rows])
    dphi_err = np.array([r[4] - r[2].dphi for r in rows[10:]])
    # phi_hat = q + tau_t / k_f_hat: off by the stiffness mismatch (k_f x0.8..1.2) and the
    # torque offset, never exact
    assert np.all(np.abs(phi_err).max(0) > 1e-6)
    assert np.all(np.abs(phi_err).max(0) < 5e-3)
    assert np.all(dphi_err.std(0) > 0.5 * DQ_STD_IMPLIED)  # as noisy as the differenced dq
    # odometry + localisation: close to, but not, the true pose and twist
    pose_err = np.array([r[5].pose - r[2].pose for r in rows])
    twist_err = np.array([r[5].twist - r[2].twist for r in rows[10:]])
    assert np.all(np.abs(pose_err).max(0) > 0)
    assert np.abs(pose_err[:, :2]).max() < 3e-3 and np.abs(pose_err[:, 2]).max() < 5e-3
    assert np.abs(twist_err).max() > 1e-4 and np.abs(twist_err[:, :2]).std() < 0.02


def test_the_sensor_stream_carries_no_exact_state():
    """plant/state's fields (bar the documented monitoring ee_pose) are never equal to the
    exact state's, bit for bit, with noise on."""
    sc = load_scenario(scenarios.resolve("realistic"))
    plant = Plant(noise=True, seed=4)
    plant.reset(sc)
    hold = HoldController.at(plant.truth)
    for _ in range(200):
        st = plant.step(hold(plant.truth))
        tr = plant.truth
        for name in ("q", "dq", "tau_t", "wheel_rate"):
            assert not np.any(getattr(st, name) == getattr(tr, name)), name
        assert not np.any(st.pose == tr.pose)


def test_the_motor_side_angle_alone_is_steps():
    """MotorSideEstimator.angle (the arm's: its rate comes from the observer) gives step's angle
    and keeps the same torques for the next step."""
    from vdc_core.estimation import MotorSideEstimator

    rng = np.random.default_rng(3)
    a, b = MotorSideEstimator(1e-3), MotorSideEstimator(1e-3)
    for _ in range(50):
        q, dq, tau, k = rng.standard_normal(7), rng.standard_normal(7), rng.standard_normal(7), 1e3 + rng.random(7)
        phi, _ = a.step(q, dq, tau, k)
        assert b.angle(q, tau, k).tobytes() == phi.tobytes()
        assert b.tau_prev.tobytes() == a.tau_prev.tobytes()
