"""Process behaviour: SIGINT/SIGTERM shutdown, malformed messages, wmm up/status/down."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from services import keys
from services.launch import free_port_base
from services.messages import NodeStatus, WheelTorque, WheelVelocity, decode, encode

from .conftest import DOUBLES, ROOT, service_cmd, unique_robot, wait_live


def _ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_service_stops_within_2s(procs, sig):
    port, robot = free_port_base(1), unique_robot()
    p = procs.start(service_cmd("admittance", robot, _ep(port), [], "--node-factory", DOUBLES))
    assert "admittance" in wait_live(robot, _ep(port), {"admittance"}, timeout=30)
    t0 = time.monotonic()
    p.send_signal(sig)
    p.wait(timeout=5)
    assert time.monotonic() - t0 < 2.0
    assert b"Traceback" not in p.stderr.read()


def test_malformed_messages_are_counted_not_fatal(procs):
    from services.session import SessionConfig, open_session

    port, robot = free_port_base(1), unique_robot()
    p = procs.start(service_cmd("admittance", robot, _ep(port), [], "--node-factory", DOUBLES))
    wait_live(robot, _ep(port), {"admittance"}, timeout=30)
    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(_ep(port),)))
    try:
        got: list = []
        s.declare_subscriber(keys.key(robot, keys.WHEEL_VELOCITY), lambda smp: got.append(smp.payload.to_bytes()))
        pub = s.declare_publisher(keys.key(robot, keys.WHEEL_TORQUE))
        time.sleep(0.5)
        good = WheelTorque.make(0, 0.0, "platform", tau=np.ones(4))
        bad = [b"garbage", encode(good)[:-3], encode(WheelVelocity.make(0, 0.0, "x", omega=np.ones(4))),
               encode(WheelTorque.make(0, 0.0, "platform", tau=np.array([1.0, np.nan, 0, 0]))),
               encode(WheelTorque.make(0, 0.0, "intruder", tau=np.ones(4))),  # not the stream's producer
               encode(WheelTorque.make(10**6, 0.0, "platform", tau=np.ones(4)))]  # far in the future
        for b in bad:
            pub.put(b)
        pub.put(encode(good))
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None, "node died on a malformed message"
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
                                 "--dashboard-port", str(free_port_base(2)), "--quiet"],
                          cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT)
    pgid = up.pid
    try:
        deadline = time.monotonic() + 40
        listed = False
        while time.monotonic() < deadline and not listed:
            r = subprocess.run(wmm + ["status", "--robot", robot, "--pid-file", str(pid_file), "--json"], cwd=ROOT,
                               capture_output=True, timeout=15)
            if r.returncode == 0 and r.stdout.strip():
                live = json.loads(r.stdout.decode().strip().splitlines()[-1])
                listed = {"plant", "platform", "arm", "admittance"} <= set(live)
            if not listed:
                time.sleep(0.5)
        assert listed, "wmm status did not list every node within 40 s"
        children = [c["pid"] for c in json.loads(pid_file.read_text())["children"]]
        os.killpg(pgid, signal.SIGINT)
        t0 = time.monotonic()
        up.wait(timeout=10)
        while time.monotonic() - t0 < 5 and any(_alive(x) for x in children):
            time.sleep(0.05)
        assert not any(_alive(x) for x in children)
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
