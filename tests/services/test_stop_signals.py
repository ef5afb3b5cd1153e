"""Stop signals always stop: a burst of SIGINT/SIGTERM (a user pressing Ctrl-C again and
again; `timeout`, which signals the process and then its group) once hung `wmm up` forever,
its handler re-entered inside Event.set. services.stop_signals takes no lock in the handler.

The fast tests hammer the handler logic in one interpreter; the slow ones signal real
processes (`wmm up`, one node, the dashboard, `wmm record`) and bound their exit.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from services import keys
from services.launch import endpoint, free_port_base
from services.stop_signals import StopSignals

from .conftest import DOUBLES, ROOT, service_cmd, unique_robot, wait_until

HAMMER_S = 60.0  # a hammer that deadlocks is killed (and fails) after this [s]


def storm(n: int = 5000) -> None:
    """`n` SIGINT/SIGTERM from another thread, each handled before the next (a signal sent
    while the same one is pending merges with it), while the main thread takes the stop
    Event's lock over and over (clear, wait): a handler that called Event.set deadlocks here
    (the former one did at once). Runs in a child interpreter (`_hammer`)."""
    sys.setswitchinterval(1e-5)  # hand the GIL over often: the signals land all over the loop
    stop = threading.Event()
    ss = StopSignals(stop)
    done, sent = threading.Event(), [0]

    def sender() -> None:
        for i in range(n):
            before = len(ss.received)
            os.kill(os.getpid(), signal.SIGINT if i % 2 else signal.SIGTERM)
            deadline = time.monotonic() + 5
            while len(ss.received) == before:  # the main thread runs the handler
                if time.monotonic() > deadline:
                    done.set()
                    return
                time.sleep(0)
            sent[0] += 1
        done.set()

    threading.Thread(target=sender, daemon=True).start()
    spins = 0
    while not done.is_set():
        stop.clear()  # the Event's lock, taken by the main thread, again and again
        stop.wait(0)
        spins += 1
    assert sent[0] == n, f"signal {sent[0]} not handled within 5 s"
    assert len(ss.received) == n and set(ss.received) == {signal.SIGINT, signal.SIGTERM}
    stop.clear()
    os.kill(os.getpid(), signal.SIGINT)  # and after the storm a signal still stops
    assert stop.wait(10), "no stop after the storm"
    print(f"storm ok: {n} signals handled, {spins} spins")


def rounds(n: int = 3000) -> None:
    """`n` rounds: clear, raise SIGTERM or SIGINT in the main thread, and the watcher (not
    the handler, which only records it) sets the stop. Runs in a child interpreter."""
    stop = threading.Event()
    ss = StopSignals(stop)
    for i in range(n):
        stop.clear()
        signal.raise_signal(signal.SIGINT if i % 2 else signal.SIGTERM)
        assert stop.wait(5), f"round {i}: stop not set"
    assert len(ss.received) == n and ss.first == signal.SIGTERM
    print(f"rounds ok: {n}")


def _hammer(call: str) -> str:
    """Run `call` of this module in a fresh interpreter, bounded: a deadlock there fails
    here with every thread's stack (faulthandler) instead of hanging pytest."""
    code = (f"import faulthandler; faulthandler.dump_traceback_later({HAMMER_S - 5}, exit=True); "
            f"import tests.services.test_stop_signals as t; t.{call}")
    try:
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=HAMMER_S)
    except subprocess.TimeoutExpired as e:
        raise AssertionError(f"{call}: no end within {HAMMER_S} s\n{e.stderr}") from None
    assert r.returncode == 0, f"{call}: exit {r.returncode}\n{r.stdout}{r.stderr}"
    return r.stdout


# ------------------------------------------------------------------ one interpreter, fast


def test_a_storm_of_signals_while_the_main_thread_holds_the_events_lock():
    assert "storm ok" in _hammer("storm(5000)")


def test_every_signal_sets_stop_round_after_round():
    assert "rounds ok" in _hammer("rounds(3000)")


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers are installed from the main thread only")
def test_close_restores_the_previous_handlers():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    fd = signal.set_wakeup_fd(-1)
    signal.set_wakeup_fd(fd)
    StopSignals(threading.Event()).close()  # no signal: only the installing and restoring
    assert {s: signal.getsignal(s) for s in before} == before
    assert signal.set_wakeup_fd(fd) == fd  # the wakeup fd too


