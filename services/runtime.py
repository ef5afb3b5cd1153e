"""The zenoh runtime: session, presence, message I/O, schedulers, watchdogs, shutdown.

One `ServiceHost` hosts any group of nodes in one process. Streams produced and
consumed inside the group are delivered by direct call (no serialization); every other
consumed stream comes from a zenoh subscriber (remote origin only), every produced
stream goes to a zenoh publisher when a remote subscriber matches. Received payloads
are decoded and validated (services.messages); bad ones are dropped, counted, logged.

Lockstep: every node steps when its inputs for tick k are present (LockstepScheduler);
the plant publishes state 0 once every expected node's liveliness token is visible and
re-sends its last state when the loop stalls (nodes answer a re-sent state with their
last outputs). Real time: the plant steps on the wall clock (RealtimePlantClock), the
controllers on each new state with the latest other inputs (RealtimeScheduler).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from services import keys
from services.messages import (
    GainsAck,
    GainsUpdate,
    Message,
    MessageError,
    NodeStatus,
    RunControl,
    Telemetry,
    decode,
    encode,
)
from services.nodes import DT, Node, PlantNode
from services.scheduler import LockstepScheduler, RealtimePlantClock, RealtimeScheduler
from services.session import SessionConfig, live_nodes, open_session, zenoh_config  # noqa: F401

log = logging.getLogger("wmm.runtime")

WARMUP_TICKS = 100  # throughput is reported over the ticks after these (first steps build caches)

# ---------------------------------------------------------------------------- logging


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ts, level, logger, msg, plus `extra={"fields": {...}}`."""

    def __init__(self, node: str = "") -> None:
        super().__init__()
        self.node = node

    def format(self, record: logging.LogRecord) -> str:
        d: dict[str, Any] = {
            "ts": round(record.created, 6),
            "level": record.levelname.lower(),
            "logger": record.name,
            "pid": record.process,
            "msg": record.getMessage(),
        }
        if self.node:
            d["node"] = self.node
        f = getattr(record, "fields", None)
        if isinstance(f, dict):
            d.update(f)
        if record.exc_info:
            d["exc"] = self.formatException(record.exc_info)
        return json.dumps(d, default=str)


def setup_logging(node: str = "", level: str = "INFO") -> None:
    """Structured (JSON lines) logs on stderr."""
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(JsonFormatter(node))
    root.addHandler(h)
    root.setLevel(level.upper())


# ---------------------------------------------------------------------------- signals


def install_signal_handlers(stop: threading.Event, hard_exit_s: float = 1.8) -> None:
    """SIGINT/SIGTERM set `stop`; if shutdown takes longer than hard_exit_s, os._exit."""

    def handler(signum, frame):  # noqa: ARG001
        if stop.is_set():
            os._exit(130)
        stop.set()
        t = threading.Timer(hard_exit_s, lambda: os._exit(0 if signum == signal.SIGTERM else 130))
        t.daemon = True
        t.start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


# ---------------------------------------------------------------------------- latest value


