"""Process behaviour: SIGINT/SIGTERM shutdown, malformed messages, wmm up/status/down."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from services import keys
from services.launch import free_port_base
from services.messages import NodeStatus, WheelTorque, WheelVelocity, decode, encode

from .conftest import DOUBLES, ROOT, consumer_session, service_cmd, unique_robot, wait_live, wait_until


def _ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_service_stops_by_its_hard_exit(procs, sig):
    """A service ends on SIGINT/SIGTERM within its hard exit (1.8 s, services/logs.py) plus the
    host's scheduling: 2 s on a quiet host, 2.7 s seen at load average 10 on 2 cores, so the
    bound is the 5 s a node is allowed (docs/services.md)."""
    port, robot = free_port_base(1), unique_robot()
    p = procs.start(service_cmd("admittance", robot, _ep(port), [], "--node-factory", DOUBLES))
    s = consumer_session(robot, _ep(port), [keys.WHEEL_VELOCITY])  # its output's consumer: live at once
    try:
        assert "admittance" in wait_live(robot, _ep(port), {"admittance"}, timeout=30)
        t0 = time.monotonic()
        p.send_signal(sig)
        p.wait(timeout=10)
        assert time.monotonic() - t0 < 5.0
    finally:
        s.close()
    assert b"Traceback" not in p.stderr.read()


def test_malformed_messages_are_counted_not_fatal(procs):
    port, robot = free_port_base(1), unique_robot()
    p = procs.start(service_cmd("admittance", robot, _ep(port), [], "--node-factory", DOUBLES))
    got: list = []
    first = threading.Event()

    def on_velocity(smp) -> None:
        got.append(smp.payload.to_bytes())
        first.set()

    # subscribed before the node is live: its output's consumer, so it declares itself at once
    s = consumer_session(robot, _ep(port), [keys.WHEEL_VELOCITY], on_velocity)
    try:
        wait_live(robot, _ep(port), {"admittance"}, timeout=30)
        pub = s.declare_publisher(keys.key(robot, keys.WHEEL_TORQUE))
        assert wait_until(lambda: pub.matching_status.matching), "the node's wheel-torque subscriber never matched"
        good = WheelTorque.make(0, 0.0, "platform", tau=np.ones(4))
        bad = [b"garbage", encode(good)[:-3], encode(WheelVelocity.make(0, 0.0, "x", omega=np.ones(4))),
               encode(WheelTorque.make(0, 0.0, "platform", tau=np.array([1.0, np.nan, 0, 0]))),
               encode(WheelTorque.make(0, 0.0, "intruder", tau=np.ones(4))),  # not the stream's producer
               encode(WheelTorque.make(10**6, 0.0, "platform", tau=np.ones(4)))]  # far in the future
        for b in bad:
            pub.put(b)
        pub.put(encode(good))
        answered = first.wait(timeout=5)
        assert p.poll() is None, "node died on a malformed message"
        assert answered, "no wheel velocity within 5 s of the well-formed torque"
        assert len(got) == 1
        out = decode(got[0], WheelVelocity)
        assert out.tick == 1  # pipelined: wheel velocity of tick k+1 from torque of tick k
        replies = list(s.get(keys.status(robot, "admittance"), timeout=2.0))
        st = decode(replies[0].ok.payload.to_bytes(), NodeStatus)
        assert st.counters["bad_messages"] == len(bad) - 1  # the future tick is well formed: refused, not bad
        assert st.counters["too_early"] == 1 and st.counters["wrong_source"] == 1
        assert st.counters["steps"] == 1
    finally:
        s.close()


@pytest.mark.slow
def test_wmm_up_status_and_sigint_to_group(tmp_path):
    """The acceptance check: setsid wmm up; wmm status lists the 4 nodes; SIGINT the group."""
    base, robot = free_port_base(4), unique_robot()
    pid_file = tmp_path / "up.json"
    wmm = [sys.executable, "-m", "services.cli"]
    up = subprocess.Popen(wmm + ["up", "--robot", robot, "--port-base", str(base), "--pid-file", str(pid_file),
                                 "--http-port", str(free_port_base(2)), "--quiet"],
                          cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT)
    pgid = up.pid

    def listed() -> bool:
        r = subprocess.run(wmm + ["status", "--robot", robot, "--pid-file", str(pid_file), "--json"], cwd=ROOT,
                           capture_output=True, timeout=15)
        if r.returncode != 0 or not r.stdout.strip():
            return False
        return {"plant", "platform", "arm", "admittance"} <= set(json.loads(r.stdout.decode().strip().splitlines()[-1]))

    try:
        assert wait_until(listed, timeout=40, every=0.5), "wmm status did not list every node within 40 s"
        children = [c["pid"] for c in json.loads(pid_file.read_text())["children"]]
        os.killpg(pgid, signal.SIGINT)
        t0 = time.monotonic()
        up.wait(timeout=10)
        assert wait_until(lambda: not any(_alive(x) for x in children), timeout=5, every=0.05), \
            f"a child of wmm up outlived it: {[x for x in children if _alive(x)]}"
        assert time.monotonic() - t0 < 5.0
    finally:
        if up.poll() is None:
            os.killpg(pgid, signal.SIGKILL)
            up.wait(timeout=5)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie of our own tree counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False
