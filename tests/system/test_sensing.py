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
    offset = plant.truth.phi - plant.truth.q  # the spring's torsion at reset, which theta keeps
    hold = HoldController.at(plant.truth)
    arm, plat = ArmController(), PlatformController("hold")
    rows = []
    for _ in range(ticks):
        cmd = hold(plant.truth)
        cmd.wheel_velocity = np.array([1.0, 1.2, 0.8, 1.1])  # drive: the platform moves
        st = state_msg(plant.step(cmd))
        tr: TrueState = plant.truth
        am, pm = arm_measurement(st), platform_measurement(st)
        q_hat, dq_hat = arm.link.step(am.theta, am.tau_t, arm.k_f_table)
        est = plat.estimate(pm)
        rows.append((am, pm, tr, q_hat, dq_hat, est))
    return offset, rows


def test_controller_inputs_carry_the_configured_noise_and_no_exact_value():
    offset, rows = _hold_run()
    nz = NoiseConfig()
    am, pm = rows[-1][0], rows[-1][1]
    assert isinstance(am, ArmSensors) and isinstance(pm, PlatformSensors)
    assert not hasattr(am, "q") and not hasattr(pm, "twist")  # the Gen3 reports no link-side angle
    # theta reads phi less its offset at reset (docs/robot.md §5), plus noise
    q_err = np.array([r[0].theta - (r[2].phi - offset) for r in rows])
    dq_err = np.array([r[0].dtheta - r[2].dphi for r in rows[10:]])
    tau_err = np.array([r[0].tau_t - r[2].tau_t for r in rows])
    # position: 20 urad white noise plus the 24 urad quantum (std theta_std^2 + quantum^2 / 12)
    expect_q = np.hypot(nz.theta_std, nz.theta_quantum / np.sqrt(12))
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


def test_link_side_and_platform_state_are_estimates_not_plant_truth():
    _, rows = _hold_run()
    q_err = np.array([r[3] - r[2].q for r in rows])
    dq_err = np.array([r[4] - r[2].dq for r in rows[10:]])
    # q_hat = theta - tau_t / k_f: off by the torsion at reset (in theta), the stiffness
    # mismatch (k_f x0.8..1.2) and the torque offset, never exact
    assert np.all(np.abs(q_err).max(0) > 1e-6)
    assert np.all(np.abs(q_err).max(0) < 5e-3)
    assert np.all(dq_err.std(0) > 0.5 * DQ_STD_IMPLIED)  # as noisy as the differenced theta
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
    offset = plant.truth.phi - plant.truth.q
    hold = HoldController.at(plant.truth)
    for _ in range(200):
        st = plant.step(hold(plant.truth))
        tr = plant.truth
        exact = {"theta": tr.phi - offset, "dtheta": tr.dphi, "tau_t": tr.tau_t, "wheel_rate": tr.wheel_rate}
        for name, value in exact.items():
            assert not np.any(getattr(st, name) == value), name
        assert not np.any(st.pose == tr.pose)


def test_the_link_side_estimate_is_theta_less_the_deflection_and_its_one_tick_difference():
    """LinkSideEstimator: q_hat = theta - tau_t / k_f bit for bit, dq_hat its one-tick
    difference (0 at the first step), the torques kept for the motor observer."""
    from vdc_core.estimation import LinkSideEstimator

    rng = np.random.default_rng(3)
    est, prev = LinkSideEstimator(1e-3), None
    for i in range(50):
        theta, tau, k = rng.standard_normal(7), rng.standard_normal(7), 1e3 + rng.random(7)
        ticks = 1 + i % 3  # after missed ticks the difference spans them
        q, dq = est.step(theta, tau, k, ticks)
        assert q.tobytes() == (theta - tau / k).tobytes()
        assert dq.tobytes() == (np.zeros(7) if prev is None else (q - prev) / (ticks * 1e-3)).tobytes()
        assert est.tau_prev.tobytes() == tau.tobytes()
        prev = q


def test_a_non_finite_torque_reading_leaves_the_link_side_estimate_finite():
    """A NaN from one torque sensor: that joint's q_hat uses its last finite torque, the others
    this tick's."""
    from vdc_core.estimation import LinkSideEstimator

    est, k = LinkSideEstimator(1e-3), np.full(7, 1e4)
    theta, good = np.linspace(0.1, 0.7, 7), np.full(7, 5.0)
    est.step(theta, good, k)
    bad = good + 1.0
    bad[2] = np.nan
    q, dq = est.step(theta, bad, k)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(dq))
    assert q[2] == theta[2] - 5.0 / 1e4 and q[3] == theta[3] - 6.0 / 1e4
