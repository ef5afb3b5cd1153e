"""Helpers for process-level service tests: loopback only, multicast off, free ports,
bounded waits, and only the pids a test started are ever signalled."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOUBLES = "tests.services.doubles:make_node"


def unique_robot() -> str:
    return "t" + uuid.uuid4().hex[:10]


def service_cmd(nodes: str, robot: str, listen: str, connect: list[str] = (), *extra: str) -> list[str]:
    cmd = [sys.executable, "-m", "services.cli", "service", nodes, "--robot", robot, "--listen", listen]
    for c in connect:
        cmd += ["--connect", c]
    return cmd + list(extra)


class Procs:
    """Processes started by one test; all stopped (SIGKILL if needed) at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, cmd: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("cwd", ROOT)
        kw.setdefault("stdout", subprocess.DEVNULL)
        kw.setdefault("stderr", subprocess.PIPE)
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        p = subprocess.Popen(cmd, env=env, **kw)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 3
        for p in self.procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=2)


@pytest.fixture
def procs():
    ps = Procs()
    yield ps
    ps.stop_all()


def wait_until(pred, timeout: float = 5.0, every: float = 0.02) -> bool:
    """Poll `pred` until it holds (True) or `timeout` [s] passes (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(every)
    return False


def wait_live(robot: str, endpoint: str, names: set[str], timeout: float = 30.0) -> list[str]:
    """Poll liveliness from a fresh peer session until `names` are live (bounded)."""
    from services.session import SessionConfig, live_nodes, open_session

    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(endpoint,)))
    try:
        deadline = time.monotonic() + timeout
        live: list[str] = []
        while time.monotonic() < deadline:
            live = live_nodes(s, robot, timeout=0.3)
            if names <= set(live):
                return live
            time.sleep(0.1)
        return live
    finally:
        s.close()
