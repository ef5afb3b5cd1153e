"""The fault-injection suite's cases as tests (quick sizes), and the injection spec."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from faultsuite.faultinject import Faults, FaultyPut
from faultsuite.faults import run_suite
from services import keys
from services.safe_stop import LATENCY_LATE_TICKS, LATENCY_TICKS


def test_fault_spec_parses_and_refuses_with_the_reason():
    f = Faults.parse(f"drop:{keys.ARM_TORQUE}:0.05,delay:{keys.WHEEL_VELOCITY}:0.005")
    assert f.drop == {keys.ARM_TORQUE: 0.05} and f.delay == {keys.WHEEL_VELOCITY: 0.005}
    for bad, why in [("drop:cmd/arm/torque:1.5", "in [0, 1]"), ("lose:cmd/arm/torque:0.1", "drop, delay or wedge"),
                     ("wedge:wheelie:1", "unknown node"),
                     ("drop:cmd/nope:0.1", "unknown stream"), ("delay:cmd/arm/torque:x", "not a number")]:
        with pytest.raises(ValueError, match=re.escape(why)):
            Faults.parse(bad)


def test_rt_pace_out_of_range_is_refused():
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="rt_pace"):
            run_suite(["gains"], rt_pace=bad)


def test_rt_probe_picks_the_fastest_pace_that_holds(monkeypatch):
    """--rt-pace auto: 1 kHz if a fault-free set holds there, else the next slower pace;
    no probe without a real-time case."""
    from types import SimpleNamespace

    from faultsuite import faults

    made = []

    class FakeRig:  # a set that latches its safe stop at 1 kHz and holds at half speed
        def __init__(self, pace):
            self.pace = pace
            made.append(pace)

        def started(self, ticks):
            return None

        def node_status(self, node):
            latched = self.pace > 0.75
            return SimpleNamespace(rate_hz=1000 * self.pace * (0.76 if latched else 1.0),
                                   counters={"estop_latched": int(latched), "latched_at": 1311 if latched else -1})

        def close(self):
            pass

    monkeypatch.setattr(faults, "rig_rt", lambda pace=1.0, env=None: FakeRig(pace))
    pace, tries = faults.probe_rt_pace()
    assert pace == 0.5 and made == [1.0, 0.5]
    assert tries[0].as_dict() == {"pace": 1.0, "held": False, "plant_rate_hz": 760.0, "latched_at": 1311}
    assert tries[1].held and tries[1].plant_rate_hz == 500.0
    made.clear()  # unlatched but missing slots (780 Hz at 1x) is not holding either
    FakeRig.node_status = lambda self, node: SimpleNamespace(rate_hz=780.0 if self.pace > 0.75 else 500.0,
                                                             counters={"estop_latched": 0})
    pace, tries = faults.probe_rt_pace()
    assert pace == 0.5 and made == [1.0, 0.5] and not tries[0].held
    made.clear()
    res = run_suite([], rt_pace=None)  # no real-time case: nothing to probe
    assert made == [] and "rt_probe" not in res


def test_a_case_whose_stop_the_host_latched_runs_again_slower_and_no_other_failure_does(monkeypatch):
    """A real-time set whose stop latched where the fault cannot have latched it is the host:
    in the start-up window, before the kill or the wedge, or again after the reset the
    restarted set had answered. The case runs again at the next slower pace, each try
    reported. A latch after the start-up window that the fault may have caused (a drop
    case's), or any failure at the slowest pace, is a failure as it is."""
    from faultsuite import faults
    from faultsuite.fault_rig import Case

    paces = []

    def latches_at_start_above_a_quarter(o):
        paces.append(o.rt_pace)
        return Case(o.rt_pace <= 0.25, {"latched_at": 501 if o.rt_pace > 0.25 else -1})

    monkeypatch.setitem(faults.CASES, "drop_20", latches_at_start_above_a_quarter)
    d = run_suite(["drop_20"], rt_pace=1.0)["cases"]["drop_20"]
    assert d["passed"] and d["rt_pace"] == 0.25 and paces == [1.0, 0.5, 0.25]
    assert d["host_retries"] == [{"rt_pace": 1.0, "latched": "at start-up", "latched_at": 501},
                                 {"rt_pace": 0.5, "latched": "at start-up", "latched_at": 501}]
    paces.clear()

    def host_latched_above_a_quarter(figures):
        return lambda o: paces.append(o.rt_pace) or Case(o.rt_pace <= 0.25, figures if o.rt_pace > 0.25 else {})

    monkeypatch.setitem(faults.CASES, "wedge_arm", host_latched_above_a_quarter(
        {"latched_at": 4731 - 70, "relatched_at": 4731, "released_by_reset": False, "host_latch": "after the reset"}))
    monkeypatch.setitem(faults.CASES, "kill_platform", host_latched_above_a_quarter(
        {"latched_at": 1310, "host_latch": "before the kill"}))
    res = run_suite(["wedge_arm", "kill_platform"], rt_pace=0.5)["cases"]
    assert paces == [0.5, 0.25, 0.5, 0.25] and all(c["passed"] and c["rt_pace"] == 0.25 for c in res.values())
    assert res["wedge_arm"]["host_retries"] == [{"rt_pace": 0.5, "latched": "after the reset", "latched_at": 4731}]
    assert res["kill_platform"]["host_retries"] == [{"rt_pace": 0.5, "latched": "before the kill", "latched_at": 1310}]
    paces.clear()

    def fails_latched_at(tick):
        return lambda o: paces.append(o.rt_pace) or Case(False, {"latched_at": tick})

    monkeypatch.setitem(faults.CASES, "drop_20", fails_latched_at(1200))
    monkeypatch.setitem(faults.CASES, "wedge_arm", fails_latched_at(501))
    res = run_suite(["drop_20"], rt_pace=0.5)
    res["cases"].update(run_suite(["wedge_arm"], rt_pace=0.25)["cases"])
    assert paces == [0.5, 0.25] and not any(c["passed"] for c in res["cases"].values())
    assert all("host_retries" not in c for c in res["cases"].values())


def _shape(v, path: str = "$") -> list[tuple[str, str]]:
    """Every key path of a JSON value, in order, with its value's JSON type."""
    if isinstance(v, dict):
        return [(path, "object")] + [p for k, x in v.items() for p in _shape(x, f"{path}.{k}")]
    if isinstance(v, list):
        return [(path, "array")] + [p for i, x in enumerate(v) for p in _shape(x, f"{path}[{i}]")]
    return [(path, type(v).__name__)]


def test_the_typed_results_print_the_json_the_dicts_did(monkeypatch):
    """`wmm faults --json` from the records (SuiteResult.to_json) is the JSON the suite's
    dict path printed before them on the same fakes and the same clock (kept in
    tests/faultsuite/data/faults_json_before_records.json, printed by that code at commit
    f5a2045): the same keys in the same order, the same types and values.
    The fakes cover the probe (a latched try, one that did not start, one that held), host
    retries at start-up and after a reset, a plain failure, a case that raised, a case that
    is not real time, the soak, and figures json can only print as strings (numpy ints)."""
    from dataclasses import FrozenInstanceError
    from types import SimpleNamespace

    import numpy as np

    from faultsuite import faults
    from faultsuite.fault_rig import Case

    class FakeRig:
        def __init__(self, pace):
            self.pace = pace

        def started(self, ticks):
            return "no plant state within 60 s" if self.pace == 0.5 else None

        def node_status(self, node):
            latched = self.pace == 1.0
            return SimpleNamespace(rate_hz=763.04 if latched else 250.0 * self.pace / 0.25,
                                   counters={"estop_latched": int(latched), "latched_at": 1311 if latched else -1})

        def close(self):
            pass

    def latches_at_start_above_a_quarter(o):
        return Case(o.rt_pace <= 0.25, {"latched_at": 501 if o.rt_pace > 0.25 else -1, "late": np.int64(3),
                                        "max_joint_error_rad": 0.0042, "latched_by": None})

    def relatches_after_reset_at_one(o):
        return Case(o.rt_pace < 1.0, {"latched_at": 4661, "relatched_at": 4731, "host_latch": "after the reset"}
                    if o.rt_pace == 1.0 else {"exit_code": 3, "detected_after_s": 1.52})

    def raises(o):
        raise RuntimeError("the rig did not start")

    clock = iter(())
    monkeypatch.setattr(faults, "rig_rt", lambda pace=1.0, env=None: FakeRig(pace))
    monkeypatch.setattr(faults, "case_soak", lambda minutes, progress=None: Case(True, {"minutes": minutes,
                                                                                        "rss_growth_mb": 1.25}))
    monkeypatch.setitem(faults.CASES, "drop_20", latches_at_start_above_a_quarter)
    monkeypatch.setitem(faults.CASES, "wedge_arm", relatches_after_reset_at_one)
    monkeypatch.setitem(faults.CASES, "kill_arm", lambda o: Case(False, {"latched_at": 1200,
                                                                         "ticks_to_safe_stop": None}))
    gains = {"arm-0": {"edit": {"k_vphi": "-5"}, "refused": True}, "arm-unchanged": True}
    monkeypatch.setitem(faults.CASES, "gains", lambda o: Case(True, gains))
    monkeypatch.setitem(faults.CASES, "fuzz", raises)
    fake_time = SimpleNamespace(monotonic=lambda: next(clock))
    monkeypatch.setattr(faults, "time", fake_time)
    names = ["drop_20", "wedge_arm", "kill_arm", "gains", "fuzz", "soak"]
    printed = {}
    golden = json.loads((Path(__file__).parent / "data" / "faults_json_before_records.json").read_text())["runs"]
    assert [g["rt_pace"] for g in golden] == [None, 1.0]
    for g in golden:  # probed (it finds 0.25), and at 1 kHz (the host retries)
        rt_pace, old, said = g["rt_pace"], g["json"], []
        clock = iter(np.arange(0.0, 100.0, 0.75))
        res = faults.run_suite_result(names, True, said.append, None, rt_pace)
        new = printed[rt_pace] = res.to_json()
        assert _shape(json.loads(new)) == _shape(json.loads(old)), rt_pace
        assert new == old, rt_pace
        assert said == g["progress"]  # the progress lines too
        with pytest.raises(FrozenInstanceError):
            res.cases[0][1].case.passed = True  # type: ignore[misc]
    probed, at_1 = (json.loads(printed[p]) for p in (None, 1.0))  # the fakes reached every branch:
    assert [t["held"] for t in probed["rt_probe"]] == [False, False, True] and "error" in probed["rt_probe"][1]
    assert "rt_probe" not in at_1 and len(at_1["cases"]["drop_20"]["host_retries"]) == 2
    assert at_1["cases"]["wedge_arm"]["host_retries"][0]["latched"] == "after the reset"
    assert at_1["cases"]["drop_20"]["late"] == "3" and "rt_pace" not in at_1["cases"]["gains"]
    assert "RuntimeError" in at_1["cases"]["fuzz"]["error"] and at_1["cases"]["soak"]["minutes"] == 1.0


def test_the_wedge_comes_past_the_start_up_window_at_every_pace():
    """At 0.25x a wedge 2 s after the first put came at tick 500, before the case's own
    check at tick 800: the case could not pass at the slowest pace, so a retry there was
    moot. The wedge's wall-clock delay follows the pace below 0.5x."""
    from faultsuite.faults import RT_PACES, wedge_after_s
    from services.clock import STARTUP_TICKS

    for pace in RT_PACES:
        ticks = wedge_after_s(pace) * 1e3 * pace  # the robot clock runs at pace x 1 kHz
        assert STARTUP_TICKS + 100 < ticks <= 2000, (pace, ticks)  # and the 800-tick check comes well before


def test_resume_steps_are_per_tick_across_missed_states():
    """A state the rig's subscriber missed must not read as a jump: 0.1 mm per tick with a
    5-tick gap is 0.1 mm per tick, and the order of arrival does not matter."""
    import numpy as np

    from faultsuite.fault_rig import max_step_per_tick

    st = [(k, 0.0, np.array([1e-4 * k, 0.0, 0.0]), np.zeros(4)) for k in (0, 1, 2, 7, 8)]
    assert max_step_per_tick(st[::-1], 2) == pytest.approx(1e-4)
    st.append((9, 0.0, np.array([1e-4 * 8 + 3e-4, 0.0, 0.0]), np.zeros(4)))  # a real jump
    assert max_step_per_tick(st, 2) == pytest.approx(3e-4)
    assert np.isnan(max_step_per_tick(st[:1], 3))


def test_tracking_scores_the_exact_state_not_the_estimate():
    """The cases' errors are the desired values against sim/truth of the same tick; the
    law's own errors (its estimates) are only reported beside them. A tick without an exact
    state, or before `since`, is not scored."""
    from types import SimpleNamespace

    import numpy as np

    from faultsuite.fault_rig import tracking

    q_d, pose_d = np.full(7, 0.5), np.array([1.0, 2.0, 0.1])
    tel = [(k, k * 1e-3, {"q_d": q_d, "pose_d": pose_d, "e_q": np.full(7, 0.03), "e_pose": np.full(3, 0.01)})
           for k in (980, 1000, 1020, 1040)]
    truth = {1000: (q_d - 0.004, pose_d - 0.002), 1020: (q_d + 0.001, pose_d),
             980: (q_d + 0.5, pose_d + 0.5)}  # 980: before `since`, 1040: no exact state
    out = tracking(SimpleNamespace(tel={"platform": tel}, truth=truth), since=0.99)
    assert out["scored_ticks"] == 2
    assert out["max_joint_error_rad"] == pytest.approx(0.004)
    assert out["max_platform_error_m"] == pytest.approx(0.002)
    assert out["max_joint_error_measured_rad"] == pytest.approx(0.03)  # the estimate's, beside it
    assert np.isnan(tracking(SimpleNamespace(tel={"platform": tel}, truth={}), since=0.0)["max_joint_error_rad"])


def test_drop_probability_is_what_was_asked():
    got: list[bytes] = []
    put = FaultyPut(Faults(drop={keys.ARM_TORQUE: 0.2}, seed=3), keys.ARM_TORQUE, got.append)
    for i in range(20000):
        put(bytes([i % 256]))
    assert abs(len(got) / 20000 - 0.8) < 0.015 and put.dropped == 20000 - len(got)


@pytest.mark.slow
@pytest.mark.realtime
def test_fuzz_gain_edits_and_observer_churn():
    """Every node survives fuzzed payloads and counts what was sent to it; bad gain
    edits are refused with the reason and change nothing; observers never hang the mesh."""
    res = run_suite(["fuzz", "gains", "churn"], quick=True)
    for name, case in res["cases"].items():
        assert case["passed"], f"{name}: {json.dumps(case)}"  # a string: pytest does not cut it
    assert res["cases"]["churn"]["hangs"] == 0
    nodes, resent = res["cases"]["fuzz"]["nodes"], res["cases"]["fuzz"]["states_resent"]
    # exact, but for the recovery's own re-sends if the flood held the loop past --stale
    assert all(0 < n["sent"] <= n["refused"] <= n["sent"] + 2 * resent and n["alive"] for n in nodes.values())


@pytest.mark.slow
@pytest.mark.realtime
def test_a_wedged_session_exits_and_a_killed_platform_is_followed_again():
    """wedge_arm: the arm's puts block for good; its session probe exits it with 75 within the
    limit, the plant latches, and restarted and reset the set runs again. kill_platform: the
    stop latches within the staleness limit, holds until the reset, and the reset releases
    it (before, the admittance refused the restarted platform's far-ahead ticks for good and
    the stop re-latched), and the set resumes without a jump: the restarted platform learns
    from the plant's status that the robot is held and holds its reference from the latch
    tick (before: a wheel-rate step of 1.1-1.5 rad/s per tick at resume).

    At half the real-time rate (--rt-pace 0.5): a shared 2-core CI host cannot always hold
    four processes at 1 kHz (measured on one: the set latched at start-up, or re-latched at
    the reset because the restarted node's neighbours lagged 50 ticks; at 0.5 both cases
    pass there). Every limit checked here counts ticks or is the probe's own wall clock."""
    res = run_suite(["wedge_arm", "kill_platform"], rt_pace=0.5)
    wedge, kill = res["cases"]["wedge_arm"], res["cases"]["kill_platform"]
    assert wedge["passed"], json.dumps(wedge)
    assert kill["passed"], json.dumps(kill)
    pace = kill["rt_pace"]
    assert 800 * pace <= kill["plant_rate_hz"] <= 1040 * pace, kill  # the plant's clock ran at pace x 1 kHz


@pytest.mark.slow
@pytest.mark.realtime
def test_lost_messages_keep_the_loop_stable_and_a_late_stream_stops_the_robot():
    """drop_20: a fifth of every control stream lost at random, the loop stays stable (no
    stop, joint error < 0.02 rad); delay_50ms: arm torques 50 ticks late latch the safe stop
    (late or stale, whichever comes first); delay_20ms, below the stale limit but past the
    law's latency limit, latches it as late, LATENCY_LATE_TICKS after its first late tick.
    Quick sizes at 0.5x, as the kill and wedge cases above (delay_1ms / delay_5ms, which must
    hold, run in `wmm faults`: on a loaded host a 100 ms stall of a process latches them)."""
    res = run_suite(["drop_20", "delay_20ms", "delay_50ms"], quick=True, rt_pace=0.5)
    drop, late, stale = (res["cases"][c] for c in ("drop_20", "delay_20ms", "delay_50ms"))
    assert drop["passed"] and not drop["latched"], json.dumps(drop)
    assert stale["passed"] and stale["latched"] and stale["finite"], json.dumps(stale)
    assert late["passed"] and late["latched"] and late["finite"], json.dumps(late)
    assert "late command stream" in late["latched_by"] and "cmd/arm/torque" in late["latched_by"], late
    # late from the first answer on: the run starts LATENCY_TICKS + 1 ticks or so in
    assert LATENCY_LATE_TICKS <= late["latched_at"] <= LATENCY_TICKS + LATENCY_LATE_TICKS + 40, late
    assert np.isfinite(late["max_joint_error_before_latch_rad"]), late  # the swing the stop ended is scored


def test_tracking_scores_the_true_state_within_its_window():
    """`tracking` takes the desired joints of the platform's telemetry against sim/truth of
    the same tick, only between `since` and `until`: the delay cases score the swing before
    their latch apart from the held phase after it."""
    from types import SimpleNamespace as NS

    from faultsuite.fault_rig import tracking

    q_d = np.zeros(7)
    tel = [(k, k * 1e-3, {"q_d": q_d, "pose_d": np.zeros(3), "e_q": np.full(7, 1e-6)}) for k in (100, 500, 900)]
    truth = {100: (np.full(7, 0.01), np.zeros(3)), 500: (np.full(7, 0.3), np.zeros(3)),
             900: (np.full(7, 0.05), np.zeros(3))}
    rig = NS(tel={"platform": tel}, truth=truth)
    assert tracking(rig, 0.0, 0.2)["max_joint_error_rad"] == pytest.approx(0.01)
    assert tracking(rig, 0.0)["max_joint_error_rad"] == pytest.approx(0.3)
    assert tracking(rig, 0.6)["max_joint_error_rad"] == pytest.approx(0.05)
    assert tracking(rig, 0.0, 0.2)["max_joint_error_measured_rad"] == pytest.approx(1e-6)  # the estimate, apart


def test_wmm_faults_keeps_its_json_and_an_unwritable_folder_is_not_fatal(tmp_path, monkeypatch, capsys):
    """Every run's result is kept (a failure seen once can be read afterwards), the same
    text as the last stdout line; a folder that cannot be written is said, not fatal."""
    import json

    from faultsuite import cli as cmd
    from faultsuite.fault_rig import Case
    from faultsuite.faults import CaseResult, SuiteResult

    monkeypatch.setattr(cmd, "run_suite_result", lambda *a, **k: SuiteResult((("gains", CaseResult(Case(False))),)))
    assert cmd.main(["--cases", "gains", "--json", "--save", str(tmp_path / "kept")]) == 1
    out, err = capsys.readouterr()
    (kept,) = (tmp_path / "kept").iterdir()
    assert kept.read_text().strip() == out.strip().splitlines()[-1] and json.loads(kept.read_text())["passed"] is False
    assert f"result kept in {kept}" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cmd.main(["--cases", "gains", "--json", "--save", str(blocker / "sub")]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out.strip().splitlines()[-1])["passed"] is False and "cannot keep the result" in err


@pytest.mark.parametrize("delay_ms, line, host", [
    (1, f'"msg": "stale command stream, safe stop", "stream": "{keys.WHEEL_VELOCITY}", "age_ticks": 51', True),
    (5, f'"msg": "stale command stream, safe stop", "stream": "{keys.ARM_TORQUE}", "age_ticks": 51', True),
    (5, f'"msg": "late command stream, safe stop", "stream": "{keys.ARM_TORQUE}", "age_ticks": 9', False),
    (20, f'"msg": "stale command stream, safe stop", "stream": "{keys.ARM_TORQUE}", "age_ticks": 51', False)])
def test_a_stale_stop_in_a_delay_the_arm_holds_is_tagged_for_the_host_retry(monkeypatch, delay_ms, line, host):
    """A delay within the arm's margin makes at most LATENCY_TICKS of a command's age: a
    stale latch (more than 50 ticks) there is a host stall, and the case runs again slower.
    A latency-stop latch is not (the host adding a tick for 500 ms is what the law cannot
    take), nor a stale one in a delay past the margin."""
    from types import SimpleNamespace as NS

    from faultsuite import faults

    rig = NS(started=lambda n: None, tick=lambda: 3600, wait_tick=lambda *a, **k: True, states=[], close=lambda: None,
             status=lambda n: {"estop_latched": 1, "latched_at": 3538, "late": 0, "late_run_max": 47},
             latch_reason=lambda: "{" + line + "}")
    monkeypatch.setattr(faults, "rig_rt", lambda env, pace: rig)
    monkeypatch.setattr(faults, "tracking", lambda r, since, until=None: {"max_joint_error_rad": 0.0027})
    case = faults.case_delay(delay_ms * 1e-3, seconds=1.0, pace=0.5)
    assert not case.passed  # tagged or not, the try itself fails; the retry decides
    assert (faults.host_latch(case) == "stale in a delay within the margin") is host
    assert host or faults.host_latch(case) is None


def test_a_stop_that_latches_again_after_the_reset_is_tagged_for_the_host_retry(monkeypatch):
    """Rig.restart_and_reset: the restarted set answered, was reset, and latched again: the
    figures say where (`host_latch`, read by faults.host_latch) and which tick."""
    from types import SimpleNamespace as NS

    from faultsuite import fault_rig
    from faultsuite.fault_rig import Case
    from faultsuite.faults import host_latch

    monkeypatch.setattr(fault_rig, "respawn", lambda child, endpoints: None)
    status = iter([{"estop_latched": 1}, {"estop_latched": 1, "latched_at": 4731}])
    rig = NS(child=lambda n: {"popen": {"env": None}}, endpoints=[], wait_live=lambda *a, **k: True,
             commands_flowing=lambda since: True, status=lambda n: next(status), tick=lambda: 4661,
             run_control=lambda c: None, log_size=lambda: 0, wait_tick=lambda *a, **k: True,
             log_since=lambda n: "stale command stream")
    out = fault_rig.Rig.restart_and_reset(rig, "arm", resume_ticks=1000)
    assert out["relatched_at"] == 4731 and not out["released_by_reset"]
    assert host_latch(Case(False, {"latched_at": 3000, **out})) == "after the reset"
