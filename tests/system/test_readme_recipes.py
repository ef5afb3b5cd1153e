"""The README's recipes (a) and (c), run as written: the commands are read from README.md's
code blocks, verbatim, and each promise the README makes about their output is checked.

The recipes use the default ports (zenoh 7447..7452, dashboard 8800/8801) because that is what
a newcomer runs; each test first checks that those ports are free and fails naming the one that
is taken (a set of your own still running) rather than testing someone else's processes.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # the README's fixed ports; a real-time bridge check


def recipe(letter: str) -> list[str]:
    """The commands of the first code block under the README heading `### (letter) ...`."""
    text = README.read_text()
    m = re.search(rf"^### \({letter}\)[^\n]*\n(.*?)^```\n(.*?)^```", text, re.S | re.M)
    assert m, f"README.md has no recipe ({letter}) with a code block"
    cmds = [line.strip() for line in m.group(2).splitlines() if line.strip()]
    assert cmds, f"recipe ({letter}) has an empty code block"
    return cmds


def prose(letter: str) -> str:
    text = README.read_text()
    m = re.search(rf"^### \({letter}\)[^\n]*\n(.*?)(?=^### |^## )", text, re.S | re.M)
    assert m
    return m.group(1)


def assert_ports_free(ports: list[int]) -> None:
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                pytest.fail(f"port {port} is taken: stop the set that holds it (wmm down) and rerun")


def wait_listening(port: int, proc: subprocess.Popen, timeout: float = 60.0) -> bool:
    """Poll (bounded) until 127.0.0.1:`port` accepts TCP connections, or `proc` has exited."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


class Background:
    """A README command started in its own session; its output collected line by line."""

    def __init__(self, cmd: str):
        self.cmd = cmd
        self.lines: list[str] = []
        self.proc = subprocess.Popen(cmd, shell=True, cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.2)
        tail = "\n".join(self.lines[-30:])
        pytest.fail(f"`{self.cmd}` never printed /{pattern}/ within {timeout} s "
                    f"(rc {self.proc.poll()}); its last lines:\n{tail}")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int | None:
        """Signal our own process group (we started it; by pid) and wait."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
                return None
        return self.proc.returncode


def get_when_up(url: str, timeout: float) -> str:
    """The page at url, retried while the server is still starting (connection refused)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=30) as r:
                assert r.status == 200
                return r.read().decode()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)


def wait_status(nodes: list[str], timeout: float) -> bool:
    """True once `wmm status` lists every one of nodes live with a tick that advances."""
    deadline = time.monotonic() + timeout
    first: dict[str, int] = {}
    while time.monotonic() < deadline:
        st = run(".venv/bin/wmm status", timeout=60)
        rows = {ln.split()[0]: ln.split() for ln in st.stdout.splitlines()[2:] if len(ln.split()) >= 5}
        if all(n in rows for n in nodes):
            ticks = {n: int(rows[n][4]) for n in nodes}
            if first and all(ticks[n] > first[n] for n in nodes):
                return True
            first = first or ticks
        time.sleep(0.5)  # a `wmm status` run itself takes longer: the ticks have moved on (1 kHz)
    return False