class LatestValue:
    """Thread-safe latest-value slot with its arrival time (for control inputs)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.value: Any = None
        self.arrived_ns = 0
        self.count = 0

    def put(self, v: Any, now_ns: int | None = None) -> None:
        with self._lock:
            self.value = v
            self.arrived_ns = time.monotonic_ns() if now_ns is None else now_ns
            self.count += 1

    def get(self) -> tuple[Any, float]:
        """(value, age [s]) — age is inf before the first value."""
        with self._lock:
            if self.value is None:
                return None, float("inf")
            return self.value, (time.monotonic_ns() - self.arrived_ns) / 1e9


class Watchdog:
    """Staleness watchdog per stream: `feed(stream)` on every message, `check()` logs each
    stream older than its limit once (and again after it recovered)."""

    def __init__(self, limits_s: dict[str, float]) -> None:
        self.limits = dict(limits_s)
        self.last: dict[str, float] = {s: time.monotonic() for s in limits_s}
        self.stale: dict[str, bool] = {s: False for s in limits_s}
        self.events: dict[str, int] = {s: 0 for s in limits_s}

    def feed(self, stream: str) -> None:
        if stream in self.last:
            self.last[stream] = time.monotonic()
            if self.stale[stream]:
                self.stale[stream] = False
                log.info("stream fresh again", extra={"fields": {"stream": stream}})

    def check(self, extra: dict | None = None) -> list[str]:
        now = time.monotonic()
        out = []
        for s, lim in self.limits.items():
            age = now - self.last[s]
            if age > lim:
                out.append(s)
                if not self.stale[s]:
                    self.stale[s] = True
                    self.events[s] += 1
                    fields_ = {"stream": s, "age_s": round(age, 3), **(extra or {})}
                    log.warning("stream stale", extra={"fields": fields_})
        return out


# ---------------------------------------------------------------------------- host


SPIN_NS = 250_000  # the last 0.25 ms before a deadline is spun: sleep() overshoots ~0.1-0.4 ms here


def _sleep_until(due_ns: int) -> None:
    """Wake at `due_ns` (monotonic) within a few microseconds: sleep most of the way, then spin.

    Measured on this project's VMs, time.sleep overshoots by ~0.36 ms at the median, which
    alone made the real-time plant miss most 1 ms slots.
    """
    remaining = due_ns - time.monotonic_ns()
    if remaining > SPIN_NS:
        time.sleep((remaining - SPIN_NS) / 1e9)
    while time.monotonic_ns() < due_ns:
        time.sleep(0)  # releases the GIL: command callbacks run during the spin


def _pct(a: list[float] | np.ndarray) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"n": 0, "p50": None, "p99": None, "mean": None}
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "mean": float(a.mean())}


@dataclass
class HostConfig:
    """Runtime options of one process.

    Attributes:
        robot: key prefix component (``wmm/<robot>/...``).
        mode: "lockstep" or "realtime".
        telemetry_hz: telemetry publication rate per node [Hz] (0: off).
        expect: nodes that must be live before the plant starts (lockstep and real time).
        pace: lockstep only, cap the loop at pace x real time (None: as fast as possible).
        exit_at_end: stop this process when the plant's run ends (ctl/run "stop").
        report: write a JSON report of timings and counters here at exit.
        stale_s: staleness watchdog limit per consumed stream [s].
    """

    robot: str = "default"
    mode: str = "lockstep"
    telemetry_hz: float = 50.0
    expect: tuple[str, ...] = ("plant", "platform", "arm", "admittance")
    pace: float | None = None
    exit_at_end: bool = False
    report: str | None = None
    stale_s: float = 1.0
    record: str | None = None
    start_delay_s: float = 0.3
    max_samples: int = 200_000
    extra: dict = field(default_factory=dict)


class _ClockAdapter:
    """RealtimePlantClock as a consumer of command streams."""

    def __init__(self, clock: RealtimePlantClock) -> None:
        self.clock = clock
        self.node = clock.node
        self.steps = 0

    def offer(self, stream: str, msg: Message, now_ns: int | None = None) -> list:
        self.clock.on_command(stream, msg, time.time_ns() if now_ns is None else now_ns)
        return []


class ServiceHost:
    """Hosts `nodes` in this process on `session` (see module docstring)."""

    def __init__(self, nodes: list[Node], session: zenoh.Session, cfg: HostConfig) -> None:
        self.nodes = nodes
        self.session = session
        self.cfg = cfg
        self.robot = cfg.robot
        self.lock = threading.RLock()
        self.stop = threading.Event()
        self.closing = False
        self.paused = False
        self._resume_pending = False
        self._paused_at = 0
        self.lockstep = cfg.mode == "lockstep"
        if cfg.mode not in ("lockstep", "realtime"):
            raise ValueError(f"unknown mode {cfg.mode!r}; valid: lockstep, realtime")
        self.plant: PlantNode | None = next((n for n in nodes if isinstance(n, PlantNode)), None)
        self.clock: RealtimePlantClock | None = None
        self.consumers: dict[str, Any] = {}
        for n in nodes:
            if n is self.plant and not self.lockstep:
                answers = {keys.ARM_TORQUE: 1 if n.cfg.torque_delay else 0,
                           keys.WHEEL_VELOCITY: 1 if n.cfg.pipeline else 0}
                self.clock = RealtimePlantClock(n, answers, stale_ticks=int(cfg.extra.get("stale_ticks", 50)))
                self.consumers[n.name] = _ClockAdapter(self.clock)
            else:
                self.consumers[n.name] = LockstepScheduler(n) if self.lockstep else RealtimeScheduler(n)
        self.routes: dict[str, list[Any]] = defaultdict(list)
        for n in nodes:
            for p in n.ports:
                self.routes[p.stream].append(self.consumers[n.name])
        produced = {s for n in nodes for s in n.outputs}
        consumed = {p.stream for n in nodes for p in n.ports}
        self.remote_in = sorted(consumed - produced)
        # counters
        self.bad: dict[str, int] = defaultdict(int)
        self._bad_logged: dict[str, float] = {}
        self.received: dict[str, int] = defaultdict(int)
        self.sent: dict[str, int] = defaultdict(int)
        self.hop_us: dict[str, list[float]] = defaultdict(list)
        self.cb_us: list[float] = []
        self.step_us: dict[str, list[float]] = {n.name: [] for n in nodes}
        self.tel_every = max(1, int(round(1.0 / (cfg.telemetry_hz * DT)))) if cfg.telemetry_hz > 0 else 0
        self.tel_count: dict[str, int] = {n.name: 0 for n in nodes}
        for n in nodes:  # nodes build their telemetry only on the ticks that publish it
            n.tel_every = self.tel_every
        self._gains_last: dict[str, float] = {}
        self._rate: dict[str, deque] = {n.name: deque(maxlen=8) for n in nodes}
        self.started_ns = 0
        self.finished_ns = 0
        self.watchdog = Watchdog({s: cfg.stale_s for s in self.remote_in})
        self._declare()

    # --- zenoh declarations -----------------------------------------------------------
    def _declare(self) -> None:
        s, r = self.session, self.robot
        rel = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self.pubs: dict[str, zenoh.Publisher] = {}
        for n in self.nodes:
            for out in n.outputs:
                self.pubs[out] = s.declare_publisher(keys.key(r, out), express=True, priority=zenoh.Priority.REAL_TIME,
                                                     congestion_control=rel,
                                                     allowed_destination=zenoh.Locality.REMOTE)
        self.tel_pubs = {n.name: s.declare_publisher(keys.telemetry(r, n.name),
                                                     allowed_destination=zenoh.Locality.REMOTE)
                         for n in self.nodes}
        self.ack_pubs = {n.name: s.declare_publisher(keys.gains_ack(r, n.name)) for n in self.nodes}
        self.run_pub = s.declare_publisher(keys.key(r, keys.RUN))
        self.subs = []
        for stream in self.remote_in:
            self.subs.append(s.declare_subscriber(keys.key(r, stream), self._make_cb(stream),
                                                  allowed_origin=zenoh.Locality.REMOTE))
        self.subs.append(s.declare_subscriber(keys.key(r, keys.RUN), self._on_run))
        self.queryables = []
        for n in self.nodes:
            self.subs.append(s.declare_subscriber(keys.gains(r, n.name), self._make_gains_cb(n)))
            self.queryables.append(s.declare_queryable(keys.gains(r, n.name), self._make_gains_query(n)))
            self.queryables.append(s.declare_queryable(keys.status(r, n.name), self._make_status_query(n)))
        self.tokens = [s.liveliness().declare_token(keys.alive(r, n.name)) for n in self.nodes]
        log.info("node up", extra={"fields": {"nodes": [n.name for n in self.nodes], "mode": self.cfg.mode,
                                              "subscribes": self.remote_in, "publishes": sorted(self.pubs)}})

    # --- message path -----------------------------------------------------------------
    def _count_bad(self, stream: str, err: Exception) -> None:
        self.bad[stream] += 1
        now = time.monotonic()
        if now - self._bad_logged.get(stream, -1e9) > 1.0:
            self._bad_logged[stream] = now
            log.warning("bad message dropped", extra={"fields": {"stream": stream, "error": str(err),
                                                                 "bad_total": self.bad[stream]}})

    def _make_cb(self, stream: str):
        mtype = keys.stream_type(stream)
        direct_clock = self.clock is not None and all(isinstance(c, _ClockAdapter) for c in self.routes[stream])

        def cb(sample: zenoh.Sample) -> None:
            if self.closing:
                return
            now_ns = time.time_ns()
            t0 = time.perf_counter()
            try:
                msg = decode(sample.payload.to_bytes(), mtype)
            except MessageError as e:
                self._count_bad(stream, e)
                return
            except Exception as e:  # never let a payload kill the node
                self._count_bad(stream, e)
                return
            self.received[stream] += 1
            hop = self.hop_us[stream]
            if len(hop) < self.cfg.max_samples:
                hop.append((now_ns - msg.stamp_ns) / 1e3)
            self.watchdog.feed(stream)
            if direct_clock:  # real-time plant command: latest-value slot, no step lock
                self.clock.on_command(stream, msg, now_ns)
                return
            with self.lock:
                try:
                    self._dispatch(stream, msg, now_ns)
                except Exception:
                    log.exception("node step failed", extra={"fields": {"stream": stream, "tick": msg.tick}})
            if len(self.cb_us) < self.cfg.max_samples:
                self.cb_us.append((time.perf_counter() - t0) * 1e6)

        return cb

    def _dispatch(self, stream: str, msg: Message, now_ns: int | None = None) -> None:
        """Deliver to local consumers; publish what they produce (remote + local)."""
        q: deque = deque([(stream, msg)])
        while q:
            s, m = q.popleft()
            for c in self.routes.get(s, ()):
                before = getattr(c, "steps", 0)
                if isinstance(c, _ClockAdapter):
                    out = c.offer(s, m, now_ns)
                else:
                    out = c.offer(s, m)
                if out:
                    self._publish(out)
                    q.extend(out)
                    if getattr(c, "steps", 0) != before:
                        self._after_step(c.node)
            now_ns = None

    def _publish(self, out: list[tuple[str, Message]]) -> None:
        for s, m in out:
            if m.tick > 0 and s == keys.STATE and self.cfg.pace:
                self._pace(m.tick)
            pub = self.pubs.get(s)
            if pub is not None:
                pub.put(encode(m))
                self.sent[s] += 1
            if s == keys.STATE:
                if self.clock is not None:
                    self.clock.published(m.tick, time.time_ns())
                if m.tick == WARMUP_TICKS:
                    self.t_warm = time.perf_counter()

    def _pace(self, tick: int) -> None:
        due = self.started_ns + int(tick * DT / self.cfg.pace * 1e9)
        delay = (due - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)

    def _after_step(self, node: Node) -> None:
        lst = self.step_us[node.name]
        if len(lst) < self.cfg.max_samples:
            lst.append(node.step_us)
        if not self.tel_every:
            return
        self.tel_count[node.name] += 1
        if node.telemetry:
            pub = self.tel_pubs[node.name]
            try:
                arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in node.telemetry.items()}
                k = getattr(self.consumers[node.name], "next_k", 0) - 1
                pub.put(encode(Telemetry(tick=k, t=k * DT, src=node.name, node=node.name, arrays=arrays)))
            except Exception as e:  # telemetry never stops control
                self._count_bad(f"telemetry/{node.name}", e)

    # --- side channels ----------------------------------------------------------------
    def _on_run(self, sample: zenoh.Sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RunControl)
        except MessageError as e:
            self._count_bad(keys.RUN, e)
            return
        if m.command == "stop":
            log.info("run stop received", extra={"fields": {"from": m.src}})
            self.stop.set()
        elif self.plant is not None:  # pause/resume act on the clock master only
            self.set_paused(m.command == "pause", m.src)

    def set_paused(self, paused: bool, src: str = "") -> None:
        """Pause/resume the plant between ticks. Lockstep: the plant stops stepping (inputs keep
        buffering) and resumes exactly where it was. Real time: the clock stops, sim time is
        frozen, and the wall clock re-anchors on resume (no catch-up).

        No lock here: with every node in this process the whole run is one dispatch chain
        holding the step lock, so the flag is read between ticks and the master thread
        restarts the chain on resume (`_lockstep_master`)."""
        if paused == self.paused:
            return
        now = time.monotonic_ns()
        if paused:
            self._paused_at = now
        elif self.started_ns:
            self.started_ns += now - self._paused_at  # pacing restarts from here, no catch-up
        self.paused = paused
        c = self.consumers[self.plant.name]
        if isinstance(c, LockstepScheduler):
            if paused:
                c.paused = True
            else:
                self._resume_pending = True
        log.info("run paused" if paused else "run resumed", extra={"fields": {"from": src, "tick": self.plant.tick}})

    def _make_gains_cb(self, node: Node):
        def cb(sample: zenoh.Sample) -> None:
            try:
                m = decode(sample.payload.to_bytes(), GainsUpdate)
            except MessageError as e:
                self._count_bad(f"config/{node.name}/gains", e)
                return
            self.apply_gains(node, m)

        return cb

    def apply_gains(self, node: Node, m: GainsUpdate) -> GainsAck:
        """Apply between ticks (under the step lock), rate-limited, logged, acknowledged."""
        now = time.monotonic()
        ok, err, active = True, "", {}
        if node.controller is None or not hasattr(node.controller, "set_gains"):
            ok, err = False, f"node {node.name!r} has no gains"
        elif now - self._gains_last.get(node.name, -1e9) < 0.1:
            ok, err = False, "rate limited: at most 10 updates/s"
        else:
            with self.lock:
                try:
                    active = node.controller.set_gains(dict(m.gains))
                    self._gains_last[node.name] = now
                except (ValueError, TypeError) as e:
                    ok, err = False, str(e)
        if not active and node.controller is not None and hasattr(node.controller, "get_gains"):
            active = node.controller.get_gains()
        log.info("gains update", extra={"fields": {"node": node.name, "ok": ok, "error": err, "gains": dict(m.gains)}})
        ack = GainsAck(tick=0, t=0.0, src=node.name, node=node.name, request_id=m.request_id, ok=ok, error=err,
                       gains=_plain(active))
        self.ack_pubs[node.name].put(encode(ack))
        return ack

    def _make_gains_query(self, node: Node):
        def q(query: zenoh.Query) -> None:
            c = node.controller
            g = c.get_gains() if c is not None and hasattr(c, "get_gains") else {}
            ack = GainsAck(tick=0, t=0.0, src=node.name, node=node.name, gains=_plain(g))
            query.reply(keys.gains(self.robot, node.name), encode(ack))

        return q

    def _make_status_query(self, node: Node):
        def q(query: zenoh.Query) -> None:
            query.reply(keys.status(self.robot, node.name), encode(self.status(node)))

        return q

    def status(self, node: Node) -> NodeStatus:
        c = self.consumers[node.name]
        hist = self._rate[node.name]
        rate = 0.0
        if len(hist) >= 2 and hist[-1][0] > hist[0][0]:
            rate = (hist[-1][1] - hist[0][1]) / (hist[-1][0] - hist[0][0])
        counters = {
            "steps": int(getattr(c, "steps", 0) if not isinstance(c, _ClockAdapter) else node.tick),
            "bad_messages": int(sum(self.bad.values())),
            "received": int(sum(self.received.values())),
            "sent": int(sum(self.sent.values())),
            "tick": int(getattr(c, "next_k", getattr(node, "tick", 0))),
            "paused": int(self.paused and node is self.plant),
        }
        return NodeStatus(tick=counters["tick"], t=counters["tick"] * DT, src=node.name, node=node.name,
                          mode=self.cfg.mode, rate_hz=float(rate), pid=os.getpid(), host=socket.gethostname(),
                          counters=counters)

    def _sample_rates(self) -> None:
        now = time.monotonic()
        for n in self.nodes:
            c = self.consumers[n.name]
            steps = n.tick if isinstance(c, _ClockAdapter) else getattr(c, "steps", 0)
            self._rate[n.name].append((now, steps))

    # --- main loop --------------------------------------------------------------------
    def wait_for_peers(self) -> bool:
        need = set(self.cfg.expect) - {n.name for n in self.nodes}
        last_log = 0.0
        while not self.stop.is_set():
            live = set(live_nodes(self.session, self.robot, timeout=0.3))
            if need <= live:
                return True
            if time.monotonic() - last_log > 5.0:
                last_log = time.monotonic()
                log.info("waiting for nodes", extra={"fields": {"missing": sorted(need - live)}})
            self.stop.wait(0.05)
        return False

    def run(self) -> int:
        """Serve until stopped (signal, ctl/run stop, or the plant's run end)."""
        if self.plant is not None:
            if not self.wait_for_peers():
                return 0
            self.stop.wait(self.cfg.start_delay_s)
            if self.stop.is_set():
                return 0
            self.started_ns = time.monotonic_ns()
            self.t0_wall = time.perf_counter()
            if self.lockstep:
                with self.lock:
                    self._publish_start()
                return self._lockstep_master()
            return self._realtime_master()
        next_rate = 0.0
        while not self.stop.is_set():
            self.stop.wait(0.2)
            if time.monotonic() >= next_rate:
                next_rate = time.monotonic() + 0.5
                self._sample_rates()
            if self.lockstep:
                self.watchdog.check()
        return 0

    def _publish_start(self) -> None:
        self._emit(self.plant.start())

    def _emit(self, out: list[tuple[str, Message]]) -> None:
        """Publish a step's outputs and deliver them to this process's own consumers."""
        self._publish(out)
        for s, m in out:
            self._dispatch(s, m)

    def _lockstep_master(self) -> int:
        sched: LockstepScheduler = self.consumers["plant"]
        last_tick, last_change = -1, time.monotonic()
        next_rate = 0.0
        while not self.stop.is_set():
            self.stop.wait(0.05)
            now = time.monotonic()
            if now >= next_rate:
                next_rate = now + 0.5
                self._sample_rates()
            if self.plant.done:
                self.finished_ns = time.monotonic_ns()
                self.t1_wall = time.perf_counter()
                log.info("run complete", extra={"fields": {"ticks": self.plant.tick,
                                                           "wall_s": round(self.t1_wall - self.t0_wall, 3)}})
                self._end_run()
                return 0
            if self._resume_pending:
                self._resume_pending = False
                with self.lock:
                    self._emit(sched.set_paused(False))
            if self.plant.tick != last_tick or self.paused:
                last_tick, last_change = self.plant.tick, now
            elif now - last_change > self.cfg.stale_s:
                with self.lock:
                    log.warning("lockstep stalled, re-sending state",
                                extra={"fields": {"tick": self.plant.tick, "waiting_for": sched.waiting_for()}})
                    if self.plant.last_state is not None:
                        self._publish([(keys.STATE, self.plant.last_state)])
                last_change = now
        return 0

    def _realtime_master(self) -> int:
        clock = self.clock
        assert clock is not None
        dt_ns = int(DT * 1e9)
        with self.lock:
            self._publish_start()
        # Start the wall clock once every command stream answered state 0 (first steps are slow).
        first = [s for s in clock.latest if clock.first_tick.get(s, 0) == 0]
        deadline = time.monotonic() + 15.0
        while not self.stop.is_set() and time.monotonic() < deadline:
            if all(clock.latest[s] is not None or clock.pending[s] for s in first):
                break
            self.stop.wait(0.001)
        t0 = time.monotonic_ns()
        k = 0
        next_rate = 0.0
        self.overruns = 0
        self.wake_late_us: list[float] = []
        while not self.stop.is_set() and not self.plant.done:
            if self.paused:  # sim time frozen; the slots restart from now on resume
                self.stop.wait(0.001)
                t0 = time.monotonic_ns() - k * dt_ns
                continue
            k += 1
            due = t0 + k * dt_ns
            now = time.monotonic_ns()
            if due > now:
                _sleep_until(due)
            else:
                # The plant itself missed its slot: count it and re-anchor the clock (never
                # run faster than real time to catch up); yield so command callbacks get the lock.
                self.overruns += 1
                if now - due > dt_ns:
                    t0 = now - k * dt_ns
                    due = now
                time.sleep(0)
            woke = time.monotonic_ns()
            if len(self.wake_late_us) < self.cfg.max_samples:
                self.wake_late_us.append((woke - due) / 1e3)
            with self.lock:
                self._emit(clock.step())
                self._after_step(self.plant)
            if woke / 1e9 >= next_rate:
                next_rate = woke / 1e9 + 0.5
                self._sample_rates()
        self.t1_wall = time.perf_counter()
        if self.plant.done:
            self._end_run()
        return 0

    def _end_run(self) -> None:
        if self.cfg.exit_at_end:
            self.run_pub.put(encode(RunControl(tick=self.plant.tick, t=self.plant.tick * DT, src="plant",
                                               command="stop")))
            self.stop.set()

    # --- report / shutdown ------------------------------------------------------------
    def report(self) -> dict:
        rep: dict[str, Any] = {
            "pid": os.getpid(),
            "nodes": [n.name for n in self.nodes],
            "mode": self.cfg.mode,
            "bad_messages": dict(self.bad),
            "received": dict(self.received),
            "sent": dict(self.sent),
            "hop_us": {s: v for s, v in self.hop_us.items()},
            "callback_us": _pct(self.cb_us),
            "step_us": {n: _pct(v) for n, v in self.step_us.items()},
        }
        for n in self.nodes:
            c = self.consumers[n.name]
            if isinstance(c, LockstepScheduler):
                rep.setdefault("duplicates", {})[n.name] = c.duplicates
        if self.plant is not None and hasattr(self, "t0_wall"):
            wall = getattr(self, "t1_wall", time.perf_counter()) - self.t0_wall
            t1 = getattr(self, "t1_wall", time.perf_counter())
            steady = None
            if hasattr(self, "t_warm") and self.plant.tick > WARMUP_TICKS and t1 > self.t_warm:
                steady = (self.plant.tick - WARMUP_TICKS) / (t1 - self.t_warm)
            rep["plant"] = {"ticks": self.plant.tick, "wall_s": wall,
                            "ticks_per_s_total": self.plant.tick / wall if wall > 0 else 0.0,
                            "ticks_per_s": steady if steady is not None else (self.plant.tick / wall if wall else 0.0),
                            "warmup_ticks": WARMUP_TICKS}
            if self.clock is not None:
                rep["realtime"] = self.clock.summary()
                rep["overruns"] = getattr(self, "overruns", 0)
                rep["wake_late_us"] = _pct(getattr(self, "wake_late_us", []))
        return rep

    def close(self) -> None:
        self.closing = True
        with self.lock:
            for t in self.tokens:
                try:
                    t.undeclare()
                except Exception:
                    pass
        if self.cfg.report:
            try:
                with open(self.cfg.report, "w") as f:
                    json.dump(self.report(), f)
            except OSError as e:
                log.error("cannot write report", extra={"fields": {"path": self.cfg.report, "error": str(e)}})
        if self.cfg.record and self.plant is not None:
            save_states(self.cfg.record, self.plant.states)


def save_states(path: str, states: list) -> None:
    """All recorded plant states as one .npz (field -> (N, ...) array, plus tick, t)."""
    from services.messages import PlantState

    arrays = {n: np.stack([getattr(s, n) for s in states]) for n in PlantState.ARRAYS} if states else {}
    arrays["tick"] = np.array([s.tick for s in states], dtype=np.int64)
    arrays["t"] = np.array([s.t for s in states], dtype=float)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def states_to_arrays(states: list) -> dict[str, np.ndarray]:
    from services.messages import PlantState

    arrays = {n: np.stack([getattr(s, n) for s in states]) for n in PlantState.ARRAYS}
    arrays["tick"] = np.array([s.tick for s in states], dtype=np.int64)
    arrays["t"] = np.array([s.t for s in states], dtype=float)
    return arrays


def _plain(g: dict) -> dict:
    """Gains as msgpack-able numbers / lists of numbers."""
    out = {}
    for k, v in (g or {}).items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            out[str(k)] = [float(x) for x in v]
        elif isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
            out[str(k)] = float(v)
    return out
