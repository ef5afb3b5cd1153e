"""The fault-injection suite behind `wmm faults --json`: what the set does when things break.

Each case starts its own set of node processes on free loopback ports (unique robot name,
multicast off; `faultsuite.fault_rig.Rig`), breaks something, measures, and stops only the
processes it started:

- ``kill_<node>``: real time; SIGKILL a controller mid-run. Figures: ticks from the kill to
  the plant's latched safe stop, how long the loss of its liveliness took to be seen,
  non-finite values or out-of-limit commands on the wire; then the node is restarted, the
  stop reset, and the jump at resume measured (EE position and wheel-rate step per tick).
- ``wedge_arm``: real time; every put of the arm's process blocks (a wedged session): its
  session probe must exit it with WEDGED_EXIT within the limit, the plant latch the stop;
  restarted without the fault and reset, the set runs again.
- ``drop_5`` / ``drop_20``: real time; every process drops that share of its outgoing
  control messages at random. Figures: true tracking error (against sim/truth), stale
  events, latched or not.
- ``delay_1ms`` / ``delay_5ms`` / ``delay_20ms`` / ``delay_50ms``: real time; the arm torque
  published late. Within the arm law's latency limit (services.safe_stop.LATENCY_TICKS) it
  must hold (zero-order hold) and track within JOINT_ERROR_BOUND in truth; 20 ms, past that
  limit on every tick, must latch the stop as late; 50 ms, beyond the staleness limit too,
  as late or stale (the latency stop's run ends first, inside the start-up window).
- ``fuzz``: lockstep; malformed, wrong-type, non-finite, wrong-source, stale and future
  payloads on every control key. Every node stays alive and its refusal counters grow by
  exactly what was sent to it (plus at most 2 per state the stalled master re-sent).
- ``gains``: out-of-bounds, unknown, mis-shaped and malformed gain edits on every node:
  each refused with the reason named, the active set unchanged.
- ``churn``: observers join and leave the running mesh (a session, a liveliness query, a
  status query, close), in batches between quiet seconds: no join may hang, and the loop's
  rate during the batches must keep CHURN_RATE_FLOOR of the quiet seconds' median.
- ``soak`` (not in the default run; faultsuite.soak): the set runs for --soak-minutes; memory
  and loop latency must not grow.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
import zenoh

from faultsuite.fault_rig import SAFE_STOP_TICKS, Case, Rig, max_step_per_tick, rig_rt, tracking
from faultsuite.soak import case_soak
from services import keys
from services.clock import STARTUP_TICKS
from services.keys import CONTROLLER_NODES
from services.launch import endpoint
from services.messages import (
    GainsAck,
    GainsUpdate,
    RunControl,
    decode,
    encode,
)
from services.safe_stop import LATENCY_TICKS
from services.session import SessionConfig, live_nodes, open_session, wait_connected

JOINT_ERROR_BOUND = 0.02  # [rad] the true joint error a held (drop, delay) case may reach
CHURN_RATE_FLOOR = 0.6  # the loop's rate while observers join, over the quiet seconds' median
RT_CASES = ("kill_platform", "kill_arm", "kill_admittance", "wedge_arm", "drop_5", "drop_20", "delay_1ms",
            "delay_5ms", "delay_20ms", "delay_50ms")


# ---------------------------------------------------------------------------- cases


def case_kill(node: str, settle_ticks: int = 1500, pace: float = 1.0) -> Case:
    rig = rig_rt(pace=pace)
    try:
        if (why := rig.started(settle_ticks)) is not None:
            return Case(False, {"error": why})
        if (st := rig.status("plant")).get("estop_latched"):  # the stop must be the kill's
            return Case(False, {"error": f"the stop latched before the kill, at tick {st.get('latched_at')} "
                                         f"(a real-time set this host cannot keep up with); log: {rig.log_tail()}",
                                "latched_at": int(st.get("latched_at", -1)), "host_latch": "before the kill"})
        plant_rate = getattr(rig.node_status("plant"), "rate_hz", math.nan)
        before = list(rig.states)[-500:]
        typical_ee, typical_wheel = max_step_per_tick(before, 2), max_step_per_tick(before, 3)
        k_kill, t_kill = rig.tick(), time.monotonic()
        os.kill(rig.child(node)["pid"], signal.SIGKILL)
        latched_tick, deadline = None, time.monotonic() + 5.0
        while time.monotonic() < deadline:
            st = rig.status("plant", timeout=0.5)
            if st.get("estop_latched"):
                latched_tick = int(st.get("latched_at", rig.tick()))
                break
            time.sleep(0.01)
        lost_ms = (rig.lost[node] - t_kill) * 1e3 if node in rig.lost else math.nan
        rig.child(node)["proc"].wait(timeout=5)
        resumed = rig.restart_and_reset(node, resume_ticks=600)
        k_reset = resumed.pop("k_reset")
        after = [s for s in list(rig.states) if s[0] >= k_reset - 5]
        ee_step, wheel_step = max_step_per_tick(after, 2), max_step_per_tick(after, 3)
        to_stop = (latched_tick - k_kill) if latched_tick is not None else None
        figures = {
            "plant_rate_hz": round(plant_rate, 1), "ticks_to_safe_stop": to_stop,
            "liveliness_loss_seen_ms": round(lost_ms, 1), **resumed,
            "resume_ee_step_mm": round(ee_step * 1e3, 4), "max_ee_step_before_mm": round(typical_ee * 1e3, 4),
            "resume_wheel_rate_step": round(wheel_step, 4), "max_wheel_rate_step_before": round(typical_wheel, 4),
            "bad_commands_on_wire": rig.bad_cmds,
        }
        # no jump: no step at resume larger than twice the largest step of the running loop
        # before the fault (or than 0.2 mm / 0.5 rad/s per tick, whichever is larger: the
        # arm's torque chatters on the noisy realistic robot, and measured resume steps reach
        # 0.10 mm / 0.077 rad/s; a resume without the controllers' hold lunges, 0.22 mm and
        # 2.3 rad/s per tick after a 1 s stop, more after the seconds a restart takes)
        ok = (to_stop is not None and 0 <= to_stop <= SAFE_STOP_TICKS + 30 and resumed["held_until_reset"]
              and resumed["restarted"] and resumed["released_by_reset"]
              and rig.bad_cmds == 0 and ee_step <= max(2 * typical_ee, 2e-4)
              and wheel_step <= max(2 * typical_wheel, 0.5))
        return Case(ok, figures)
    finally:
        rig.close()


WEDGE_AFTER_S, WEDGE_AFTER_TICKS = 2.0, 1200  # the wedge comes after the later of these (wall, robot clock)


def wedge_after_s(pace: float) -> float:
    """Wall seconds from the node's first put to its wedge at `pace`."""
    return max(WEDGE_AFTER_S, WEDGE_AFTER_TICKS * 1e-3 / pace)


