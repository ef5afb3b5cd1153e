"""Closed-loop tracking on the MuJoCo plant: the paper's Table III / IV and EE figures.

Every run here is the four service nodes in lockstep in one process (the default
`delayed` schedule; tests/services checks that the zenoh run is bit-identical), on a plant
that is not the controller's model (scenarios/realistic.toml and friends), with the
sensors a Gen3 and a Ridgeback have, and every error is scored on the plant's exact
state (sim/truth), never on the measurements. Full-length runs are marked slow (CI runs
them); the fast suite runs short versions.
"""

import numpy as np
import pytest

from tests.system.runs import lockstep, shared

pytestmark = pytest.mark.cpu  # in one process, no clocks: `make test` runs two at a time

# The paper's Table III VDC row (RMS): joints 2 / 4 / 6 [rad], platform x [m].
TABLE_III = np.array([1.2e-3, 7e-4, 9e-4, 0.71e-3])
EE_MAX = (1.51e-3, 3.02e-3)  # Section V-C, max EE error y / z [m]


def _table_iii(run) -> np.ndarray:
    r = run.rms()
    return np.array([r[1], r[3], r[5], r[7]])


@pytest.mark.slow
@pytest.mark.xdist_group("joint_20s")
def test_joint_trajectory_on_the_realistic_robot_is_within_table_iii():
    """eq. (87), 20 s, realistic: RMS of joints 2 / 4 / 6 and platform x within the paper's
    VDC row (measured: 0.995e-3 / 3.87e-4 / 3.51e-4 rad, 0.117 mm; joint 2 is mostly the
    spring's torsion at reset, which the joint positions a Gen3 reports keep, docs/decisions.md
    45: 6.84e-5 / 1.49e-4 / 2.89e-4 rad with version 1's link-side sensing)."""
    run = shared("realistic")  # also read by tests/experiments/test_experiments.py
    assert len(run.E) == 20001 and np.all(np.isfinite(run.E))
    got = _table_iii(run)
    assert np.all(got <= TABLE_III), got
    assert np.all(got <= [2.0e-3, 7.8e-4, 7.0e-4, 0.24e-3]), got  # and what this code achieves, with 2x
    # The measured-state error (against q_hat) is not the true one: the estimate's own error (the
    # torsion at reset) and the sensors' noise lie between them.
    assert not np.allclose(run.E_meas[:, :7], run.E[:, :7])


@pytest.mark.slow
def test_joint_trajectory_on_12_roller_wheels_meets_table_iii():
    """eq. (87), 20 s, realistic arm on 12-roller wheels (odometry drifts by percents; the
    localisation fix corrects it): within Table III (measured 0.998e-3 / 4.00e-4 / 3.44e-4
    rad, 0.176 mm)."""
    run = lockstep("rollers")
    got = _table_iii(run)
    assert np.all(got <= TABLE_III), got
    assert np.all(got <= [2.0e-3, 8e-4, 7e-4, 0.36e-3]), got  # and what this code achieves, with 2x


def _ee_30s():
    return shared("realistic", "ee", 30.0, every=500)  # also read by tests/experiments/test_experiments.py


def _dual1_60s():
    return shared("realistic", "dual1", 60.0)


@pytest.mark.slow
@pytest.mark.xdist_group("ee_30s")
def test_ee_circle_on_the_realistic_robot_meets_section_v_c():
    """Section V-C circle, 15 s (the first 15 s of the shared 30 s run), realistic: max EE
    error y / z within 1.51 / 3.02 mm (measured 0.79 / 1.27 mm; z carries joints 2 and 4's
    torsion at reset, docs/decisions.md 45)."""
    worst = np.abs(_ee_30s().E[:15001]).max(axis=0)
    assert worst[1] <= EE_MAX[0] and worst[2] <= EE_MAX[1], worst
    assert worst[2] <= 2.6e-3, worst  # z: and what this code achieves, with 2x (y: the paper's bound is below 2x)


@pytest.mark.slow
def test_unknown_payload_is_learned():
    """scenarios/payload.toml: the EE circle with an unknown 1.5 kg payload on the
    realistic robot. After the first 3 s the max EE error is within the paper's EE figures,
    and the EE mass estimate ends within 20 % of 1.5 kg (measured: 0.71 / 1.84 mm, z with the
    torsion at reset of the heavier arm, docs/decisions.md 45; 1.36 kg)."""
    run = lockstep("payload")
    late = np.abs(run.E[3000:]).max(axis=0)
    assert late[1] <= EE_MAX[0] and late[2] <= EE_MAX[1], late
    ee_mass = run.arm.state.theta[run.arm.params.slices["body"]].reshape(-1, 10)[-1, 0]
    assert abs(ee_mass - 1.5) <= 0.3, ee_mass


# Table IV, scenario 1 [m]: (e_M, L1, L2) per column of plant_sim.scoring (EE x, y; MP x, y).
TABLE_IV_S1 = {0: (2.56e-3, 0.65e-3, 0.77e-3), 1: (1.08e-3, 0.42e-3, 0.48e-3),
               3: (1.89e-3, 1.06e-3, 1.13e-3), 4: (1.57e-3, 0.75e-3, 0.83e-3)}


