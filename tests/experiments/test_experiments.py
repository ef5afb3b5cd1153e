"""`wmm experiment` / `wmm report`: metrics, the JSON contract, every controller on short
runs through the service nodes, and (slow) every controller's full-length runs."""

import json
from dataclasses import replace

import numpy as np
import pytest

from experiments.cli import main as experiment_main
from experiments.cli import report_main
from experiments.diagnosis import describe_miss, describe_saturation
from experiments.experiments import (
    EXPERIMENTS,
    RATED_TORQUE,
    metrics,
    run_experiment,
    summary,
    target_misses,
    torque_quality,
)
from experiments.records import ExperimentResult, PeakContext, SaturatedBefore, SaturatedJoint, TargetMiss
from experiments.tables import table_md
from services.nodes.baseline import CONTROLLER_KINDS
from tests.system.runs import shared

BASELINES = [c for c in CONTROLLER_KINDS if c != "vdc"]


def _vdc(name: str) -> dict[str, dict[str, float]]:
    """VDC's full-length metrics off the run tests/system shares (identical to
    run_experiment's: the same nodes in lockstep, the same truth; checked bit for bit)."""
    if name == "joint":
        run, cols = shared("realistic"), (1, 3, 5, 7)
    else:
        run, cols = shared("realistic", "ee", 30.0, every=500), (0, 1, 2)
    n = int(round(EXPERIMENTS[name].duration * 1000)) + 1
    return {s: metrics(run.E[:n, c]) for s, c in zip(EXPERIMENTS[name].signals, cols, strict=True)}


def test_metrics_are_the_papers_definitions():
    """A sine of amplitude A over whole periods: e_M = A, L1 = 2A/pi, L2 = A/sqrt(2)."""
    t = np.arange(0, 2.0, 1e-4)
    m = metrics(3e-3 * np.sin(2 * np.pi * t))
    assert m["e_max"] == pytest.approx(3e-3, rel=1e-6)
    assert m["l1"] == pytest.approx(2 * 3e-3 / np.pi, rel=1e-4)
    assert m["rms"] == pytest.approx(3e-3 / np.sqrt(2), rel=1e-4)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid: joint, ee, dual1, dual2"):
        run_experiment("circle")
    with pytest.raises(ValueError, match="valid: vdc, pid, asmc, nnsmc, ctc"):
        run_experiment("joint", "lqr")


@pytest.mark.parametrize("controller", CONTROLLER_KINDS)
def test_every_controller_tracks_the_joint_experiment_stably(controller):
    """1 s of eq. (87) on the realistic plant: finite, true errors, small (the references
    start at rest, so every working controller stays within a few mrad / mm); stable, and
    without torque saturation. One run per controller for both."""
    r = run_experiment("joint", controller, duration=1.0)
    assert "non-finite state or error" not in r.reasons
    assert r.errors == "true" and r.scenario == "realistic"
    assert set(r.metrics) == set(EXPERIMENTS["joint"].signals)
    for s, m in r.metrics.items():
        assert 0 < m["rms"] <= m["e_max"] < 5e-3, (s, m)
        assert m["l1"] <= m["rms"] + 1e-15
    assert r.stable, r.reasons
    assert r.saturated_fraction <= 0.01


@pytest.mark.parametrize("name", ["ee", "dual1", "dual2"])
def test_task_space_experiments_run_for_vdc_and_a_baseline(name):
    for c in ("vdc", "ctc"):
        r = run_experiment(name, c, duration=0.5)
        assert not [x for x in r.reasons if "saturated" not in x], (c, r.reasons)
        assert set(r.metrics) == set(EXPERIMENTS[name].signals)
        assert all(np.isfinite(v) for m in r.metrics.values() for v in m.values())


def test_cli_prints_the_json_last_and_writes_the_outputs(tmp_path, capsys):
    rc = experiment_main(["joint", "--controller", "pid", "--duration", "0.3", "--json", "--no-progress",
                          "--out-dir", str(tmp_path)])
    assert rc == 0
    v = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"experiment", "controller", "scenario", "duration_s", "stable", "metrics"} <= set(v)
    assert v["experiment"] == "joint" and v["controller"] == "pid" and v["duration_s"] == 0.3
    assert set(v["metrics"]["joint2"]) == {"e_max", "l1", "rms"}
    assert json.loads((tmp_path / "metrics.json").read_text())["metrics"] == v["metrics"]
    assert "| **pid**" in (tmp_path / "table.md").read_text()
    for f in ("desired_vs_actual", "errors", "joint_positions", "paths", "estimates"):
        assert (tmp_path / f"{f}.png").read_bytes()[:4] == b"\x89PNG"