def case_wedge(node: str = "arm", pace: float = 1.0) -> Case:
    """The node's session wedges (every put blocks, WMM_FAULTS wedge): its own probe must
    find it and exit with WEDGED_EXIT; the plant latches the stop meanwhile; restarted (as
    `wmm up`'s supervisor does, without the fault) and reset, the set runs again. The wedge
    comes WEDGE_AFTER_S after the node's first put, or WEDGE_AFTER_TICKS at a slow pace: past
    the start-up window and the check at tick 800 at every pace (2 s at 0.25x was tick 500)."""
    from services.session_probe import PERIOD_S, WEDGE_LIMIT_S, WEDGED_EXIT

    after_s = wedge_after_s(pace)
    rig = rig_rt({"WMM_FAULTS": f"wedge:{node}:{after_s:g}"}, pace)
    try:
        if (why := rig.started(800)) is not None:
            return Case(False, {"error": why})
        if (st := rig.status("plant")).get("estop_latched"):  # the stop must be the wedge's
            return Case(False, {"error": f"the stop latched before the wedge; log: {rig.log_tail()}",
                                "latched_at": int(st.get("latched_at", -1)), "host_latch": "before the wedge"})
        child = rig.child(node)
        try:
            code = child["proc"].wait(timeout=after_s + WEDGE_LIMIT_S + 10.0)
        except Exception:  # subprocess.TimeoutExpired: the probe did not fire
            code = None
        t_exit = time.monotonic()
        wedged_for = t_exit - rig.last_cmd.get(node, t_exit)  # since its last command on the wire
        st = rig.status("plant")
        latched = bool(st.get("estop_latched"))
        resumed = rig.restart_and_reset(node, resume_ticks=1000, drop_env="WMM_FAULTS")
        resumed.pop("k_reset")
        figures = {"exit_code": code, "expected_exit": WEDGED_EXIT, "detected_after_s": round(wedged_for, 2),
                   "limit_s": WEDGE_LIMIT_S, "plant_latched": latched, **resumed, "bad_commands_on_wire": rig.bad_cmds}
        # the last echo precedes the wedge by up to a period, and the watch polls once a period
        detected = WEDGE_LIMIT_S - PERIOD_S - 0.2 <= wedged_for <= WEDGE_LIMIT_S + PERIOD_S + 0.5
        ok = (code == WEDGED_EXIT and detected and latched and rig.bad_cmds == 0
              and all(resumed[k] for k in ("restarted", "held_until_reset", "released_by_reset", "runs_after_reset")))
        return Case(ok, figures)
    finally:
        rig.close()


