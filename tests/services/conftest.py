"""Helpers for process-level service tests: loopback only, multicast off, free ports,
bounded waits, and only the pids a test started are ever signalled."""

from __future__ import annotations

import contextlib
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
TOY_BRIDGE = ROOT / "examples" / "toy_bridge.py"  # the bridge to start from (docs/bridge.md), run as users do


def toy_bridge_cmd(robot: str, listen: str, *extra: str) -> list[str]:
    """`python examples/toy_bridge.py --robot R --listen E ...`."""
    return [sys.executable, str(TOY_BRIDGE), "--robot", robot, "--listen", listen, *extra]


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


TCP_OPEN = {"01", "08"}  # ESTABLISHED, CLOSE_WAIT (include/net/tcp_states.h, as /proc/net/tcp prints them)


def open_tcp_links(pid: int) -> int:
    """How many TCP connections process `pid` still holds (established, or closed by the peer
    and not yet read to the end by `pid`): its sockets' inodes looked up in its /proc/net/tcp*.

    A zenoh peer closes a link only after it has read that link to its end, so 0 once the
    other processes have exited means every message they sent it has reached its callbacks."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    n = 0
    for table in ("tcp", "tcp6"):
        try:
            rows = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            f = row.split()
            n += f[3] in TCP_OPEN and f[9] in inodes
    return n


def listening(port: int) -> bool:
    """Something accepts TCP connections on 127.0.0.1:`port` (a node's zenoh listener)."""
    import socket

    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def consumer_session(robot: str, endpoint: str, streams: list[str], on_sample=None, timeout: float = 30.0):
    """A peer session connected to a lone node at `endpoint` (once it listens there, bounded),
    subscribed to its output `streams` (each sample to `on_sample`). A controller declares
    itself live only once its outputs have a consumer, or after services.host.ROUTE_WAIT_S
    (5 s) without one: a test that gives it one skips that wait. The caller closes it."""
    from services import keys
    from services.session import SessionConfig, open_session

    port = int(endpoint.rsplit(":", 1)[1])
    assert wait_until(lambda: listening(port), timeout), f"nothing listens at {endpoint} within {timeout} s"
    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(endpoint,)))
    for stream in streams:
        s.declare_subscriber(keys.key(robot, stream), on_sample or (lambda _sample: None))
    return s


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


@contextlib.contextmanager
def lone_host(node, robot: str, monkeypatch):
    """A real-time ServiceHost of the one `node` on a loopback session of its own, no
    telemetry, closed after; it waits 0.1 s for routes (no consumers here)."""
    from services.host import HostConfig, ServiceHost
    from services.session import SessionConfig, open_session

    monkeypatch.setattr("services.host.ROUTE_WAIT_S", 0.1)
    session = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), gossip=False))
    h = None
    try:
        h = ServiceHost([node], session, HostConfig(robot=robot, mode="realtime", telemetry_hz=0.0))
        yield h
    finally:
        if h is not None:
            h.close()
        session.close()