@pytest.mark.slow
@pytest.mark.xdist_group("dual1_60s")
def test_dual_tracking_scenario_1_meets_table_iv():
    """Section V-D scenario 1 (20 s: the first 20 s of the shared 60 s run), realistic: EE
    x / y and platform x / y within Table IV, e_M, L1 and L2 over the whole 20 s as the
    paper defines them (measured, mm: EE x 0.69 /
    0.19 / 0.24, y 0.52 / 0.16 / 0.20; platform x 0.36 / 0.10 / 0.12, y 0.37 / 0.10 / 0.12).
    Before the EE task of V-D was position-only, holding the tool's orientation drove joint
    4 into its limit at t = 10 s (EE y 6.7 mm); the reference's start step cost 2.4 mm."""
    run = _dual1_60s()
    E = run.E[:20001]
    eM, L1, L2 = np.abs(E).max(0), np.abs(E).mean(0), np.sqrt((E**2).mean(0))
    for col, paper in TABLE_IV_S1.items():
        got = (eM[col], L1[col], L2[col])
        assert np.all(np.array(got) <= paper), (col, got, paper)
    # the platform's Table IV figures sit up to 10x above ours: its own bound, 2x what it achieves
    assert np.all(eM[3:5] <= 0.75e-3) and np.all(L2[3:5] <= 0.25e-3), (eM[3:5], L2[3:5])
    # the redundancy keeps every joint clear of its limit (joint 4 peaks at 89 % of 2.58 rad)
    q = np.array([s.q for s in run.truth[:20001]])
    assert np.abs(q[:, 3]).max() <= 0.91 * 2.5796


def _frozen(tmp_path, scenario: str = "realistic") -> str:
    """`scenario` with every update gain at zero: the nominal table, unlearnt."""
    from scenarios import resolve

    text = resolve(scenario).read_text().split("[gains]")[0]
    frozen = tmp_path / f"frozen_{scenario}.toml"
    frozen.write_text(text + "[gains]\narm = { rho_link = 0.0, rho_ee = 0.0, rho_q = 0.0, rho_phi = 0.0, "
                      "rho_rotor = 0.0, rho_kf = 0.0 }\nplatform = { rho_pc = 0.0, rho_w = 0.0, rho_A = 0.0 }\n")
    return str(frozen)


def test_the_adaptation_scenario_is_the_realistic_robot_moving_back_and_forth():
    import tomllib

    from scenarios import resolve

    ada, real = (tomllib.loads(resolve(n).read_text()) for n in ("adaptation", "realistic"))
    own = {"name", "duration", "trajectory"}
    assert {k: v for k, v in ada.items() if k not in own} == {k: v for k, v in real.items() if k not in own}
    p, q = ada["trajectory"]["params"], real["trajectory"]["params"]
    assert {k: v for k, v in p.items() if k not in ("T", "moves")} == {k: v for k, v in q.items() if k != "T"}
    assert ada["duration"] == p["T"] * p["moves"] and p["moves"] % 8 == 0  # a quarter: whole out-and-back pairs


MOVING = [1, 3, 5]  # joints 2, 4, 6 (0-based columns)


@pytest.mark.slow
def test_adaptation_beats_the_frozen_table_on_a_persistently_exciting_run(tmp_path):
    """scenarios/adaptation.toml (realistic robot, eq. 87 back and forth, 80 s), true errors,
    RMS of the moving joints 2 / 4 / 6. Over the last quarter the learnt estimates track
    joints 4 and 6 at least 5x better than the nominal table frozen (measured 0.448 / 0.194
    against 3.01 / 5.00 mrad), and those two keep falling after the first quarter (0.575 /
    0.598 -> 0.536 / 0.230 -> 0.448 / 0.194); joint 6's error falls to a third. Joint 2's
    error is the spring's torsion at reset, which its position keeps and no estimate can
    learn (docs/decisions.md 45): 1.03 -> 1.00 mrad, the frozen table 0.944, both within
    Table III. (With version 1's link-side sensing the vector of the three halved, 0.82 ->
    0.35 mrad.) A frozen run learns nothing, so one out-and-back (20 s) of it is the same
    phase as the last quarter."""
    run, ref = lockstep("adaptation"), lockstep(_frozen(tmp_path, "adaptation"), duration=20.0)
    n = len(run.E)
    q = n // 4
    assert n == 80001 and len(ref.E) == q + 1
    first, second, last = run.rms(0, q)[MOVING], run.rms(q, 2 * q)[MOVING], run.rms(n - q)[MOVING]
    nominal = ref.rms(len(ref.E) - q)[MOVING]
    assert np.all(last[1:] <= 0.2 * nominal[1:]), (last, nominal)  # measured 0.15x / 0.04x
    assert np.all(last[1:] <= second[1:]) and np.all(second[1:] <= first[1:]), (first, second, last)
    assert last[2] <= 0.5 * first[2], (first, last)
    assert np.all(last <= TABLE_III[:3]), last