def case_drop(p: float, seconds: float = 6.0, pace: float = 1.0) -> Case:
    spec = ",".join(f"drop:{s}:{p}" for s in keys.CONTROL_STREAMS)
    rig = rig_rt({"WMM_FAULTS": spec}, pace)
    try:
        if (why := rig.started(500)) is not None:
            return Case(False, {"error": why})
        t0 = rig.tick() * 1e-3
        rig.wait_tick(rig.tick() + int(seconds * 1000), timeout=seconds / pace * 3 + 10)
        st = rig.status("plant")
        tr = tracking(rig, t0 + 1.0)
        finite = all(np.isfinite(s[2]).all() for s in list(rig.states))
        figures = {"drop": p, "latched": bool(st.get("estop_latched")), "late": st.get("late"),
                   "late_run_max": st.get("late_run_max"),
                   "late_in_window_max": st.get("late_in_window_max"), **tr,
                   "finite": finite, "bad_commands_on_wire": rig.bad_cmds}
        if figures["latched"]:
            figures["latched_at"], figures["latched_by"] = int(st.get("latched_at", -1)), rig.latch_reason()
        ok = (not figures["latched"] and finite and rig.bad_cmds == 0
              and tr["max_joint_error_rad"] < JOINT_ERROR_BOUND)
        return Case(ok, figures)
    finally:
        rig.close()


def case_delay(delay_s: float, seconds: float = 3.0, pace: float = 1.0) -> Case:
    """`delay_s` of robot time: the put is held delay_s / pace of wall time (as many ticks)."""
    rig = rig_rt({"WMM_FAULTS": f"delay:{keys.ARM_TORQUE}:{delay_s / pace:g}"}, pace)
    try:
        if (why := rig.started(800)) is not None:
            return Case(False, {"error": why})
        rig.wait_tick(rig.tick() + int(seconds * 1000), timeout=seconds / pace * 3 + 10)
        st = rig.status("plant")
        latched = bool(st.get("estop_latched"))
        # 50 ms old on arrival is older than the stale limit; far past the arm law's latency
        # limit on every tick latches too (services.safe_stop; between the limit and twice
        # it the host's own latency decides, and no case sits there)
        expect_latch = delay_s * 1000 >= SAFE_STOP_TICKS or delay_s * 1000 > 2 * LATENCY_TICKS
        finite = all(np.isfinite(s[2]).all() for s in list(rig.states))
        figures = {"delay_ms": delay_s * 1e3, "latched": latched, "expected_latch": expect_latch,
                   "late": st.get("late"), "late_run_max": st.get("late_run_max"),
                   "late_in_window_max": st.get("late_in_window_max"), "finite": finite,
                   **tracking(rig, rig.tick() * 1e-3 - seconds + 1.0)}
        if latched:
            figures["latched_at"], figures["latched_by"] = int(st.get("latched_at", -1)), rig.latch_reason()
            # the swing the stop ended, beside the held phase's error above
            figures["max_joint_error_before_latch_rad"] = tracking(
                rig, 0.0, figures["latched_at"] * 1e-3)["max_joint_error_rad"]
            if delay_s * 1000 <= LATENCY_TICKS and "stale command stream" in figures["latched_by"]:
                # a command more than SAFE_STOP_TICKS old, of which a delay the arm holds made
                # at most LATENCY_TICKS: a host stall made the rest (faults.host_latch)
                figures["host_latch"] = "stale in a delay within the margin"
        # 50 ms late is past both limits: the latency run ends before the start-up window's
        # stale limit does
        why = ("late command stream", "stale command stream") if delay_s * 1000 >= SAFE_STOP_TICKS \
            else ("late command stream",)
        right_reason = not latched or any(w in figures["latched_by"] for w in why)
        # Held but not stopped, the robot must still track: a delay the law does not
        # tolerate is a failure, not a pass (NaN, nothing scored, fails too).
        tracks = expect_latch or figures["max_joint_error_rad"] < JOINT_ERROR_BOUND
        return Case(latched == expect_latch and right_reason and finite and tracks, figures)
    finally:
        rig.close()