def test_progress_bar_reports_sim_time_and_rtf(capsys):
    run_experiment("joint", "vdc", duration=0.2, progress=True)
    err = capsys.readouterr().err
    assert "0.20/0.2 s" in err and "rtf" in err


def test_report_writes_one_markdown_with_every_run(tmp_path):
    rc = report_main(["--out-dir", str(tmp_path), "--experiments", "joint", "--controllers", "vdc,pid",
                      "--duration", "0.2", "--no-progress"])
    runs = json.loads((tmp_path / "results.json").read_text())
    assert set(runs) == {"joint/vdc", "joint/pid"}
    assert rc == (0 if all(r["stable"] for r in runs.values()) else 1)
    text = (tmp_path / "report.md").read_text()
    assert "| **vdc**" in text and "| **pid**" in text and "vdc (paper)" in text
    assert (tmp_path / "joint" / "pid" / "errors.png").exists()
    for key, v in runs.items():  # each entry is the run's JSON object, as its metrics.json holds it
        assert list(v) == JSON_KEYS
        assert json.loads((tmp_path / key / "metrics.json").read_text()) == v


# The JSON object of `wmm experiment --json`, metrics.json and a results.json entry: its keys in
# this order (and those of its parts), as the dicts before the records gave them.
JSON_KEYS = ["experiment", "controller", "scenario", "duration_s", "stable", "metrics", "errors",
             "saturated_fraction", "saturation", "torque", "misses", "reasons", "wall_s"]
TORQUE_KEYS = ["f_cut_hz", "dt_s", "commands", "joints"]
JOINT_KEYS = ["joint", "rated", "tau_hf_rms", "tau_hf_share", "dtau_rms", "saturated_share"]
SATURATION_KEYS = ["joint", "limit", "fraction", "first_s", "slow_share", "ripple_rms", "ripple_hz"]
MISS_KEYS = ["signal", "metric", "ours", "paper", "over"]
PEAK_KEYS = ["at_s", "saturated_before", "e_max_unsaturated", "clear_share"]


