"""`wmm bridge check` moves a robot only once it is confirmed (a terminal's "yes", or --yes),
unless the bridge's status says it is the simulator; and a dead endpoint is one line and
exit 2 in `wmm bridge check` and `wmm record` (issue 27)."""

from __future__ import annotations

import io
import subprocess
import sys
import time

import pytest

from bridgecheck import cli as bridge
from services.commands import common
from services.launch import endpoint, free_port_base
from services.messages import NodeStatus, decode
from tests.cli_helpers import Tty, one_line
from tests.services.conftest import ROOT, TOY_BRIDGE, service_cmd, toy_bridge_cmd, unique_robot, wait_live

WMM = [sys.executable, "-m", "services.cli"]
ROBOT_STATUS = NodeStatus(tick=0, t=0.0, src="plant", node="plant", mode="realtime", pid=42, host="gen3")


def test_yes_confirms_without_asking():
    err = io.StringIO()
    bridge.confirm_move("r", yes=True, stdin=io.StringIO(""), stderr=err)(ROBOT_STATUS)
    assert err.getvalue() == ""


def test_no_terminal_and_no_yes_refuses_naming_the_way_out():
    with pytest.raises(common.BadInput) as e:
        bridge.confirm_move("r", yes=False, stdin=io.StringIO("yes\n"), stderr=io.StringIO())(ROBOT_STATUS)
    text = str(e.value)
    assert "--yes" in text and "'gen3'" in text and "\n" not in text


@pytest.mark.parametrize("answer, goes_on", [("y\n", True), ("YES\n", True), ("\n", False), ("no\n", False),
                                             ("", False)])
def test_a_terminal_is_asked_and_only_yes_goes_on(answer, goes_on):
    err = io.StringIO()
    confirm = bridge.confirm_move("r", yes=False, stdin=Tty(answer), stderr=err)
    if goes_on:
        confirm(ROBOT_STATUS)
    else:
        with pytest.raises(common.BadInput, match="not confirmed"):
            confirm(ROBOT_STATUS)
    assert "Move it? [y/N]" in err.getvalue() and bridge.MOVES in err.getvalue()


def test_a_bridge_without_a_status_is_a_robot():
    with pytest.raises(common.BadInput, match="no valid status/plant reply"):
        bridge.confirm_move("r", yes=False, stdin=io.StringIO(), stderr=io.StringIO())(None)


def _status(robot: str, at: str) -> NodeStatus:
    from services import keys
    from services.session import SessionConfig, open_session

    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(at,)))
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            for r in s.get(keys.status(robot, "plant"), timeout=1.0):
                if r.ok is not None:
                    return decode(r.ok.payload.to_bytes(), NodeStatus)
            time.sleep(0.2)
        raise AssertionError("no status/plant reply")
    finally:
        s.close()


def test_the_mujoco_plant_says_it_is_a_simulator_and_the_toy_bridge_does_not(procs):
    robot, port, port_t = unique_robot(), free_port_base(1), free_port_base(1)
    procs.start(service_cmd("plant", robot, endpoint(port)))
    procs.start(toy_bridge_cmd(robot + "toy", endpoint(port_t)))
    assert _status(robot, endpoint(port)).simulator is True
    assert _status(robot + "toy", endpoint(port_t)).simulator is False  # it leaves the field out