def _fuzz_payloads(stream: str, n: int, rng: np.random.Generator, tick_now: int) -> list[bytes]:
    """n payloads for `stream`, none of which a node may use (module docstring)."""
    cls = keys.stream_type(stream)
    want_src = keys.STREAMS[stream].src or "x"

    def valid(tick: int, src: str, fill: float = 0.0) -> dict:
        m = cls(tick=tick, t=0.0, src=src, **{k: np.full(sh, fill) for k, sh in cls.ARRAYS.items()},
                **({"command": "pause"} if cls is RunControl else {}))
        return msgpack.unpackb(encode(m), raw=False)

    out = []
    for i in range(n):
        kind = i % 9
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(1, 200))))
            continue
        if kind == 1:
            d = valid(tick_now, want_src)
            d["v"] = 99
        elif kind == 2:
            d = valid(tick_now, want_src)
            d["type"] = "arm_torque" if cls.TYPE != "arm_torque" else "wheel_torque"
        elif kind == 3 and cls.ARRAYS:
            d = valid(tick_now, want_src)
            d[next(iter(cls.ARRAYS))] = [[2], np.zeros(2).tobytes()]
        elif kind in (4, 5) and cls.ARRAYS:
            d = valid(tick_now, want_src, np.nan if kind == 4 else np.inf)
        elif kind == 6 and cls is RunControl:
            d = valid(0, "intruder")
            d["command"] = "self-destruct"  # not a run command
        elif kind == 6:
            d = valid(tick_now, "intruder", 1e300)  # huge values from a peer that may not publish here
        elif kind == 7 and cls is not RunControl:
            d = valid(max(tick_now - 5000, -10**6), want_src)  # long past: too late
        elif kind == 8 and cls is not RunControl:
            d = valid(tick_now + 10**6, want_src)  # far future: too early
        else:
            d = {"v": 1, "type": cls.TYPE}  # missing every field
        out.append(msgpack.packb(d, use_bin_type=True))
    return out


def _refusals(counters: dict) -> int:
    return sum(int(counters.get(k, 0)) for k in ("bad_messages", "too_early", "too_late", "duplicates"))


def _counters(rig: Rig, node: str) -> dict:
    """Status counters, {} when unanswered: right after the flood a busy host can leave one
    2 s query unanswered, which must not read as "counted nothing" (seen once in CI)."""
    st = rig.node_status(node, tries=5)
    return st.counters if st is not None else {}