STUCK = """
import os, signal, sys, threading
from services.stop_signals import StopSignals
stop = threading.Event()
StopSignals(stop, hard_exit_s={hard}, exit_code=lambda s: {{signal.SIGINT: 130, signal.SIGTERM: 0}}[s],
            repeat_exit={repeat}, before_exit=lambda: os.write(1, b"before_exit\\n"))
print("ready", flush=True)
threading.Thread(target=lambda: stop.wait() and print("stopping", flush=True), daemon=True).start()
lock = threading.Lock()
lock.acquire()
lock.acquire()  # the main thread is stuck for good: only the watcher can end the process
"""


def _run_stuck(sigs: list[int], hard: float, repeat: int | None) -> tuple[int, float, str]:
    """A process whose main thread never returns: its exit code, seconds from the first
    signal to its exit, its stdout after "stopping". The first signal is sent alone and
    seen (a signal sent while the same one is still pending merges with it), then the rest."""
    p = subprocess.Popen([sys.executable, "-c", STUCK.format(hard=hard, repeat=repeat)], cwd=ROOT,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        t0 = time.monotonic()
        os.kill(p.pid, sigs[0])
        assert p.stdout.readline().strip() == "stopping"
        for s in sigs[1:]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, s)
        rc = p.wait(timeout=10)
        return rc, time.monotonic() - t0, p.stdout.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=5)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 0)])
def test_the_hard_exit_does_not_need_the_main_thread(sig, code):
    rc, took, out = _run_stuck([sig], hard=0.3, repeat=None)
    assert rc == code
    assert 0.25 < took < 5.0
    assert out == "before_exit\n"


def test_a_repeated_signal_exits_at_once_where_asked():
    rc, took, out = _run_stuck([signal.SIGINT, signal.SIGINT], hard=60, repeat=130)
    assert rc == 130 and took < 5.0 and out == "before_exit\n"


def test_a_repeated_signal_changes_nothing_where_not_asked():
    rc, took, _ = _run_stuck([signal.SIGTERM] * 30, hard=0.5, repeat=None)
    assert rc == 0 and 0.45 < took < 5.0  # the hard exit of the first signal, not earlier


SETTLING = """
import signal, sys, threading
from services.stop_signals import StopSignals, settle_all
stop = threading.Event()
StopSignals(stop)
print("ready", flush=True)
stop.wait()
if {settle}:
    settle_all()  # what services.cli does once a command has returned
    assert all(signal.getsignal(s) == signal.SIG_IGN for s in (signal.SIGINT, signal.SIGTERM))
print("settled", flush=True)
sys.exit(0)  # the interpreter's teardown, under a hail of SIGINT
"""


def _hail(settle: bool) -> int:
    """A process that stopped on SIGINT and exits 0, while SIGINT keeps coming every ms until
    it is gone: its exit status."""
    p = subprocess.Popen([sys.executable, "-c", SETTLING.format(settle=settle)], cwd=ROOT, stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        os.kill(p.pid, signal.SIGINT)
        assert p.stdout.readline().strip() == "settled"
        deadline = time.monotonic() + 10
        while p.poll() is None and time.monotonic() < deadline:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGINT)
            time.sleep(0.001)
        return p.wait(timeout=5)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=5)


def test_a_settled_process_keeps_its_status_through_repeated_signals():
    """After the stop, `settle_all` (services.cli, once the command returned) ignores further
    stop signals: CPython puts SIG_DFL back for its
    Python-level handlers while it finalizes, so a SIGINT landing then would end a process
    that had stopped cleanly with -2 (the 2xINT burst of a node, seen once in a CI run).
    The hail hits that window most times, not every time (a loaded CI host once missed it):
    up to 5 tries to show the window is real, then 3 settled runs that must all exit 0."""
    assert any(_hail(settle=False) == -signal.SIGINT for _ in range(5))  # the window is real
    assert [_hail(settle=True) for _ in range(3)] == [0, 0, 0]


