"""The control plane over zenoh: gain updates (validated, acknowledged, queryable) and
run control (pause freezes the clock master between ticks, resume continues)."""

from __future__ import annotations

import time

import pytest

from services import keys
from services.launch import free_port_base
from services.messages import GainsAck, GainsUpdate, NodeStatus, RunControl, decode, encode

from .conftest import DOUBLES, consumer_session, service_cmd, unique_robot, wait_live, wait_until


def _ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def _session(port: int):
    from services.session import SessionConfig, open_session

    return open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(_ep(port),)))


def test_gain_updates_over_zenoh_are_validated_acknowledged_and_queryable(procs):
    """The real admittance node: a valid edit is applied and acked with the active set; an
    out-of-range one is refused with the bound in the error and changes nothing; updates
    closer than 0.1 s are rate-limited; the queryable returns the active set."""
    port, robot = free_port_base(1), unique_robot()
    p = procs.start(service_cmd("admittance", robot, _ep(port), []))
    s = consumer_session(robot, _ep(port), [keys.WHEEL_VELOCITY], timeout=60)  # its output's consumer: live at once
    try:
        assert "admittance" in wait_live(robot, _ep(port), {"admittance"}, timeout=60)
        acks: dict[str, GainsAck] = {}
        s.declare_subscriber(keys.gains_ack(robot, "admittance"),
                             lambda smp: acks.update({(a := decode(smp.payload.to_bytes(), GainsAck)).request_id: a}))
        pub = s.declare_publisher(keys.gains(robot, "admittance"))
        assert wait_until(lambda: pub.matching_status.matching), "the node's gains subscriber never matched"

        def put(rid: str, gains: dict) -> None:
            pub.put(encode(GainsUpdate(tick=0, t=0.0, src="test", node="admittance", request_id=rid, gains=gains)))

        def ack(rid: str) -> GainsAck:
            assert wait_until(lambda: rid in acks), f"no ack for {rid}"
            return acks[rid]

        # Refusals do not start the 0.1 s rate-limit window, so they go first, back to back.
        put("b", {"damping": 5000.0})
        bad = ack("b")
        assert not bad.ok and "outside" in bad.error and bad.gains["damping"] < 1000.0  # unchanged
        put("c", {"stiffness": 1.0})
        unknown = ack("c")
        assert not unknown.ok and "unknown gain" in unknown.error
        # Two edits put back to back: the second lands within 0.1 s of the first one applied.
        put("a", {"damping": 12.5})
        put("e", {"inertia": 0.7})
        ok = ack("a")
        assert ok.ok and ok.error == "" and ok.gains["damping"] == 12.5
        limited = ack("e")
        assert not limited.ok and "rate limited" in limited.error
        replies = list(s.get(keys.gains(robot, "admittance"), timeout=2.0))
        active = decode(replies[0].ok.payload.to_bytes(), GainsAck).gains
        assert active["damping"] == 12.5 and active["inertia"] == bad.gains["inertia"] != 0.7
        assert p.poll() is None
    finally:
        s.close()


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_pause_freezes_the_clock_and_resume_continues(procs, mode):
    """All four (double) nodes in one process, lockstep paced at 1x or real time: while
    paused the plant tick stays put; after resume it advances again."""
    port, robot = free_port_base(1), unique_robot()
    pace = ["--pace", "1"] if mode == "lockstep" else []
    procs.start(service_cmd("all", robot, _ep(port), [], "--node-factory", DOUBLES, "--mode", mode, *pace,
                            "--duration", "0", "--expect", "plant"))
    assert "plant" in wait_live(robot, _ep(port), {"plant"}, timeout=60)
    s = _session(port)
    try:
        def status() -> NodeStatus:
            r = list(s.get(keys.status(robot, "plant"), timeout=2.0))
            return decode(r[0].ok.payload.to_bytes(), NodeStatus)

        run = s.declare_publisher(keys.key(robot, keys.RUN))
        assert wait_until(lambda: status().tick > 50, timeout=20), "the loop did not start"
        time.sleep(0.3)
        run.put(encode(RunControl(tick=0, t=0.0, src="test", command="pause")))
        assert wait_until(lambda: status().counters["paused"] == 1)
        t1 = status().tick
        time.sleep(0.5)
        t2 = status().tick
        assert t2 == t1, f"plant stepped while paused ({t1} -> {t2})"
        run.put(encode(RunControl(tick=0, t=0.0, src="test", command="resume")))
        assert wait_until(lambda: status().tick > t2 + 100, timeout=5), "no progress after resume"
        assert status().counters["paused"] == 0
    finally:
        s.close()