def case_fuzz(per_key: int = 2000) -> Case:
    rig = Rig([["plant"], ["platform"], ["arm"], ["admittance"]], "lockstep", extra=["--pace", "1"])
    try:
        if (why := rig.started(300)) is not None:
            return Case(False, {"error": why})
        names = ("plant", *CONTROLLER_NODES)
        before_c = {n: _counters(rig, n) for n in names}
        before = {n: _refusals(c) for n, c in before_c.items()}
        consumers = {"plant": (keys.ARM_TORQUE, keys.WHEEL_VELOCITY), "platform": (keys.STATE, keys.FORCE),
                     "arm": (keys.STATE, keys.VELOCITY), "admittance": (keys.WHEEL_TORQUE,)}
        rng = np.random.default_rng(7)
        sent: dict[str, int] = {}
        t0 = time.monotonic()
        for stream in keys.CONTROL_STREAMS:
            # BLOCK: none is dropped on the way out, so every payload reaches its consumers;
            # REMOTE: the rig's own observer must not read its fuzzed states as the plant's tick
            pub = rig.session.declare_publisher(keys.key(rig.robot, stream),
                                                congestion_control=zenoh.CongestionControl.BLOCK,
                                                allowed_destination=zenoh.Locality.REMOTE)
            for payload in _fuzz_payloads(stream, per_key, rng, rig.tick()):
                pub.put(payload)
            sent[stream] = per_key
            pub.undeclare()
        run_payloads = _fuzz_payloads(keys.RUN, per_key // 4, rng, 0)
        pub = rig.session.declare_publisher(keys.key(rig.robot, keys.RUN),
                                            congestion_control=zenoh.CongestionControl.BLOCK,
                                            allowed_destination=zenoh.Locality.REMOTE)
        for payload in run_payloads:
            pub.put(payload)
        send_s = time.monotonic() - t0
        k = rig.tick()
        advancing = rig.wait_tick(k + 500, timeout=30.0)
        time.sleep(1.0)  # the last payloads drain
        after_c = {n: _counters(rig, n) for n in names}
        after = {n: _refusals(c) for n, c in after_c.items()}
        # A flood that holds the loop past --stale makes the master re-send its last states;
        # each re-sent state reaches a node at most twice more (the state itself or the
        # answers to it), as duplicates or too-late ticks on top of what the fuzzer sent.
        resent = int(after_c["plant"].get("resent", 0)) - int(before_c["plant"].get("resent", 0))
        per_node = {}
        ok = advancing
        for n, streams in consumers.items():
            expect = sum(sent[s] for s in streams) + len(run_payloads)  # every node consumes ctl/run
            got = after[n] - before[n]
            alive = rig.child(n)["proc"].poll() is None
            answered = bool(before_c[n]) and bool(after_c[n])
            per_node[n] = {"sent": expect, "refused": got, "alive": alive, "status_answered": answered,
                           "by_counter": {k: int(after_c[n].get(k, 0)) - int(before_c[n].get(k, 0))
                                          for k in ("bad_messages", "too_early", "too_late", "duplicates")}}
            ok = ok and alive and answered and expect <= got <= expect + 2 * resent
        return Case(ok, {"per_key": per_key, "payloads": sum(sent.values()) + len(run_payloads),
                         "send_s": round(send_s, 2), "loop_advances": advancing, "states_resent": resent,
                         "nodes": per_node})
    finally:
        rig.close()


def _gain_ack(rig: Rig, node: str, payload: bytes, rid: str, timeout: float = 3.0) -> GainsAck | None:
    got: list[GainsAck] = []
    sub = rig.session.declare_subscriber(keys.gains_ack(rig.robot, node), lambda s: got.append(
        decode(s.payload.to_bytes(), GainsAck)))
    time.sleep(0.2)
    rig.session.put(keys.gains(rig.robot, node), payload)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not any(a.request_id == rid for a in got):
        time.sleep(0.02)
    sub.undeclare()
    return next((a for a in got if a.request_id == rid), None)


def _active(rig: Rig, node: str) -> dict:
    for r in rig.session.get(keys.gains(rig.robot, node), timeout=2.0):
        if r.ok is not None:
            return decode(r.ok.payload.to_bytes(), GainsAck).gains
    return {}


def case_gains() -> Case:
    rig = Rig([["plant", "platform", "arm", "admittance"]], "lockstep", extra=["--pace", "1"])
    edits = {"arm": [{"k_vphi": -5}, {"K_EE": [1.0, 2.0]}, {"no_such_gain": 1.0}, {"rho_kf": 1e12}],
             "platform": [{"K_Pc": 1e9}, {"damping": 0.0}, {"lambda_x": "fast"}],
             "admittance": [{"damping": 1e9}, {"inertia": -1.0}, {"v_limit": [1, 2]}]}
    try:
        if (why := rig.started(0)) is not None:
            return Case(False, {"error": why})
        results, ok = {}, True
        for node, cases in edits.items():
            base = _active(rig, node)
            for i, g in enumerate(cases):
                rid = f"{node}-{i}"
                if any(isinstance(v, str) for v in g.values()):  # a malformed update (not a number)
                    payload = msgpack.packb({**msgpack.unpackb(encode(GainsUpdate(
                        tick=0, t=0.0, src="faults", node=node, request_id=rid, gains={})), raw=False), "gains": g},
                        use_bin_type=True)
                else:
                    payload = encode(GainsUpdate(tick=0, t=0.0, src="faults", node=node, request_id=rid, gains=g))
                ack = _gain_ack(rig, node, payload, rid)
                time.sleep(0.12)  # stay under the 10 updates/s limit
                refused = ack is not None and not ack.ok and ack.error != ""
                results[rid] = {"edit": {k: str(v) for k, v in g.items()}, "refused": refused,
                                "error": ack.error if ack else "no ack"}
                ok = ok and refused
            unchanged = _active(rig, node) == base
            results[f"{node}-unchanged"] = unchanged
            ok = ok and unchanged
        return Case(ok, results)
    finally:
        rig.close()


def _observe(rig: Rig, result: dict, done: threading.Event) -> None:
    """One observer's visit: join the mesh, look at liveliness and status, leave."""
    s = open_session(SessionConfig(listen=(endpoint(0),), connect=tuple(rig.endpoints), connect_timeout_ms=1000,
                                   gossip=False))
    try:
        result["peers"] = wait_connected(s, len(rig.endpoints))  # as `wmm status` joins a full mesh
        result["live"] = live_nodes(s, rig.robot, timeout=0.5)
        result["status"] = len(list(s.get(keys.status(rig.robot, "*"), timeout=0.5)))
    finally:
        s.close()
    done.set()


def case_churn(joins: int = 500, join_timeout: float = 10.0, batch: int = 10) -> Case:
    """Observers join in batches of `batch`, with a quiet second before, between and after
    them: the loop's rate during the batches is held against the median of the quiet
    seconds around them, so a shared host's drift over the run (one CI run: 1068 Hz at the
    start, 836 at the end, no observer) does not read as the churn's cost. Unpaced: at
    --pace 1 a loop behind its slots catches up in the quiet seconds (1140 Hz measured)."""
    rig = Rig([["plant"], ["platform"], ["arm"], ["admittance"]], "lockstep", extra=["--pace", "0"])
    try:
        if (why := rig.started(500)) is not None:
            return Case(False, {"error": why})

        def rate(seconds: float) -> float:
            k0, t0 = rig.tick(), time.monotonic()
            time.sleep(seconds)
            return (rig.tick() - k0) / (time.monotonic() - t0)

        quiet = [rate(1.0)]
        hangs, seen_all, short_links, churn_ticks, churn_s = 0, 0, 0, 0, 0.0
        for first in range(0, joins, batch):
            k0, t0 = rig.tick(), time.monotonic()
            for _ in range(min(batch, joins - first)):
                done, result = threading.Event(), {}
                threading.Thread(target=_observe, args=(rig, result, done), daemon=True).start()
                if not done.wait(join_timeout):
                    hangs += 1
                    continue
                seen_all += int({"plant", *CONTROLLER_NODES} <= set(result.get("live", [])))
                short_links += int(result.get("peers", 0) < len(rig.endpoints))
            churn_ticks, churn_s = churn_ticks + rig.tick() - k0, churn_s + time.monotonic() - t0
            quiet.append(rate(1.0))
        during, baseline = churn_ticks / churn_s, float(np.median(quiet))
        figures = {"joins": joins, "hangs": hangs, "saw_every_node": seen_all,
                   "joins_short_of_a_link_after_1s": short_links, "rate_quiet_hz": [round(r, 1) for r in quiet],
                   "rate_during_hz": round(during, 1), "during_over_quiet": round(during / baseline, 3)}
        # A node that stalls on a join (a blocked callback, a slow status answer) costs the
        # loop the stall every join, ~3 per second here; 40 % lost is a 130 ms stall per
        # join. The observers' own sessions share the 2 cores: 0.94-1.00 measured on one.
        return Case(hangs == 0 and seen_all == joins and during >= CHURN_RATE_FLOOR * baseline, figures)
    finally:
        rig.close()


@dataclass(frozen=True)
class Options:
    """quick: the test suite's sizes; rt_pace: the real-time sets' clock, x real time (1: the
    robot's 1 kHz; below 1 on a host that cannot keep it, where every limit counted in ticks
    holds as it is and the wall-clock ones, the session probe's and liveliness, do not move)."""

    quick: bool = False
    rt_pace: float = 1.0


CASES: dict[str, Callable[[Options], Case]] = {
    "kill_platform": lambda o: case_kill("platform", pace=o.rt_pace),
    "kill_arm": lambda o: case_kill("arm", pace=o.rt_pace),
    "kill_admittance": lambda o: case_kill("admittance", pace=o.rt_pace),
    "wedge_arm": lambda o: case_wedge("arm", pace=o.rt_pace),
    "drop_5": lambda o: case_drop(0.05, 3.0 if o.quick else 6.0, pace=o.rt_pace),
    "drop_20": lambda o: case_drop(0.20, 3.0 if o.quick else 6.0, pace=o.rt_pace),
    "delay_1ms": lambda o: case_delay(0.001, pace=o.rt_pace),
    "delay_5ms": lambda o: case_delay(0.005, pace=o.rt_pace),
    "delay_20ms": lambda o: case_delay(0.020, pace=o.rt_pace),
    "delay_50ms": lambda o: case_delay(0.050, pace=o.rt_pace),
    "fuzz": lambda o: case_fuzz(500 if o.quick else 100_000 // len(keys.CONTROL_STREAMS)),
    "gains": lambda o: case_gains(),
    "churn": lambda o: case_churn(40 if o.quick else 500),
}
DEFAULT_CASES = tuple(CASES)
ALL_CASES = (*CASES, "soak")  # the soak (faultsuite.soak) runs only when named
SOAK_MINUTES = 30.0


RT_PACES = (1.0, 0.5, 0.25)  # what rt_pace=None tries, in order


# ---------------------------------------------------------------------------- results
# Typed records of a run; as_dict() gives the JSON `wmm faults --json` prints, key for key
# and in the same order as before they were records (tests/faultsuite/test_faults.py).


@dataclass(frozen=True)
class ProbeTry:
    """One fault-free real-time set of `probe_rt_pace`: did it hold at `pace`."""

    pace: float
    held: bool
    plant_rate_hz: float
    latched_at: int | None = None  # where its stop latched (only when it latched)
    error: str | None = None  # why it did not start (only then)

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"pace": self.pace, "held": self.held, "plant_rate_hz": self.plant_rate_hz}
        if self.latched_at is not None:
            d["latched_at"] = self.latched_at
        if self.error is not None:
            d["error"] = self.error
        return d


@dataclass(frozen=True)
class HostRetry:
    """A real-time case's try whose stop the host latched (`host_latch`): run again slower."""

    rt_pace: float
    latched: str  # host_latch's reason
    latched_at: int | None

    def as_dict(self) -> dict[str, Any]:
        return {"rt_pace": self.rt_pace, "latched": self.latched, "latched_at": self.latched_at}


@dataclass(frozen=True)
class CaseResult:
    """A case as the suite reports it: its outcome, the pace it ran at (real-time cases
    only), the tries before it that the host latched, and its wall time [s]."""

    case: Case
    rt_pace: float | None = None
    host_retries: tuple[HostRetry, ...] = ()
    wall_s: float = 0.0

    @property
    def passed(self) -> bool:
        return bool(self.case.passed)

    def as_dict(self) -> dict[str, Any]:
        d = self.case.as_dict()
        if self.rt_pace is not None:
            d["rt_pace"] = self.rt_pace
        if self.host_retries:
            d["host_retries"] = [r.as_dict() for r in self.host_retries]
        d["wall_s"] = self.wall_s
        return d


@dataclass(frozen=True)
class SuiteResult:
    """`run_suite`'s result: every case by name (in the order run), and the probe's tries
    when the real-time pace was probed (rt_pace None)."""

    cases: tuple[tuple[str, CaseResult], ...]
    rt_probe: tuple[ProbeTry, ...] | None = None

    @property
    def passed(self) -> bool:
        return all(c.passed for _, c in self.cases)

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"cases": {name: c.as_dict() for name, c in self.cases}, "passed": self.passed}
        if self.rt_probe is not None:
            d["rt_probe"] = [t.as_dict() for t in self.rt_probe]
        return d

    def to_json(self) -> str:
        """The line `wmm faults` prints (numpy integers and the like as strings)."""
        import json

        return json.dumps(self.as_dict(), default=str)