@pytest.mark.slow
@pytest.mark.xdist_group("dual1_60s")
def test_adaptation_beats_the_nominal_model_on_a_long_run(tmp_path):
    """Realistic robot, dual scenario 1 for three periods (60 s): over the last quarter the
    adaptive estimates track the EE at least twice as well as the nominal table frozen, in
    x and y, and better in z. The frozen run learns nothing, so one period (20 s) of it is
    enough: its last 15 s are the same phase of the reference as the adaptive run's last
    quarter (measured RMS, mm: adaptive 0.178 / 0.134 / 0.943, frozen 0.878 / 0.346 / 1.24).
    The EE error does not halve from the first quarter to the last (0.210 / 0.196 / 0.986
    there): the estimates learn within it, and what is left no estimate can learn, the
    chassis tilt of the worn wheels and joints 2 and 4's torsion at reset (z,
    docs/decisions.md 45) and the platform's localisation (x, y)."""
    run, ref = _dual1_60s(), lockstep(_frozen(tmp_path), "dual1", 20.0)
    q = len(run.E) // 4
    assert len(ref.E) - q == 5001  # t = 5 s: the same phase as t = 45 s, period 20 s
    learnt, nominal = run.rms(len(run.E) - q)[:3], ref.rms(len(ref.E) - q)[:3]
    assert np.all(learnt[:2] <= 0.5 * nominal[:2]) and learnt[2] < nominal[2], (learnt, nominal)


@pytest.mark.slow
@pytest.mark.xdist_group("ee_30s")
def test_joint_estimates_move_towards_the_plants_true_values():
    """EE circle on the realistic robot (30 s): the joint friction estimates (link side
    f_vq, f_cq and motor side f_vphi, f_cphi, B), each normalised by its bound half-width,
    approach the plant's true values: the distance falls by a factor >= 1.4 on the link
    side and >= 1.2 on the motor side, whose rotor inertia learns slowly (measured 1.06 ->
    0.65 and 1.17 -> 0.93)."""
    from plant_sim.scenario import load_scenario
    from scenarios import resolve
    from vdc_core.robot_params import ARM_JOINTS

    run = _ee_30s()
    mm = load_scenario(resolve("realistic")).physics.mismatch
    col = lambda name, scale: np.array([getattr(j, name) for j in ARM_JOINTS]) * np.array(scale)  # noqa: E731
    true_q = np.stack([col("f_vq", mm.viscous_friction), col("f_cq", mm.coulomb_friction)], -1).ravel()
    true_phi = np.stack([col("rotor_inertia", mm.rotor_inertia), col("f_vphi", mm.viscous_friction),
                         col("f_cphi", mm.coulomb_friction)], -1).ravel()
    p = run.arm.params
    half = 0.5 * (p.upper - p.lower)
    for name, true, factor in (("q", true_q, 1.4), ("phi", true_phi, 1.2)):
        sl = p.slices[name]
        d = np.linalg.norm((run.theta[:, sl] - true) / half[sl], axis=1)
        assert d[-1] <= d[0] / factor, (name, d[0], d[-1])


def test_short_realistic_run_tracks_on_the_true_state():
    """Fast version (2 s of eq. 87 on the realistic robot): the true joint errors stay
    within the paper's VDC row, and they are what the plant's exact state says."""
    run = lockstep("realistic", duration=2.0)
    assert np.all(np.isfinite(run.E))
    assert np.all(_table_iii(run)[:3] <= TABLE_III[:3])
    ref = run.platform.reference
    tr = run.truth[-1]
    np.testing.assert_array_equal(run.E[-1, :7], ref.desired(tr.t).q - tr.q)


@pytest.mark.slow
def test_schedule_tracking_cost_is_small():
    """The lockstep schedules through the service nodes, realistic robot, eq. (87) for 6 s,
    true errors: pipelining (velocity element, wheel velocity one tick late) and the
    delayed schedule (also the arm torque) cost at most 10 % / 30 % of the moving joints'
    RMS error (2, 4, 6, as a vector norm: single joints move by +-40 % between schedules
    on the mismatched plant) over the serial schedule, and every joint stays inside the
    paper's VDC row of Table III."""
    from services.nodes import schedule_fields

    rms = {}
    for name in ("serial", "pipelined", "delayed"):
        run = lockstep("realistic", duration=6.0, **schedule_fields(name))
        rms[name] = run.rms()[:7]
        assert np.all(np.isfinite(run.E))
    moving = {k: np.linalg.norm(v[[1, 3, 5]]) for k, v in rms.items()}
    assert moving["pipelined"] <= 1.10 * moving["serial"], moving
    assert moving["delayed"] <= 1.30 * moving["serial"], moving
    for name, e in rms.items():
        assert e[1] <= 1.2e-3 and e[3] <= 7e-4 and e[5] <= 9e-4, (name, e)