def test_the_check_refuses_a_robot_at_once_without_a_terminal_and_moves_nothing(procs):
    robot, port = unique_robot(), free_port_base(1)
    procs.start(toy_bridge_cmd(robot, endpoint(port)))
    assert "plant" in wait_live(robot, endpoint(port), {"plant"})
    t0 = time.monotonic()
    r = subprocess.run(WMM + ["bridge", "check", "--robot", robot, "--connect", endpoint(port), "--timeout", "8"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "--yes" in one_line(r.stderr) and "does not say it is a simulator" in r.stderr
    assert time.monotonic() - t0 < 8  # at once: no wait for the bridge's run
    # nothing moved: the check stopped before it declared the controllers' tokens, so the
    # bridge never left tick 0 (it starts only once they are live)
    assert "start-up" not in r.stdout and _status(robot, endpoint(port)).counters["tick"] == 0


def test_the_example_bridge_is_the_documented_one():
    doc = (ROOT / "docs" / "bridge.md").read_text()
    assert "examples/toy_bridge.py" in doc and TOY_BRIDGE.exists()
    assert not (ROOT / "tests" / "services" / "toy_bridge.py").exists()  # one copy, the example


# the link wait bounded to 1 s (bridge: --timeout; record: --wait, default 10 s): nothing
# listens there, so any longer wait only adds its length
@pytest.mark.parametrize("command", [["bridge", "check", "--timeout", "1"],
                                     ["record", "--duration", "1", "--wait", "1"]])
def test_a_dead_endpoint_is_one_line_and_exit_2(command, tmp_path):
    dead = endpoint(free_port_base(1))  # nothing listens there
    extra = ["--out", str(tmp_path / "run.mcap")] if command[0] == "record" else []
    t0 = time.monotonic()
    r = subprocess.run(WMM + command + extra + ["--connect", dead], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2, (r.stdout, r.stderr)
    line = one_line(r.stderr)
    assert line.startswith(f"wmm {command[0]}: nothing answers at {dead}"), line
    assert "within 1 s" in line, line  # the bound given, not the default's
    assert time.monotonic() - t0 < 20  # bounded
    assert not (tmp_path / "run.mcap").exists()  # no empty recording left behind


def test_a_dead_router_is_one_line_and_exit_2():
    dead = endpoint(free_port_base(1))
    r = subprocess.run(WMM + ["bridge", "check", "--zenoh-mode", "client", "--connect", dead], cwd=ROOT,
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and one_line(r.stderr).startswith(f"wmm bridge: cannot join the mesh at {dead}")


def _children_argv(pid_file) -> list[list[str]]:
    import json
    from pathlib import Path

    kids = json.loads(pid_file.read_text())["children"]
    return [Path(f"/proc/{c['pid']}/cmdline").read_bytes().decode().split("\0") for c in kids]


def _trajectory(argv: list[str]) -> str | None:
    return argv[argv.index("--trajectory") + 1] if "--trajectory" in argv else None


@pytest.mark.parametrize("named", [None, "joint"])
def test_up_without_the_plant_holds_unless_a_trajectory_is_named(procs, tmp_path, named):
    from tests.services.conftest import wait_until

    robot, port, base = unique_robot(), free_port_base(1), free_port_base(3)
    procs.start(toy_bridge_cmd(robot, endpoint(port)))
    pid_file = tmp_path / "up.json"
    up = procs.start(WMM + ["up", "--without", "plant", "--no-dashboard", "--quiet", "--robot", robot, "--bridge",
                            endpoint(port), "--port-base", str(base), "--pid-file", str(pid_file)]
                     + (["--trajectory", named] if named else []))
    assert wait_until(pid_file.exists, 60.0), up.stderr.read1().decode() if up.poll() is not None else "no pid file"
    argvs = _children_argv(pid_file)
    assert len(argvs) == 3 and all("service" in a for a in argvs)  # platform, arm, admittance; no plant
    assert {_trajectory(a) for a in argvs} == {named or "hold"}
    up.send_signal(2)
    up.wait(timeout=30)
    note = up.stderr.read().decode()
    assert ("trajectory hold" in note) == (named is None), note


def test_up_with_the_plant_keeps_the_scenarios_trajectory(procs, tmp_path):
    from tests.services.conftest import wait_until

    robot, base = unique_robot(), free_port_base(4)
    pid_file = tmp_path / "up.json"
    up = procs.start(WMM + ["up", "--no-dashboard", "--quiet", "--robot", robot, "--port-base", str(base),
                            "--pid-file", str(pid_file)])
    assert wait_until(pid_file.exists, 60.0)
    assert {_trajectory(a) for a in _children_argv(pid_file)} == {None}  # the scenario decides
    up.send_signal(2)
    up.wait(timeout=30)


def test_on_a_terminal_the_check_asks_and_a_no_moves_nothing(procs):
    import os
    import pty

    robot, port = unique_robot(), free_port_base(1)
    procs.start(toy_bridge_cmd(robot, endpoint(port)))
    assert "plant" in wait_live(robot, endpoint(port), {"plant"})
    leader, follower = pty.openpty()  # the check's stdin is a terminal
    try:
        p = subprocess.Popen(WMM + ["bridge", "check", "--robot", robot, "--connect", endpoint(port), "--timeout", "8"],
                             cwd=ROOT, stdin=follower, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        os.write(leader, b"n\n")  # typed ahead: read once the prompt is shown
        out, err = p.communicate(timeout=60)
    finally:
        os.close(leader)
        os.close(follower)
    assert p.returncode == 2, (out, err)
    assert "Move it? [y/N]" in err and "not confirmed: nothing was moved" in err and "Traceback" not in err
    assert "start-up" not in out and _status(robot, endpoint(port)).counters["tick"] == 0


def test_the_set_endpoints_name_the_bridge_of_a_set_without_the_plant(tmp_path):
    import json

    from services.launch import set_endpoints

    kids = [{"pid": 1, "nodes": ["arm"], "listen": "tcp/127.0.0.1:7448"}, {"pid": 2, "nodes": ["dashboard"]}]
    f = tmp_path / "up.json"
    f.write_text(json.dumps({"connect": "tcp/127.0.0.1:7448", "children": kids}))
    assert set_endpoints(f) == ["tcp/127.0.0.1:7448"]
    f.write_text(json.dumps({"connect": "tcp/127.0.0.1:7448", "bridge": "tcp/127.0.0.1:7447", "children": kids}))
    assert set_endpoints(f) == ["tcp/127.0.0.1:7448", "tcp/127.0.0.1:7447"]
    f.write_text(json.dumps({"connect": "x", "bridge": "tcp/127.0.0.1:7448", "children": kids}))
    assert set_endpoints(f) == ["tcp/127.0.0.1:7448"]  # named once


@pytest.mark.slow
def test_estop_and_reset_reach_the_bridge_of_a_set_without_the_plant(procs, tmp_path):
    """`wmm estop` with no --connect against `wmm up --without plant`: the set's pid file
    names the bridge, so the stop is announced by the bridge and confirmed (it used to say
    no plant is live at the controllers' endpoints, exit 1)."""
    from tests.services.conftest import wait_until

    robot, port, base = unique_robot(), free_port_base(1), free_port_base(3)
    procs.start(toy_bridge_cmd(robot, endpoint(port)))
    pid_file = tmp_path / "up.json"
    up = procs.start(WMM + ["up", "--without", "plant", "--no-dashboard", "--quiet", "--robot", robot, "--bridge",
                            endpoint(port), "--port-base", str(base), "--pid-file", str(pid_file)])
    assert wait_until(pid_file.exists, 60.0), up.stderr.read1().decode() if up.poll() is not None else "no pid file"
    assert "plant" in wait_live(robot, endpoint(port), {"plant"}, timeout=60)  # the bridge, as the plant
    for command, says in (("estop", "latched at tick"), ("reset", "released at tick")):
        r = subprocess.run(WMM + [command, "--robot", robot, "--pid-file", str(pid_file), "--timeout", "10"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and says in r.stdout + r.stderr, (command, r.stdout, r.stderr)
    up.send_signal(2)
    up.wait(timeout=30)