def test_the_record_is_the_json_the_cli_prints(capsys):
    """A short in-process run's record serialises to the line `wmm experiment --json` prints
    for the same run: the same keys in the same order, the same values, the same bytes but
    the wall time (the runs are deterministic). Its figures are the run's own: the metrics of
    its error series, the torque figures of the commands it sent; no time series in it."""
    r = run_experiment("joint", "pid", duration=0.3)
    assert experiment_main(["joint", "--controller", "pid", "--duration", "0.3", "--json", "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    mine = json.loads(r.to_json())
    assert list(printed) == list(mine) == JSON_KEYS
    assert mine == r.as_dict() == summary(r)
    assert {k: v for k, v in mine.items() if k != "wall_s"} == {k: v for k, v in printed.items() if k != "wall_s"}
    assert json.dumps(printed | {"wall_s": r.wall_s}) == r.to_json()  # byte for byte
    sig = EXPERIMENTS["joint"].signals
    assert list(mine["metrics"]) == list(sig)
    assert all(list(m) == ["e_max", "l1", "rms"] for m in mine["metrics"].values())
    assert mine["metrics"] == {s: metrics(r.series.E[s]) for s in sig}
    tau = r.series.tau
    assert list(mine["torque"]) == TORQUE_KEYS and mine["torque"]["commands"] == len(tau) >= 300
    want = torque_quality(tau, RATED_TORQUE)
    for j, d in enumerate(mine["torque"]["joints"]):
        assert list(d) == JOINT_KEYS and d["joint"] == j + 1
        assert [d[k] for k in JOINT_KEYS[2:]] == [float(want[k][j]) for k in JOINT_KEYS[2:]]
    assert mine["saturated_fraction"] == float(np.mean(np.any(np.abs(tau) >= RATED_TORQUE - 1e-9, axis=1)))
    assert mine["misses"] == [x.as_dict() for x in target_misses("joint", "pid", mine["metrics"])]
    assert mine["reasons"] == [] and mine["stable"] and mine["errors"] == "true"
    assert "series" not in mine


def test_a_record_round_trips_what_the_report_needs():
    """A record read back from its JSON (metrics.json, a results.json entry) is the record
    but its series: the same JSON, the same report table and findings, the same page cells;
    also with a saturated joint and a peak's context in it (the parts a short run lacks)."""
    from experiments.cli import _value
    from experiments.results_page import baselines_md, tracking_md

    r = run_experiment("joint", "vdc", duration=0.2)
    peak = PeakContext(0.1, (SaturatedBefore(6, 0.25),), 1.5e-4, 0.75)
    rich = replace(r, stable=False, reasons=("torque saturated in 2.0% of ticks (limit 1%)",),
                   saturation=(SaturatedJoint(6, 9.0, 0.02, 0.12, 0.93, 0.4, None),),
                   misses=(TargetMiss("joint2", "e_max", 2e-3, 1e-3, 1.0, peak),
                           TargetMiss("joint4", "rms", 2e-3, 1e-3, 1.0)))
    for rec in (r, rich):
        d = json.loads(rec.to_json())
        back = ExperimentResult.from_dict(d)
        assert back == rec and back.series is None and back.to_json() == rec.to_json()
        assert table_md([back]) == table_md([rec])
        assert describe_saturation(back.saturation) == describe_saturation(rec.saturation)
        assert [describe_miss(x, _value) for x in back.misses] == [describe_miss(x, _value) for x in rec.misses]
        results = {"joint/vdc": rec}
        assert baselines_md({"joint/vdc": back}, ["joint"], ["vdc"]) == baselines_md(results, ["joint"], ["vdc"])
        assert tracking_md({"joint/vdc": back}, ["joint"], [("realistic", "vdc")]) == \
            tracking_md(results, ["joint"], [("realistic", "vdc")])
    d = json.loads(rich.to_json())
    assert [list(x) for x in d["saturation"]] == [SATURATION_KEYS]
    assert [list(x) for x in d["misses"]] == [MISS_KEYS + PEAK_KEYS, MISS_KEYS]
    assert d["misses"][0]["saturated_before"] == [{"joint": 6, "share": 0.25}]
    assert "UNSTABLE" in table_md([ExperimentResult.from_dict(d)])


def test_record_writes_every_cut_stream_and_the_states_of_the_run(tmp_path, capsys):
    from record_replay.record import read_mcap
    from services.messages import PlantTruth, decode

    out = tmp_path / "run.mcap"
    r = run_experiment("joint", "vdc", duration=0.1, record=str(out))
    msgs = list(read_mcap(out))
    topics = {m.topic for m in msgs}
    assert {"wmm/default/plant/state", "wmm/default/sim/truth", "wmm/default/cmd/arm/torque",
            "wmm/default/cmd/wheels/velocity", "wmm/default/vcp/Pp/force"} <= topics
    truth = [decode(m.data, PlantTruth) for m in msgs if m.topic.endswith("sim/truth")]
    assert [s.tick for s in truth] == list(range(len(truth)))  # every tick, in order
    assert np.array_equal(np.array([s.q for s in truth]), r.series.q)  # the states it was scored on
    times = [m.log_time for m in msgs if m.topic.endswith("plant/state")]
    assert np.allclose(np.diff(times), 1e6)  # the simulated 1 ms clock: replays at sim speed
    with pytest.raises(ValueError, match="--record needs --topology inprocess"):
        run_experiment("joint", "vdc", duration=0.1, topology="separate", record=str(out))


@pytest.mark.slow
@pytest.mark.cpu
@pytest.mark.parametrize("name", [pytest.param("ee", marks=pytest.mark.xdist_group("ee_30s")), "dual1"])
def test_full_task_space_runs_of_the_baselines_are_stable_and_vdc_leads_the_circle(name):
    """The full-length circle (15 s) and dual scenario 1 (20 s), every baseline: each is
    stable (through the actuator interface that damps the joints' spring mode; without it
    they saturated in 50-82 % of the ticks). On the circle VDC's max error is the lowest
    in every signal, the issue's target there (dual 1's is Table IV: tests/system)."""
    runs = {c: run_experiment(name, c) for c in BASELINES}
    assert all(r.stable for r in runs.values()), {c: (r.reasons, r.saturation) for c, r in runs.items()}
    if name == "ee":
        vdc = _vdc(name)
        for s in EXPERIMENTS[name].signals:
            best = min(r.metrics[s]["e_max"] for r in runs.values())
            assert vdc[s]["e_max"] < best, (s, vdc[s]["e_max"], best)


@pytest.mark.slow
@pytest.mark.cpu
@pytest.mark.xdist_group("joint_20s")
def test_full_joint_runs_are_stable_and_vdc_has_the_lowest_rms_in_every_column():
    """eq. (87), 20 s, every controller: each stable, and VDC's RMS the lowest in every
    column, the issue's target (measured, VDC against the best baseline: joints 2 / 4 / 6
    0.068 / 0.149 / 0.289 against 1.63 / 1.83 / 1.69 mrad; platform x 0.117 against ctc's
    0.119 mm, a thin margin: every controller drives the platform through the same
    admittance and localisation)."""
    runs = {c: run_experiment("joint", c) for c in BASELINES}
    assert all(r.stable for r in runs.values()), {c: r.reasons for c, r in runs.items()}
    vdc = _vdc("joint")
    assert shared("realistic").saturated <= 0.01 and all(np.isfinite(m["rms"]) for m in vdc.values())
    for s in EXPERIMENTS["joint"].signals:
        best = min(r.metrics[s]["rms"] for r in runs.values())
        assert vdc[s]["rms"] < best, (s, vdc[s]["rms"], best)


# Table IV, scenario 2, VDC [m]: e_M, L1, L2 of the EE and the platform, x and y.
TABLE_IV_S2 = {"ee_x": (4.74e-3, 0.64e-3, 0.99e-3), "ee_y": (0.95e-3, 0.32e-3, 0.39e-3),
               "mp_x": (257.05e-3, 82.79e-3, 128.83e-3), "mp_y": (41.49e-3, 9.05e-3, 16.08e-3)}


@pytest.mark.slow
@pytest.mark.cpu
def test_full_dual2_runs_are_stable_the_platform_gives_way_and_vdc_is_within_table_iv():
    """V-D scenario 2, 20 s, every controller. The platform gives way (about 256 mm in x, as
    in the paper's 257) and the EE keeps its accuracy. Every run is stable and saturates no
    tick, and VDC meets every Table IV index, with EE peaks under half the best baseline's,
    and a command within the torque budget on every joint (at most 5 % of the rating above
    50 Hz). Measured, VDC: EE x 0.74 / 0.24 / 0.28 mm, y 0.59 / 0.22 / 0.26 mm, platform x
    255.5 / 81.1 / 127.5 mm, y 38.7 / 7.7 / 14.6 mm; above 50 Hz at most 3.1 % (joint 2).
    With the task level's Jacobians at the measured posture (before decision 46) joint 6
    carried 5.6 % there, the arm stretched out and J^+ amplifying the sensors' noise.
    Before the 13 N m bound of joints 5-7 (docs/decisions.md 41), every controller saturated
    joint 6 at 9 N m by its load (VDC in 1.4 % of ticks). Before the filtered (J2 N1)^+
    (decision 11), VDC's EE y peaked at 1.49 mm and its platform y at 70 mm."""
    runs = {c: run_experiment("dual2", c) for c in CONTROLLER_KINDS}
    assert all(r.stable and r.saturated_fraction == 0.0 for r in runs.values()), {c: r.reasons for c, r in runs.items()}
    assert all(r.metrics["mp_x"]["e_max"] >= 0.2 for r in runs.values())  # the platform gives way
    share = np.array([j.tau_hf_share for j in runs["vdc"].torque.joints])
    assert np.all(share <= 0.05), share
    vdc = runs["vdc"].metrics
    for s, paper in TABLE_IV_S2.items():
        m = vdc[s]
        assert np.all(np.array([m["e_max"], m["l1"], m["rms"]]) <= paper), (s, m)
    # EE x within 1.6x of what this code achieves
    x = vdc["ee_x"]
    assert np.all(np.array([x["e_max"], x["l1"], x["rms"]]) <= [1.3e-3, 0.3e-3, 0.4e-3]), x
    for s in ("ee_x", "ee_y"):
        best = min(r.metrics[s]["e_max"] for c, r in runs.items() if c != "vdc")
        assert vdc[s]["e_max"] < 0.5 * best, (s, vdc[s]["e_max"], best)


def test_baseline_gains_apply_in_process_only():
    """A gain set handed to run_experiment reaches the baseline's controllers; a distributed
    run, whose nodes start with their shipped gains, refuses it rather than ignore it."""
    from vdc_core.baselines.controllers import DEFAULT_GAINS

    soft = replace(DEFAULT_GAINS["pid"], w_arm=4.0)
    # 1 s: over the first few hundred ms the error is the start's (the spring's torsion at reset,
    # which the joint positions keep, docs/decisions.md 45), not the loop's lag
    a = run_experiment("joint", "pid", duration=1.0)
    b = run_experiment("joint", "pid", duration=1.0, baseline_gains=soft)
    assert all(b.metrics[j]["e_max"] > a.metrics[j]["e_max"] for j in ("joint2", "joint4", "joint6"))  # it lags more
    with pytest.raises(ValueError, match="baseline_gains needs topology inprocess"):
        run_experiment("joint", "pid", topology="separate", baseline_gains=soft)