# ------------------------------------------------------------------ real processes, slow

BURSTS = [pytest.param((signal.SIGINT,) * 2, id="2xINT"), pytest.param((signal.SIGTERM,) * 3, id="3xTERM"),
          pytest.param((signal.SIGINT,) * 30, id="30xINT"), pytest.param("timeout", id="timeout-INT")]
WMM = [sys.executable, "-m", "services.cli"]
NODES = {"plant", "platform", "arm", "admittance"}
TIMEOUT_S = 300  # `timeout`'s own time: never reached (see Run.stop)


def _alive(pid: int) -> bool:
    """Running (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _burst(pid: int, sigs) -> float:
    """Send every signal of `sigs` back to back; the time of the first."""
    t0 = time.monotonic()
    for s in sigs:
        with contextlib.suppress(ProcessLookupError):  # gone mid-burst: fine
            os.kill(pid, s)
    return t0


class Run:
    """One process under test, started (under `timeout -s INT` for the burst "timeout"),
    signalled once ready, and bounded. Only the pids it started are ever killed."""

    def __init__(self, cmd: list[str], tmp: Path, burst) -> None:
        self.burst = burst
        self.out, self.err = tmp / "out.txt", tmp / "err.txt"
        pre = ["timeout", "-s", "INT", str(TIMEOUT_S)] if burst == "timeout" else []
        with self.out.open("w") as o, self.err.open("w") as e:
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
            self.proc = subprocess.Popen(pre + cmd, cwd=ROOT, env=env, stdout=o, stderr=e, start_new_session=True,
                                         preexec_fn=_die_with_parent)
        self.extra: list[int] = []  # more pids to make sure of (wmm up's children)

    def stop(self, bound: float) -> tuple[int, float]:
        """Signal, wait within `bound`; (exit code, seconds from the first signal to the exit).

        `timeout` is expired by hand: SIGALRM is its own timer's signal, and it does what it
        does at the end of its time (SIGINT to the command, then to its process group)."""
        t0 = _burst(self.proc.pid, (signal.SIGALRM,) if self.burst == "timeout" else self.burst)
        try:
            rc = self.proc.wait(timeout=bound + 5)
        except subprocess.TimeoutExpired:
            rc = None
        took = time.monotonic() - t0
        print(f"exit {rc} {took:.2f} s after the first signal")  # shown with -rP
        assert rc is not None and took < bound, f"exit {rc} after {took:.1f} s (bound {bound} s)\n{self.log()}"
        return rc, took

    def log(self) -> str:
        return "\n".join((self.out.read_text(errors="replace") + self.err.read_text(errors="replace"))
                         .splitlines()[-40:])

    def close(self) -> None:
        """Stop whatever is left of this run: the process and every descendant (a test that
        failed early never read wmm up's pid file), by pid: SIGTERM, then SIGKILL."""
        pids = list(dict.fromkeys(_tree(self.proc.pid) + self.extra))
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)  # wmm up stops its own children
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=8)
        for pid in pids:
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM it when pytest dies (killed by a CI timeout, no
    teardown), so no set outlives the run (`wmm up` then stops its own children)."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _tree(pid: int) -> list[int]:
    """`pid` and its descendants (Linux /proc: every thread's children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for f in Path(f"/proc/{p}/task").glob("*/children"):
            with contextlib.suppress(OSError, ValueError):
                todo += [int(x) for x in f.read_text().split()]
    return out


@pytest.fixture
def run_of(tmp_path):
    runs: list[Run] = []

    def start(cmd: list[str], burst) -> Run:
        r = Run(cmd, tmp_path, burst)
        runs.append(r)
        return r

    yield start
    for r in runs:
        r.close()


def _serving(log: Path) -> set[str]:
    """The nodes that logged "serving" (their zenoh session open, the host declared) in a
    JSON-lines log. Read from the log, not over zenoh: an observer session in this process
    can wedge (zenoh 1.10.2, services/session_probe.py) and hang the test."""
    nodes = set()
    for line in log.read_text(errors="replace").splitlines():
        if '"serving"' in line:
            with contextlib.suppress(ValueError):
                rec = json.loads(line)
                if rec.get("msg") == "serving":
                    nodes.update(rec.get("node", "").split("+"))
    return nodes


@pytest.mark.slow
@pytest.mark.parametrize("burst", BURSTS)
def test_wmm_up_stops_on_a_burst_within_20s_and_leaves_no_child(run_of, tmp_path, burst):
    base, robot, pid_file = free_port_base(4), unique_robot(), tmp_path / "up.json"
    r = run_of(WMM + ["up", "--no-dashboard", "--robot", robot, "--port-base", str(base), "--pid-file",
                      str(pid_file)], burst)
    assert wait_until(lambda: NODES <= _serving(r.err) and pid_file.exists(), timeout=60, every=0.1), \
        f"not every node came up\n{r.log()}"
    info = json.loads(pid_file.read_text())
    kids = [c["pid"] for c in info["children"]]
    r.extra = [info["pid"], *kids]
    rc, _ = r.stop(bound=20.0)
    assert rc == (124 if burst == "timeout" else 0), r.log()  # a graceful stop (1: the last resort)
    assert not _alive(info["pid"])
    assert wait_until(lambda: not any(_alive(x) for x in kids), timeout=2), "a child of wmm up outlived it"
    assert not pid_file.exists()


@pytest.mark.slow
@pytest.mark.parametrize("burst", BURSTS)
def test_a_node_stops_on_a_burst_within_5s(run_of, burst):
    port, robot = free_port_base(1), unique_robot()
    r = run_of(service_cmd("admittance", robot, endpoint(port), [], "--node-factory", DOUBLES), burst)
    # its output's consumer, in a process of its own: the node serves at once, not after
    # ROUTE_WAIT_S (tests/services/consumer.py)
    consumer = subprocess.Popen([sys.executable, "-m", "tests.services.consumer", robot, endpoint(port),
                                 keys.WHEEL_VELOCITY], cwd=ROOT, stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_die_with_parent)
    try:
        assert wait_until(lambda: "admittance" in _serving(r.err), timeout=30, every=0.1), r.log()
        rc, _ = r.stop(bound=5.0)
    finally:
        consumer.stdin.close()  # it leaves; ended by its pid if it does not
        try:
            consumer.wait(timeout=5)
        except subprocess.TimeoutExpired:
            consumer.kill()
            consumer.wait(timeout=5)
    assert rc in ((124,) if burst == "timeout" else (0, 130)), r.log()
    assert "Traceback" not in r.log()


@pytest.mark.slow
@pytest.mark.parametrize("burst", BURSTS)
def test_the_dashboard_stops_on_a_burst_within_5s(run_of, burst):
    http, z = free_port_base(2), free_port_base(1)
    # normal CPU priority: at its default (idle) a host busy with other work would starve it
    r = run_of(WMM + ["service", "dashboard", "--robot", unique_robot(), "--http-port", str(http),
                      "--viser-port", str(http + 1), "--connect", endpoint(z), "--cpu-priority", "normal"],
               burst)
    assert wait_until(lambda: "dashboard: http://" in r.out.read_text(), timeout=30, every=0.1), r.log()
    rc, _ = r.stop(bound=5.0)
    assert rc in ((124,) if burst == "timeout" else (0, 130)), r.log()


@pytest.mark.slow
@pytest.mark.parametrize("burst", BURSTS)
def test_wmm_record_stops_on_a_burst_within_5s_with_its_file_whole(run_of, tmp_path, burst):
    from mcap.reader import make_reader

    out = tmp_path / "run.mcap"
    r = run_of(WMM + ["record", "--out", str(out), "--robot", unique_robot(), "--listen", endpoint(free_port_base(1))],
               burst)
    assert wait_until(lambda: "Ctrl-C stops" in r.out.read_text(), timeout=30, every=0.1), r.log()
    rc, _ = r.stop(bound=5.0)
    assert rc == (124 if burst == "timeout" else 0), r.log()
    with out.open("rb") as f:
        assert make_reader(f).get_summary() is not None  # a repeated signal did not cut the summary off
