"""The baselines' tuning scan (experiments.baseline_tuning) and the saturation diagnosis the
report states when a run is not stable (experiments.experiments)."""

import tomllib

import numpy as np
import pytest

from experiments.baseline_tuning import BASELINES, LADDER, TUNING_SCENARIO, choose, run_rung
from experiments.diagnosis import describe_miss, peak_context, saturation_diagnosis
from experiments.experiments import target_misses
from experiments.records import PeakContext, SaturatedBefore, TargetMiss
from scenarios import resolve
from vdc_core.baselines.controllers import DEFAULT_GAINS


def test_the_tuning_scenario_is_the_realistic_robot_on_its_own_trajectory():
    tune = tomllib.loads(TUNING_SCENARIO.read_text())
    real = tomllib.loads(resolve("realistic").read_text())
    own = {"name", "duration", "seed", "trajectory"}
    assert {k: v for k, v in tune.items() if k not in own} == {k: v for k, v in real.items() if k not in own}
    # none of the experiments' trajectories: every joint moves, joint 1 too
    assert tune["trajectory"]["name"] == "joint" and tune["trajectory"]["params"]["joints"] == [1, 2, 3, 4, 5, 6, 7]


def _row(c, w, ok):
    return {"controller": c, "w_arm": w, "stable": ok}


def test_choose_takes_the_highest_rung_every_baseline_holds():
    rows = [_row("a", 4, False), _row("a", 6, True), _row("a", 8, True), _row("a", 10, False),
            _row("b", 4, True), _row("b", 6, True), _row("b", 8, False)]
    assert choose(rows) == 6  # 4: a lags; 8: b fails
    assert choose([_row("a", 4, False), _row("b", 4, True)]) is None


def test_the_diagnosis_separates_an_oscillation_from_the_load():
    """A 35 Hz ripple growing into a 39 N m limit on a 10 N m load: the joint, the start, a
    slow part near 10/39 of the limit (the clipped peaks pull it down), and the ripple's frequency."""
    t = np.arange(0, 4.0, 1e-3)
    lim = np.array([39.0, 9.0])
    grow = np.minimum(1.0, np.exp((t - 3.0) * 3.0))
    tau = np.stack([np.clip(10.0 + 32.0 * grow * np.sin(2 * np.pi * 35.0 * t), -39, 39), 1.0 + 0 * t], axis=1)
    (d,) = saturation_diagnosis(tau, lim)
    assert d.joint == 1 and d.limit == 39.0 and abs(d.ripple_hz - 35.0) <= 1.0
    assert 2.0 < d.first_s < 3.5 and 0.15 < d.slow_share < 0.28
    assert list(d.as_dict()) == ["joint", "limit", "fraction", "first_s", "slow_share", "ripple_rms", "ripple_hz"]
    # a static load at the limit: slow share ~1, no ripple to speak of
    (d,) = saturation_diagnosis(np.stack([39.0 + 0 * t, 0 * t], 1), lim)
    assert d.slow_share == pytest.approx(1.0, abs=0.06) and d.ripple_rms < 3.0


def test_target_misses_say_by_how_much():
    m = {"ee_y": {"e_max": 1.6e-3, "l1": 0.3e-3, "rms": 0.4e-3}, "ee_x": {"e_max": 1e-3, "l1": 0.1e-3, "rms": 0.1e-3},
         "mp_x": {"e_max": 0.1, "l1": 0.05, "rms": 0.06}, "mp_y": {"e_max": 0.01, "l1": 0.005, "rms": 0.006}}
    miss = target_misses("dual2", "vdc", m)
    assert [(x.signal, x.metric) for x in miss] == [("ee_y", "e_max"), ("ee_y", "rms")]
    assert miss[0].over == pytest.approx(1.6 / 0.95 - 1, abs=1e-3)
    assert miss[0].as_dict() == {"signal": "ee_y", "metric": "e_max", "ours": 1.6e-3, "paper": 0.95e-3,
                                 "over": miss[0].over}  # no peak context until the run adds it
    assert target_misses("dual2", "pid", m) == ()  # the paper has no pid row there


def test_a_peak_is_placed_against_the_saturation_before_it():
    """An error of 0.1 mm with one 1 mm spike at t = 3 s; joint 2 at its limit over the
    0.1 s before the spike: the context names joint 2 for half the 0.2 s window, and the
    error away from the saturation is the 0.1 mm floor."""
    t = np.arange(0, 5.0, 1e-3)
    e = 1e-4 * np.sin(7 * t)
    e[3000] = 1e-3
    tau = np.zeros((len(t), 7))
    tau[2900:3000, 1] = 39.0
    lim = np.array([39.0] * 4 + [9.0] * 3)
    c = peak_context(e, t, tau, lim)
    assert c.at_s == 3.0 and c.saturated_before == (SaturatedBefore(joint=2, share=0.5),)
    assert c.e_max_unsaturated == pytest.approx(1e-4, abs=1e-6)
    assert c.clear_share == pytest.approx(1 - 0.6 / 5.0, abs=1e-3)  # 2.9 s to 3.5 s shadowed
    miss = TargetMiss("ee_y", "e_max", 1e-3, 0.5e-3, 1.0, peak=c)
    assert list(miss.as_dict()) == ["signal", "metric", "ours", "paper", "over", "at_s", "saturated_before",
                                    "e_max_unsaturated", "clear_share"]  # the peak's keys after the miss's
    assert miss.as_dict()["saturated_before"] == [{"joint": 2, "share": 0.5}]
    text = describe_miss(miss, lambda s, v: f"{v * 1e3:.2f} mm")
    assert "t = 3.00 s, joint 2 at its limit in 50% of the 0.2 s before" in text
    assert "at most 0.10 mm from 0.5 s after any saturated tick on (88% of the run)" in text
    assert peak_context(e, t, np.zeros((0, 7)), lim).as_dict() == {
        "at_s": 3.0, "saturated_before": [], "e_max_unsaturated": None, "clear_share": 1.0}
    assert peak_context(e, t, np.zeros((0, 7)), lim) == PeakContext(3.0)


@pytest.mark.slow
@pytest.mark.cpu
def test_the_shipped_bandwidth_holds_with_and_without_the_actuator_damping():
    """6 s of the tuning run (the 4 s move and 2 s of hold): the shipped w_arm, the top of
    the ladder, holds for every baseline. Without the actuator interface's spring damping the
    same w holds too, now that the joints report their motor side: the link-side estimate's
    rate, dtheta - d(tau_t)/dt / k_f, damps the spring mode by itself (docs/baselines.md; with
    version 1's link-side q it saturated joint 1, 50-64 % at 10-12 rad/s)."""
    w = DEFAULT_GAINS["pid"].w_arm
    assert all(DEFAULT_GAINS[c].w_arm == w for c in BASELINES) and w == max(LADDER)
    at = [run_rung(c, w, duration=6.0) for c in BASELINES]
    assert all(r["stable"] for r in at), [(r["controller"], r["reasons"]) for r in at]
    assert choose(at) == w
    bare = run_rung("asmc", w, duration=6.0, d_torque=0.0)
    assert bare["stable"] and not bare["saturation"], (bare["reasons"], bare["saturation"])