def host_latch(case: Case) -> str | None:
    """Why a failed real-time case's stop latched where its fault cannot have latched it (the
    host could not keep the set at that pace), or None: in the start-up window (before
    STARTUP_TICKS, a command stream missing for STARTUP_STALE_TICKS: no case's fault comes
    there, the kill after 1500 ticks, the wedge after WEDGE_AFTER_TICKS, no drop loses that
    many in a row, no tested delay comes near but by its latency stop), or
    where the case itself says so in its figures (`host_latch`: before the kill or the
    wedge, `Rig.restart_and_reset`: after it, `case_delay`: a stale stream in a delay the arm
    holds, more than SAFE_STOP_TICKS old of which the delay made at most LATENCY_TICKS)."""
    if case.passed:
        return None
    if 0 <= case.figures.get("latched_at", -1) < STARTUP_TICKS:
        return "at start-up"
    return case.figures.get("host_latch")


PROBE_TICKS = 2500  # past the start-up grace (1000 ticks) by 1.5 s of the 50-tick limit
PROBE_RATE = 0.9  # and the plant kept >= 90 % of its slots (measured: an edge host ran 795 Hz at 1x, unlatched,
# and a delay case latched in the next full run; at 0.5x the same host kept 499-500 Hz)


def probe_rt_pace(progress: Callable[[str], None] | None = None) -> tuple[float, list[ProbeTry]]:
    """The fastest of RT_PACES at which a fault-free real-time set of this host runs
    PROBE_TICKS without latching its safe stop and with the plant at >= PROBE_RATE of its
    rate, and what each try measured. A slow or shared host cannot hold the four processes
    at 1 kHz: a fault case there would report the host, not the fault."""
    tries: list[ProbeTry] = []
    for pace in RT_PACES:
        rig = rig_rt(pace=pace)
        try:
            why = rig.started(PROBE_TICKS)
            st = rig.node_status("plant")
            c = st.counters if st is not None else {}
            rate = float(getattr(st, "rate_hz", math.nan))
            holds = why is None and not c.get("estop_latched", 1) and rate >= PROBE_RATE * 1e3 * pace
            t = ProbeTry(pace, holds, round(rate, 1), int(c.get("latched_at", -1)) if c.get("estop_latched") else None,
                         why[:300] if why is not None else None)
        finally:
            rig.close()
        tries.append(t)
        if progress:
            progress(f"real-time probe at {pace:g} x: {'holds' if t.held else 'does not hold'} ({t.as_dict()})")
        if t.held:
            return pace, tries
    return RT_PACES[-1], tries


