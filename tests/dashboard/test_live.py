"""The REST API against the real services over zenoh (`wmm up` subprocess, loopback)."""

from __future__ import annotations

import time
import tomllib

import numpy as np
import pytest

from plant_sim.noise import WHEEL_QUANTUM
from tests.dashboard.conftest import NODES
from vdc_core.robot_params import CONTROL_DT

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # rates, push rates


def _wait(pred, timeout: float, every: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(every)
    return pred()


def _omega_after(stack, t0: float) -> np.ndarray:
    """Admittance telemetry omega [rad/s] of the samples with sim time > t0, shape (n, 4)."""
    (panel,) = [p for p in stack.get("/api/plots")["panels"] if p["node"] == "admittance" and p["kind"] == "other"]
    lines = [ln for ln in panel["lines"] if ln["label"].startswith("omega[")]
    t = panel["t"][-len(lines[0]["y"]):]  # the lines end at the panel's newest sample time
    keep = [i for i, ti in enumerate(t) if ti > t0]
    return np.array([[ln["y"][i] for ln in lines] for i in keep])


def test_status_names_every_live_node_with_rate_and_counters(stack):
    def rates_known():  # each node measures its rate over its last seconds
        st = stack.get("/api/status")
        rates = all(st["nodes"][n].get("rate_hz", 0) > 100 for n in NODES)
        return st if rates and "telemetry/arm" in st["streams"] else None

    st = _wait(rates_known, 10.0) or stack.get("/api/status")
    for n in NODES:
        assert st["nodes"][n]["live"], n
        assert st["nodes"][n]["rate_hz"] > 100, (n, st["nodes"][n])
        assert {"tick", "bad_messages"} <= set(st["nodes"][n]["counters"])
    assert st["streams"]["plant/state"]["received"] > 0
    assert st["streams"]["telemetry/arm"]["received"] > 0


def test_accepted_gain_is_acknowledged_logged_and_changes_behaviour(stack):
    before = stack.get("/api/gains/admittance")
    assert np.abs(_omega_after(stack, -1.0)).max() > 1e-3  # the wheels are commanded
    code, active = stack.request("PUT", "/api/gains/admittance", {"v_limit": 1e-4})
    assert code == 200 and active["v_limit"] == pytest.approx(1e-4)
    t_ack = stack.get("/api/state")["t"]
    try:
        assert stack.get("/api/gains/admittance")["v_limit"] == pytest.approx(1e-4)
        assert _wait(lambda: _omega_after(stack, t_ack + 0.05).shape[0] >= 10, 10.0)
        assert np.abs(_omega_after(stack, t_ack + 0.05)).max() <= 1e-4 + 1e-12  # saturated at the new limit
        log = [c for c in stack.get("/api/gains/log") if c["node"] == "admittance" and c["name"] == "v_limit"]
        assert log[-1]["old"] == before["v_limit"] and log[-1]["new"] == pytest.approx(1e-4)
        assert log[-1]["origin"] == "rest" and log[-1]["ok"]
    finally:
        time.sleep(0.15)  # the node rate-limits updates to 10/s
        assert stack.request("PUT", "/api/gains/admittance", {"v_limit": before["v_limit"]})[0] == 200


def test_arm_gain_change_shows_in_its_torque(stack):
    def tau_spread():
        # the torque panel: each joint's command as a share of its rating (dashboard.series.torque_panel)
        (p,) = [p for p in stack.get("/api/plots")["panels"] if p["node"] == "arm" and p["kind"] == "torque"]
        ys = [ln["y"][-25:] for ln in p["lines"]]
        assert len(ys) == 7, [ln["label"] for ln in p["lines"]]
        return float(np.mean(np.std(np.array(ys), axis=1)))

    base, active = tau_spread(), stack.get("/api/gains/arm")["k_vphi"]
    assert stack.request("PUT", "/api/gains/arm", {"k_vphi": 2000.0})[0] == 200
    try:
        high = _wait(lambda: (s := tau_spread()) > 1.5 * base and s, 6.0)
        assert high, f"motor torque noise did not grow with k_vphi (base {base})"
    finally:
        time.sleep(0.15)
        assert stack.request("PUT", "/api/gains/arm", {"k_vphi": active})[0] == 200


def test_rejected_gain_gets_422_naming_the_bound_and_leaves_the_set(stack):
    before = stack.get("/api/gains/arm")
    time.sleep(0.15)
    code, body = stack.request("PUT", "/api/gains/arm", {"k_vphi": -5})
    assert code == 422 and "k_vphi" in body["detail"] and "lower bound" in body["detail"]
    assert stack.get("/api/gains/arm") == before
    assert stack.get("/api/gains/log")[-1]["ok"] is False


def test_gain_file_saves_and_loads_back(stack):
    text = stack.get("/api/gains/file")
    doc = tomllib.loads(text)["gains"]
    assert doc["arm"] == stack.get("/api/gains/arm") and set(doc) == {"platform", "arm", "admittance"}
    time.sleep(0.15)
    code, applied = stack.request("POST", "/api/gains/file", text)
    assert code == 200 and applied["platform"] == doc["platform"]


def test_pause_stops_the_plant_tick_and_resume_advances_it(stack):
    assert stack.request("POST", "/api/run", {"command": "pause"})[0] == 200
    try:
        assert _wait(lambda: stack.get("/api/status")["nodes"]["plant"]["counters"]["paused"] == 1, 3.0)
        t1 = stack.tick()
        time.sleep(0.6)
        assert stack.tick() == t1
    finally:
        assert stack.request("POST", "/api/run", {"command": "resume"})[0] == 200
    t2 = stack.tick()
    assert _wait(lambda: stack.tick() > t2 + 100, 5.0)


def test_scene_is_posed_from_the_newest_state(stack):
    a = stack.get("/api/scene")
    s = stack.get("/api/state")
    assert a["geoms"] >= 13 and abs(s["tick"] - a["tick"]) < 500
    assert np.allclose(a["Pc"][:2], s["pose"][:2], atol=0.02)
    assert _wait(lambda: stack.get("/api/scene")["tick"] > a["tick"], 2.0)


def test_ten_viewers_are_served_by_a_dashboard_that_runs_at_the_priority_asked(stack):
    """`wmm up` hands the dashboard the priority asked for (this stack: normal; the default,
    idle, is checked in test_units), and ten of the bench's viewer clients (scene websocket
    and page polls) are served meanwhile."""
    import json
    import os

    from dashboard.bench_viewers import Viewers

    kids = json.load(open(f"/tmp/wmm-{stack.robot}.json"))["children"]
    dash = next(c["pid"] for c in kids if "url" in c)
    assert os.sched_getscheduler(dash) == os.SCHED_OTHER and os.getpriority(os.PRIO_PROCESS, dash) == 0
    viewers = Viewers(10, stack.viser_port - 1, "both")
    try:
        time.sleep(1.5)  # connected and receiving
        c0, t0 = list(viewers.counts), time.monotonic()
        time.sleep(3.0)
        hz = [(c - b) / (time.monotonic() - t0) for c, b in zip(viewers.counts, c0, strict=True)]
        push_hz = stack.get("/api/scene")["push_hz"]
    finally:
        viewers.close()
    assert not viewers.errors, viewers.errors
    print(f"push {push_hz:.1f} Hz, per viewer {min(hz):.1f}-{max(hz):.1f} Hz")
    # Measured at this stack's 0.25x pace on 2 cores: 27-32 Hz pushed, 23-30 Hz per viewer
    # (12.5 Hz before the plant put sim/truth at least every 20 ms of wall time: a new pose
    # for every one of the scene's 32 Hz updates is what is checked, with room for CI's host).
    assert push_hz >= 22, push_hz
    assert min(hz) >= 15, hz


def test_estop_latches_the_safe_stop_until_reset(stack):
    """The plant holds the robot until the reset, and every controller holds its reference
    and estimates as long (status counter `held`), so the reset resumes from rest."""
    def counters(node: str) -> dict:
        return stack.get("/api/status")["nodes"].get(node, {}).get("counters", {})

    controllers = ("platform", "arm", "admittance")
    assert stack.request("POST", "/api/run", {"command": "estop"})[0] == 200
    try:
        assert _wait(lambda: counters("plant").get("estop_latched") == 1, 3.0)
        assert _wait(lambda: all(counters(n).get("held") == 1 for n in controllers), 3.0), \
            {n: counters(n).get("held") for n in controllers}
        time.sleep(0.5)
        # The held wheels stand still. Their measured rate is a count differenced over one tick,
        # so one count flickering at standstill reads one quantum (0.077 rad/s, seen once in
        # CI); a creeping wheel shows in most samples.
        one_count = WHEEL_QUANTUM / CONTROL_DT
        rates = []
        for _ in range(10):
            rates.append(np.abs(stack.get("/api/state")["wheel_rate"]))
            time.sleep(0.05)
        rates = np.array(rates)
        assert rates.max() <= one_count * (1 + 1e-9), rates
        assert rates.mean(axis=0).max() < 0.25 * one_count, rates  # at most a flicker, no creep
    finally:
        assert stack.request("POST", "/api/run", {"command": "reset"})[0] == 200
    assert _wait(lambda: counters("plant").get("estop_latched") == 0, 3.0)
    assert _wait(lambda: all(counters(n).get("held") == 0 for n in controllers), 3.0)


def test_restart_with_a_reference_goes_back_to_the_initial_state(stack):
    """`wmm up` restarts every node from the initial state (the tick starts again from 0) with
    the chosen reference; the dashboard stays up and sees the nodes come back."""
    assert _wait(lambda: stack.tick() > 2000, 30.0)  # (8 s of this stack's 0.25x pace)
    t_before = stack.tick()
    assert stack.request("POST", "/api/run", {"command": "restart", "arg": "hold"})[0] == 200
    def tick() -> int:  # -1 while the plant is down (it is not in the status then)
        try:
            return stack.tick()
        except (KeyError, OSError):
            return -1

    assert _wait(lambda: 0 <= tick() < t_before - 1000, 90.0), stack.log_tail()
    assert _wait(lambda: tick() > 500, 60.0), f"stuck at tick {tick()}; the set's log ends:\n{stack.log_tail()}"
    assert stack.request("POST", "/api/run", {"command": "restart", "arg": "circle"})[0] == 422