def run(cmd: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, shell=True, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


STARTED_WITHIN_S = 5.0  # every node steps within this of the first tracking line (5 stall limits)


def test_recipe_a_runs_the_simulation_with_its_dashboard_and_stops_it():
    up_cmd, status_cmd, down_cmd = recipe("a")
    assert up_cmd == "make up", "recipe (a) starts with the quick start's own command"
    assert_ports_free([7447, 7448, 7449, 7450, 8800, 8801])
    up = Background(up_cmd)
    try:
        # Promised: the dashboard URL, then the live tracking errors.
        url = up.wait_for(r"dashboard: (http://127\.0\.0\.1:8800/)", timeout=240).group(1)
        up.wait_for(r"t =\s+[\d.]+ s\s+max\|q_d - q\| = [\d.e+-]+ rad", timeout=120)
        assert "<html" in get_when_up(url, timeout=120).lower(), "the printed URL serves the dashboard page"

        # Promised: `wmm status` lists the four nodes live, each with its rate and tick. A query
        # at the first tracking line (the plant's state 0) read the admittance at tick 0 once in
        # CI (not in 4 starts here), likely a first answer lost at the start, which the master's
        # re-send recovers (the 1 s stall limit, services/clock.py). So within a bound, not at
        # once; a failure prints what `make up` printed, for the diagnosis.
        deadline = time.monotonic() + STARTED_WITHIN_S
        while True:
            st = run(status_cmd, timeout=60)
            assert st.returncode == 0, st.stderr
            assert "4 live node(s)" in st.stdout, st.stdout
            rows = {ln.split()[0]: ln.split() for ln in st.stdout.splitlines()[2:] if ln.strip()}
            assert set(rows) == {"plant", "platform", "arm", "admittance"}, st.stdout
            idle = [cols for cols in rows.values() if not (float(cols[3]) > 0 and int(cols[4]) > 0)]
            if not idle or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert not idle, (f"nodes with no rate or tick {STARTED_WITHIN_S} s after the first tracking line: {idle}; "
                          "`make up` printed:\n" + "\n".join(up.lines[-40:]))

        # Promised: `wmm down` prints `stopped` and ends the set.
        dn = run(down_cmd, timeout=60)
        assert dn.returncode == 0 and "stopped" in dn.stdout, dn.stdout + dn.stderr
        up.proc.wait(timeout=60)
    finally:
        up.stop()


def test_recipe_c_checks_the_example_bridge_and_runs_the_controllers_on_hold():
    cmds = recipe("c")
    assert len(cmds) == 5, cmds
    bridge1_cmd, check_cmd, bridge2_cmd, up_cmd, estop_cmd = cmds
    for c in (bridge1_cmd, bridge2_cmd):
        assert c.endswith(" &") and "examples/toy_bridge.py" in c, "the bridge runs in the background"
    assert (ROOT / "examples/toy_bridge.py").is_file()
    assert "--trajectory" not in up_cmd, "the recipe relies on the hold default"
    assert_ports_free([7447, 7448, 7449, 7450, 7451, 8800, 8801])
    port = int(re.search(r"--listen tcp/127\.0\.0\.1:(\d+)", bridge1_cmd).group(1))  # the bridges' (7447)
    started: list[Background] = []
    try:
        bridge = Background(bridge1_cmd.removesuffix(" &"))
        started.append(bridge)
        # its session listening (was: a 2 s sleep); the check itself waits for its first state
        assert wait_listening(port, bridge.proc), "\n".join(bridge.lines)
        assert bridge.proc.poll() is None, "\n".join(bridge.lines)
        # Promised: a line per requirement, [pass] or [FAIL], ending `N passed, 0 failed`.
        chk = run(check_cmd, timeout=400)
        out = chk.stdout + chk.stderr
        assert chk.returncode == 0, out
        summary = re.search(r"bridge check: (\d+) passed, (\d+) failed", out)
        assert summary and int(summary.group(1)) > 0 and summary.group(2) == "0", out
        assert "[FAIL]" not in out and "[pass]" in out, out
        # Promised: its last requirement asks the bridge to leave.
        bridge.proc.wait(timeout=30)

        bridge2 = Background(bridge2_cmd.removesuffix(" &"))
        started.append(bridge2)
        assert wait_listening(port, bridge2.proc), "\n".join(bridge2.lines)  # was: a 2 s sleep
        # Promised: the controllers start on `hold` and say so; they tick against the bridge.
        up = Background(up_cmd)
        started.append(up)
        up.wait_for(r"wmm up: against a bridge the controllers hold the robot", timeout=240)
        assert wait_status(["platform", "arm", "admittance"], timeout=240), \
            "wmm status lists the three controllers ticking"
        # Promised: `wmm estop` prints the bridge's latch announcement.
        es = run(estop_cmd, timeout=60)
        assert es.returncode == 0, es.stdout + es.stderr
        assert re.search(r"latched at tick \d+", es.stdout + es.stderr), es.stdout + es.stderr
    finally:
        for b in reversed(started):
            b.stop()
