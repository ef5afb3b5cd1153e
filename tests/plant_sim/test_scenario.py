"""Scenario files: the shipped ones load, malformed ones fail with the key named."""

from __future__ import annotations

import json

import pytest

from plant_sim.scenario import DEFAULT_SCENARIO, SCENARIO_DIR, ScenarioError, load_scenario
from vdc_core.robot_params import Q_PAPER0


def test_default_is_the_papers_joint_experiment():
    sc = load_scenario(DEFAULT_SCENARIO)
    assert sc.trajectory.name == "joint" and sc.duration == 20.0
    assert sc.initial_q == pytest.approx(Q_PAPER0)
    assert sc.trajectory.params["platform_x"] == [0.0, 0.5]
    assert sc.physics.payload.mass == 0.0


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
    ("duration = -1\n", "duration", "below the lower bound 0.0"),
    ("[trajectory]\nname = \"circle\"\n", "trajectory.name", "hold, joint, ee, dual1, dual2"),
    ("[initial]\nq = [0.0, 3.0, 0, 0, 0, 0, 0]\n", "initial.q[1]", "joint limit"),
    ("[initial]\nq = [0.0, 0.1]\n", "initial.q", "a list of 7 numbers"),
    ("[mismatch]\nk_f = 0.0\n", "mismatch.k_f", "below the lower bound 0.05"),
    ("[mismatch]\nlink_mas = 1.1\n", "mismatch.link_mas", "link_mass"),
    ("[floor]\nfriction = \"high\"\n", "floor.friction", "expected a number"),
    ("[[ee_force]]\nt_start = 2.0\nt_end = 1.0\n", "ee_force[0].t_end", "below the lower bound 2.0"),
    ("[[ee_force]]\nt_start = 0\nt_end = 1\nshape = \"square\"\n", "ee_force[0].shape", "step, ramp, sine"),
    ("[noise]\nq_sdt = 1e-3\n", "noise.q_sdt", "q_std"),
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


def test_json_is_accepted_and_gains_pass_through(tmp_path):
    raw = {"duration": 2.0, "trajectory": {"name": "dual2", "params": {"R_mp": -0.2}},
           "gains": {"arm": {"K_EE": 3.0}, "anything": [1, 2]}}
    sc = load_scenario(_write(tmp_path, json.dumps(raw), ".json"))
    assert sc.trajectory.name == "dual2" and sc.trajectory.params == {"R_mp": -0.2}
    assert sc.gains == raw["gains"]