def _run_case(name: str, opts: Options, soak_minutes: float | None,
              progress: Callable[[str], None] | None) -> Case:
    try:
        if name == "soak":
            return case_soak(soak_minutes or (1.0 if opts.quick else SOAK_MINUTES), progress=progress)
        return CASES[name](opts)
    except Exception as e:  # a broken case is a failed case, with the reason
        return Case(False, {"error": f"{type(e).__name__}: {e}"})


def run_suite_result(names: list[str], quick: bool = False, progress: Callable[[str], None] | None = None,
                     soak_minutes: float | None = None, rt_pace: float | None = 1.0) -> SuiteResult:
    """Run the named cases (ALL_CASES) in order. rt_pace None: the real-time cases run at
    what `probe_rt_pace` finds (its tries are reported under rt_probe)."""
    probe = None
    if rt_pace is None:
        rt_pace, probe = probe_rt_pace(progress) if any(n in RT_CASES for n in names) else (1.0, None)
    if not (math.isfinite(rt_pace) and 0 < rt_pace <= 1):
        raise ValueError(f"rt_pace must be in (0, 1], got {rt_pace}")
    opts = Options(quick, rt_pace)
    out: list[tuple[str, CaseResult]] = []
    for name in names:
        if progress:
            progress(f"{name} ...")
        t0 = time.monotonic()
        pace = opts.rt_pace
        case = _run_case(name, opts, soak_minutes, progress)
        slower = [p for p in RT_PACES if p < opts.rt_pace]
        host_retries: list[HostRetry] = []
        while name in RT_CASES and (why := host_latch(case)) and slower:
            # The host, not the fault (seen in CI at 0.5x on a day the host's rate swung by
            # half): the case again at the next slower pace, the try reported.
            host_retries.append(HostRetry(pace, why, case.figures.get("relatched_at", case.figures.get("latched_at"))))
            if progress:
                progress(f"{name}: latched {why} at {pace:g} x; again at {slower[0]:g} x")
            pace = slower.pop(0)
            case = _run_case(name, Options(quick, pace), soak_minutes, progress)
        res = CaseResult(case, pace if name in RT_CASES else None, tuple(host_retries),
                         round(time.monotonic() - t0, 1))
        out.append((name, res))
        if progress:
            progress(f"{name}: {'PASS' if res.passed else 'FAIL'} ({res.wall_s} s)")
    return SuiteResult(tuple(out), tuple(probe) if probe is not None else None)


def run_suite(names: list[str], quick: bool = False, progress: Callable[[str], None] | None = None,
              soak_minutes: float | None = None, rt_pace: float | None = 1.0) -> dict:
    """`run_suite_result` as the JSON's dict: {"cases": {name: {"passed": ..., figures}},
    "passed": bool, "rt_probe" when probed}."""
    return run_suite_result(names, quick, progress, soak_minutes, rt_pace).as_dict()
