"""Scenario files: the shipped ones load, malformed ones fail with the key named."""

from __future__ import annotations

import json

import pytest

from plant_sim.scenario import DEFAULT_SCENARIO, SCENARIO_DIR, ScenarioError, load_scenario
from vdc_core.robot_params import Q_PAPER0


def test_default_is_the_papers_joint_experiment_on_the_realistic_robot():
    sc = load_scenario(DEFAULT_SCENARIO)
    assert DEFAULT_SCENARIO.stem == "realistic"
    assert sc.run.trajectory == "joint" and sc.run.duration == 20.0
    assert sc.run.initial_q == pytest.approx(Q_PAPER0)
    assert sc.run.trajectory_params.platform_x == (0.0, 0.5)
    assert sc.physics.payload.mass == 0.0
    mm = sc.physics.mismatch  # the plant is not the controller's model
    assert min(mm.link_mass) < 0.95 and max(mm.link_mass) > 1.1
    assert min(mm.k_f) <= 0.85 and max(mm.k_f) >= 1.15
    assert max(abs(c) for off in mm.link_com_offset for c in off) >= 0.01


def test_nominal_is_the_table_and_the_shipped_set_is_complete():
    import scenarios
    from plant_sim.physics import Physics

    assert {"nominal", "realistic", "payload", "rollers"} <= set(scenarios.names())
    assert load_scenario(scenarios.resolve("nominal")).physics == Physics()
    assert load_scenario(scenarios.resolve("rollers")).wheels == "rollers"
    assert load_scenario(scenarios.resolve("payload")).physics.payload.mass == 1.5
    assert scenarios.resolve("default") == DEFAULT_SCENARIO


def test_every_shipped_scenario_loads():
    files = sorted(SCENARIO_DIR.glob("*.toml"))
    assert len(files) >= 2
    for f in files:
        load_scenario(f)


def _write(tmp_path, text, suffix=".toml"):
    p = tmp_path / f"s{suffix}"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, key, hint", [
    ("durration = 3.0\n", "durration", "valid keys here: name, duration"),
    ("[payload]\nmas = 1.0\n", "payload.mas", "valid keys here: mass, com, inertia"),
    ("[payload]\nmass = 50.0\n", "payload.mass", "above the upper bound 10.0"),
    ("duration = -1\n", "duration", "outside [0.0, 3600.0]"),
    ("[trajectory]\nname = \"joint\"\n[trajectory.params]\nT = \"abc\"\n", "trajectory.params", "T must be a finite"),
    ("[trajectory]\nname = \"joint\"\n[trajectory.params]\nT = -5\n", "trajectory.params", "must be positive"),
    ("[trajectory]\nname = \"joint\"\n[trajectory.params]\njoints = [9]\n", "trajectory.params", "in 1..7"),
    ("[trajectory]\nname = \"ee\"\n[trajectory.params]\namplitude_y = nan\n", "trajectory.params", "finite"),
    ("[trajectory]\nname = \"ee\"\n[trajectory.params]\nradius = 0.1\n", "trajectory.params",
     "valid keys: T, amplitude_y, amplitude_z"),
    ("[gains.wheels]\nk = 1\n", "gains.wheels", "valid keys here: arm, platform, admittance"),
    ("[gains.arm]\nk_vphi = -5\n", "gains.arm", "below its lower bound"),
    ("[gains.admittance]\ndamping = 1e9\n", "gains.admittance", "outside"),
    ("[trajectory]\nname = \"circle\"\n", "trajectory.name", "hold, joint, ee, dual1, dual2"),
    ("[initial]\nq = [0.0, 3.0, 0, 0, 0, 0, 0]\n", "initial.q[1]", "joint limit"),
    ("[initial]\nq = [0.0, 0.1]\n", "initial.q", "a list of 7 numbers"),
    ("[mismatch]\nk_f = 0.0\n", "mismatch.k_f", "below the lower bound 0.05"),
    ("[mismatch]\nlink_mas = 1.1\n", "mismatch.link_mas", "link_mass"),
    ("[floor]\nfriction = \"high\"\n", "floor.friction", "expected a number"),
    ("[[ee_force]]\nt_start = 2.0\nt_end = 1.0\n", "ee_force[0].t_end", "below the lower bound 2.0"),
    ("[[ee_force]]\nt_start = 0\nt_end = 1\nshape = \"square\"\n", "ee_force[0].shape", "step, ramp, sine"),
    ("[noise]\ntheta_sdt = 1e-3\n", "noise.theta_sdt", "theta_std"),
    ("[noise]\nq_std = 1e-3\n", "noise.q_std", "renamed noise.theta_std"),
    ("[noise]\nenabled = 1\n", "noise.enabled", "true or false"),
    ("wheels = \"tracks\"\n", "wheels", "ideal, rollers"),
])
def test_malformed_file_names_the_key(tmp_path, text, key, hint):
    with pytest.raises(ScenarioError) as e:
        load_scenario(_write(tmp_path, text))
    msg = str(e.value)
    assert f": {key}:" in msg and hint in msg, msg


def test_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="syntax error"):
        load_scenario(_write(tmp_path, "duration = = 3\n"))
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_json_is_accepted_and_gains_reach_the_run_config(tmp_path):
    raw = {"duration": 2.0, "trajectory": {"name": "dual2", "params": {"R_mp": -0.2}},
           "gains": {"arm": {"K_EE": 3.0}, "platform": {"lambda_x": 4.0}}}
    sc = load_scenario(_write(tmp_path, json.dumps(raw), ".json"))
    assert sc.run.trajectory == "dual2" and sc.run.trajectory_params.R_mp == -0.2
    assert sc.run.gains_for("arm") == {"K_EE": 3.0} and sc.run.gains_for("admittance") is None
