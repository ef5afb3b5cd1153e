"""The zenoh host: any group of nodes in one process, wired to the mesh.

Streams produced and consumed inside the group are delivered by direct call through
`services.routing.Router` (no serialization), the same FIFO routing the in-process bus
uses; every other consumed stream comes from a zenoh subscriber (remote origin only), and
every produced stream goes to a zenoh publisher. Received payloads are decoded and
validated (`services.messages`); bad ones are dropped, counted and logged.

The side channels (gains, status, run control) are in `services.control_plane`; the
clock masters (lockstep, real time) in `services.clock`.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from services import keys
from services.clock import LockstepMaster, RealtimeMaster, RealtimePlantClock
from services.control_plane import ControlPlane
from services.faultinject import Faults, FaultyPut, Wedge
from services.messages import Message, MessageError, RunControl, Telemetry, decode, encode
from services.nodes.base import DT, Node
from services.persist import SAVE_PERIOD_S, EstimateStore
from services.recording import save_states
from services.routing import Consumer, Router
from services.samples import Samples
from services.scheduler import LockstepScheduler, RealtimeScheduler, consumer_for
from services.session import live_nodes
from services.session_probe import SessionProbe
from services.watchdog import Watchdog

log = logging.getLogger("wmm.host")

WARMUP_TICKS = 100  # throughput is reported over the ticks after these (first steps build caches)
MODES = ("lockstep", "realtime")
ROUTE_WAIT_S = 5.0  # a controller waits this long for its consumers before declaring itself live
CHANNEL_DEPTH = 4096  # messages a FIFO-channel input holds (lockstep: a few ticks at most)
CHANNEL_POLL_S = 2e-5  # poll period while a node waits for a channel input [s]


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
        expect: nodes that must be live before the plant starts.
        pace: lockstep: cap the loop at pace x real time (None: as fast as possible). Real
            time: the plant's clock runs at pace x real time (None: 1), a slot of DT / pace
            of wall time; for a host that cannot keep 1 kHz (limits in ticks hold as they are).
        exit_at_end: stop this process when the plant's run ends (ctl/run "stop").
        report: write a JSON report of timings and counters here at exit.
        stale_s: staleness watchdog limit per consumed stream [s].
        record: plant only: save every state to this .npz at exit.
        start_delay_s: wait after every expected node is live, before state 0.
        max_samples: each timing series keeps its newest max_samples values (services.samples).
        stale_ticks: real time: a command stream older than this many ticks brings a safe stop.
        state_dir: save each controller's estimates here once a second (services.persist).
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
    stale_ticks: int = 50
    state_dir: str | None = None
    extra: dict = field(default_factory=dict)


class ServiceHost:
    """Hosts `nodes` in this process on `session` (see module docstring)."""

    def __init__(self, nodes: list[Node], session: zenoh.Session, cfg: HostConfig) -> None:
        if cfg.mode not in MODES:
            raise ValueError(f"unknown mode {cfg.mode!r}; valid: {', '.join(MODES)}")
        self.nodes = nodes
        self.session = session
        self.cfg = cfg
        self.robot = cfg.robot
        self.lock = threading.RLock()  # one step at a time in this process
        self.stop = threading.Event()
        self.closing = False
        self.paused = False
        self.resume_pending = False
        self._paused_at = 0
        self.lockstep = cfg.mode == "lockstep"
        self.plant: Any = next((n for n in nodes if n.clock_master), None)
        self._announced = False  # the safe-stop state last announced (announce_safe_stop)
        self.resent_states = 0  # states the lockstep master re-sent on a stall (status `resent`)
        self.clock: RealtimePlantClock | None = None
        self.consumers: dict[str, Consumer] = {}
        for n in nodes:
            if n is self.plant and not self.lockstep:
                answers = {keys.ARM_TORQUE: 1 if n.cfg.torque_delay else 0,  # type: ignore[attr-defined]
                           keys.WHEEL_VELOCITY: 1 if n.cfg.pipeline else 0}  # type: ignore[attr-defined]
                self.clock = RealtimePlantClock(n, answers, stale_ticks=cfg.stale_ticks)
                self.consumers[n.name] = self.clock
            else:
                self.consumers[n.name] = consumer_for(n, self.lockstep)
        self.router = Router(self.consumers.values(), self.publish)
        produced = {s for n in nodes for s in n.outputs}
        self.remote_in = sorted(self.router.streams_consumed() - produced)
        # counters and samples
        self.bad: dict[str, int] = defaultdict(int)
        self.wrong_source = 0
        self.restart: str | None = None  # a restart was requested (the trajectory, "" for the scenario's)
        self.peers_lost = 0
        self._bad_logged: dict[str, float] = {}
        self.received: dict[str, int] = defaultdict(int)
        self.sent: dict[str, int] = defaultdict(int)
        self.hop_us: dict[str, Samples] = defaultdict(lambda: Samples(cfg.max_samples))
        self.cb_us = Samples(cfg.max_samples)
        self.step_us: dict[str, Samples] = {n.name: Samples(cfg.max_samples) for n in nodes}
        self.tel_every = max(1, int(round(1.0 / (cfg.telemetry_hz * DT)))) if cfg.telemetry_hz > 0 else 0
        for n in nodes:  # nodes build their telemetry only on the ticks that publish it
            n.tel_every = self.tel_every
            n.after_step = self._after_step
        self._rate: dict[str, deque] = {n.name: deque(maxlen=8) for n in nodes}
        self.started_ns = 0
        self.t0_wall: float | None = None
        self.t1_wall: float | None = None
        self.t_warm: float | None = None
        self.master: LockstepMaster | RealtimeMaster | None = None
        self.watchdog = Watchdog({s: cfg.stale_s for s in self.remote_in})
        self.control = ControlPlane(self)
        self.faults = Faults.from_env()  # the fault-injection suite only (WMM_FAULTS)
        self.wedge: Wedge | None = None
        if self.faults:
            mine = [self.faults.wedge[n.name] for n in nodes if n.name in self.faults.wedge]
            self.wedge = Wedge(min(mine)) if mine else None
            log.warning("fault injection on", extra={"fields": {"drop": self.faults.drop, "delay": self.faults.delay,
                                                                "wedge_after_s": min(mine) if mine else None}})
        self._declare()
        name = "+".join(n.name for n in nodes)
        self.probe = SessionProbe(session, keys.key(self.robot, f"probe/{name}/{os.getpid()}"),
                                  before_put=(lambda: self.wedge.check(start=False)) if self.wedge else None)

    # --- zenoh declarations -----------------------------------------------------------
    def _declare(self) -> None:
        s, r = self.session, self.robot
        rel = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self.pubs: dict[str, Any] = {}  # stream -> put(payload)
        self._publishers: dict[str, zenoh.Publisher] = {}
        for n in self.nodes:
            for out in n.outputs:
                pub = s.declare_publisher(keys.key(r, out), express=True, priority=zenoh.Priority.REAL_TIME,
                                          congestion_control=rel, allowed_destination=zenoh.Locality.REMOTE)
                self.pubs[out] = FaultyPut(self.faults, out, pub.put, self.wedge) if self.faults else pub.put
                self._publishers[out] = pub
        self.tel_pubs = {n.name: s.declare_publisher(keys.telemetry(r, n.name),
                                                     allowed_destination=zenoh.Locality.REMOTE)
                         for n in self.nodes}
        self.run_pub = s.declare_publisher(keys.key(r, keys.RUN))
        wake = self._wake_streams()
        # The other remote inputs are validated on arrival and queue (bounded) until a wake
        # stream's message steps the node. Not a zenoh FIFO channel: a full one blocks zenoh's
        # receive thread, so a flood on one key (100 000 fuzzed payloads) wedged the session.
        # Built before any subscriber: a node joining a running set gets states at once, and
        # each one drains these queues.
        self.channels: dict[str, deque] = {stream: deque() for stream in self.remote_in if stream not in wake}
        self.overflow = 0  # channel inputs dropped because CHANNEL_DEPTH were already queued
        self.subs = [s.declare_subscriber(keys.key(r, stream), self._make_cb(stream),
                                          allowed_origin=zenoh.Locality.REMOTE) for stream in sorted(wake)]
        self._channel_subs = [s.declare_subscriber(keys.key(r, stream), self._make_channel_cb(stream),
                                                   allowed_origin=zenoh.Locality.REMOTE)
                              for stream in self.channels]
        self.control.declare(s)
        self.live_sub = s.liveliness().declare_subscriber(keys.alive(r, "*"), self._on_liveliness)
        self._await_routes()
        self.tokens = [s.liveliness().declare_token(keys.alive(r, n.name)) for n in self.nodes]
        log.info("node up", extra={"fields": {"nodes": [n.name for n in self.nodes], "mode": self.cfg.mode,
                                              "subscribes": self.remote_in, "publishes": sorted(self.pubs)}})

    def _await_routes(self) -> None:
        """A controller declares its presence only once its remote consumers' subscriptions
        have reached it (every output publisher matches), bounded by ROUTE_WAIT_S.

        The clock master starts the run when every expected node is live; without this a
        consumer's subscription could still be on its way to its producer when state 0 goes
        out and the producer's first answer would be lost. The master's re-send recovers it
        (services.clock.states_to_resend), but only after a --stale wait."""
        if self.plant is not None:
            return
        local = self.router.streams_consumed()
        need = {s: p for s, p in self._publishers.items() if s not in local}
        deadline = time.monotonic() + ROUTE_WAIT_S
        while need and time.monotonic() < deadline and not self.stop.is_set():
            need = {s: p for s, p in need.items() if not p.matching_status}
            if need:
                time.sleep(0.01)
        if need:
            log.info("no consumer yet", extra={"fields": {"streams": sorted(need), "waited_s": ROUTE_WAIT_S}})

    def _wake_streams(self) -> set[str]:
        """Remote inputs that wake this process: in lockstep one per node (its `wake_on`, or
        its first remote port), so a node wakes once per tick, not once per input; in real
        time every input (the controllers' latest values and the plant's command slots
        keep their arrival times)."""
        if not self.lockstep:
            return set(self.remote_in)
        wake = set()
        for n in self.nodes:
            remote = [p.stream for p in n.ports if p.stream in self.remote_in]
            if remote:
                wake.add(n.wake_on if n.wake_on in remote else remote[0])
        return wake

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        """Presence of the other nodes: a lost token (a node that died or left) is logged at once."""
        node = str(sample.key_expr).rsplit("/", 1)[-1]
        if node in {n.name for n in self.nodes}:
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            self.peers_lost += 1
            log.warning("node lost", extra={"fields": {"peer": node, "lost_total": self.peers_lost}})
        else:
            log.info("node live", extra={"fields": {"peer": node}})

    # --- message path -----------------------------------------------------------------
    def count_bad(self, stream: str, err: Exception) -> None:
        """Drop a bad message: count it, and log at most once a second per stream."""
        self.bad[stream] += 1
        now = time.monotonic()
        if now - self._bad_logged.get(stream, -1e9) > 1.0:
            self._bad_logged[stream] = now
            log.warning("bad message dropped", extra={"fields": {"stream": stream, "error": str(err),
                                                                 "bad_total": self.bad[stream]}})

    def _make_cb(self, stream: str):
        mtype = keys.stream_type(stream)
        only_clock = self.clock is not None and self.router.routes.get(stream) == [self.clock]

        def cb(sample: zenoh.Sample) -> None:
            if self.closing:
                return
            now_ns = time.time_ns()
            t0 = time.perf_counter()
            msg = self._accept(stream, mtype, sample, now_ns)
            if msg is None:
                return
            if only_clock:  # real-time plant command: latest-value slot, no step lock
                self.clock.on_command(stream, msg, now_ns)  # type: ignore[union-attr]
                return
            with self.lock:
                try:
                    self._drain_channels()
                    refused = self._refused()
                    self.router.deliver(stream, msg, now_ns)
                    if self._refused() == refused:  # a refused (stale, future, repeated) tick waits for nothing:
                        self._await_channels()      # else a flood of them would each wait up to --stale
                except Exception:  # a failing step is logged; the node keeps serving
                    log.exception("node step failed", extra={"fields": {"stream": stream, "tick": msg.tick}})
            self.cb_us.append((time.perf_counter() - t0) * 1e6)

        return cb

    def _accept(self, stream: str, mtype: type[Message], sample: zenoh.Sample, now_ns: int) -> Message | None:
        """Decode and validate one received sample, with its counters (None: dropped)."""
        try:
            msg = decode(sample.payload.to_bytes(), mtype)
        except MessageError as e:
            self.count_bad(stream, e)
            return None
        want = keys.STREAMS[stream].src
        if want is not None and msg.src != want:
            self.wrong_source += 1
            self.count_bad(stream, MessageError(f"{mtype.TYPE}.src: {msg.src!r} may not publish on {stream} "
                                                f"(expected {want!r})"))
            return None
        self.received[stream] += 1
        self.hop_us[stream].append((now_ns - msg.stamp_ns) / 1e3)
        self.watchdog.feed(stream)
        return msg

    def _refused(self) -> int:
        """Inputs the lockstep schedulers of this process refused or answered again so far."""
        return sum(c.too_late + c.too_early + c.duplicates for c in self.consumers.values()
                   if isinstance(c, LockstepScheduler))

    def _make_channel_cb(self, stream: str):
        mtype = keys.stream_type(stream)
        queue = self.channels[stream]

        def cb(sample: zenoh.Sample) -> None:
            if self.closing:
                return
            msg = self._accept(stream, mtype, sample, time.time_ns())
            if msg is None:
                return
            if len(queue) >= CHANNEL_DEPTH:  # never block zenoh's thread: drop the oldest, counted
                try:
                    queue.popleft()
                    self.overflow += 1
                except IndexError:  # drained meanwhile
                    pass
            queue.append(msg)

        return cb

    def _drain_channels(self, only: str | None = None) -> int:
        """Deliver every message waiting in the channel queues (or in channel `only`)."""
        n = 0
        for stream, queue in self.channels.items():
            if only is not None and stream != only:
                continue
            while queue:
                try:
                    msg = queue.popleft()
                except IndexError:
                    break
                self.router.deliver(stream, msg)
                n += 1
        return n

    def _await_channels(self) -> None:
        """A node that now waits only for channel inputs gets them here (they were sent before
        the wake stream's message, so they are due within a hop); bounded by `stale_s`."""
        if not self.channels:
            return
        deadline = time.monotonic() + self.cfg.stale_s
        while not self.stop.is_set():
            need = None
            for c in self.consumers.values():
                missing = c.missing() if isinstance(c, LockstepScheduler) else []
                if missing and all(m in self.channels for m in missing):
                    need = missing[0]
                    break
            if need is None or time.monotonic() > deadline:
                return
            if not self._drain_channels(need):
                time.sleep(CHANNEL_POLL_S)

    def emit(self, out: list[tuple[str, Message]]) -> None:
        """Publish a step's outputs and deliver them to this process's own consumers."""
        self.router.put(out)
        self.router.drain()

    def publish(self, out: list[tuple[str, Message]]) -> list[tuple[str, Message]]:
        """The router's transport: put every message on zenoh (if anyone remote consumes it)."""
        for s, m in out:
            if m.tick > 0 and s == keys.STATE and self.cfg.pace and self.lockstep:
                self._pace(m.tick)
            put = self.pubs.get(s)
            if put is not None:
                put(encode(m))
                self.sent[s] += 1
            if s == keys.STATE:
                if self.clock is not None:
                    self.clock.published(m.tick, time.time_ns())
                if m.tick == WARMUP_TICKS:
                    self.t_warm = time.perf_counter()
        return out

    def _pace(self, tick: int) -> None:
        due = self.started_ns + int(tick * DT / self.cfg.pace * 1e9)  # type: ignore[operator]
        delay = (due - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)

    def announce_safe_stop(self) -> None:
        """The clock master tells every node when its safe stop latches or is released,
        whatever latched it (a stale stream, an e-stop): run control estop / reset with src
        "plant" and t = the latch time, so controllers stop their reference where the robot
        stopped (ControlPlane._safe_stop). Checked after every plant step."""
        latched = bool(self.plant.estop_latched)
        if latched == self._announced:
            return
        self._announced = latched
        k = int(self.plant.latched_at) if latched else int(self.plant.tick)
        try:
            self.run_pub.put(encode(RunControl(tick=k, t=k * DT, src=self.plant.name,
                                               command="estop" if latched else "reset",
                                               arg=str(getattr(self.plant, "latched_by", ""))[:200])))
        except Exception as e:  # an announcement never stops the plant
            self.count_bad(keys.RUN, e)

    def _after_step(self, node: Node, k: int) -> None:
        """Node hook after every step: the safe-stop announcement (clock master), its timing
        sample and its (decimated) telemetry."""
        if node is self.plant:
            self.announce_safe_stop()
        self.step_us[node.name].append(node.step_us)
        if not node.telemetry or not node.telemetry_due(k):
            return
        try:
            arrays = {k_: np.atleast_1d(np.asarray(v, dtype=float)) for k_, v in node.telemetry.items()}
            self.tel_pubs[node.name].put(encode(Telemetry(tick=k, t=k * DT, src=node.name, node=node.name,
                                                          arrays=arrays)))
        except Exception as e:  # telemetry never stops control
            self.count_bad(f"telemetry/{node.name}", e)

    # --- run state ----------------------------------------------------------------------
    def set_paused(self, paused: bool, src: str = "") -> None:
        """Pause/resume the plant between ticks. Lockstep: the plant stops stepping (inputs keep
        buffering) and resumes exactly where it was. Real time: the clock stops, sim time is
        frozen, and the wall clock re-anchors on resume (no catch-up).

        No lock here: with every node in this process the whole run is one dispatch chain
        holding the step lock, so the flag is read between ticks and the master thread
        restarts the chain on resume (`LockstepMaster`)."""
        if paused == self.paused or self.plant is None:
            return
        now = time.monotonic_ns()
        if paused:
            self._paused_at = now
        elif self.started_ns:
            self.started_ns += now - self._paused_at  # pacing restarts from here, no catch-up
        c = self.consumers[self.plant.name]
        if isinstance(c, LockstepScheduler):
            if paused:
                c.paused = True  # before self.paused: status reports a pause only the loop has seen
            else:
                self.resume_pending = True
        self.paused = paused
        log.info("run paused" if paused else "run resumed", extra={"fields": {"from": src, "tick": self.plant.tick}})

    def next_tick(self, node: Node) -> int:
        """The tick `node` steps next."""
        c = self.consumers[node.name]
        if isinstance(c, LockstepScheduler):
            return c.next_k
        if isinstance(c, RealtimeScheduler):
            return max(c.last_k + 1, 0)
        return int(node.tick)  # type: ignore[attr-defined]

    def sample_rates(self) -> None:
        now = time.monotonic()
        for n in self.nodes:
            self._rate[n.name].append((now, n.steps))

    def rate_hz(self, node: Node) -> float:
        hist = self._rate[node.name]
        if len(hist) >= 2 and hist[-1][0] > hist[0][0]:
            return (hist[-1][1] - hist[0][1]) / (hist[-1][0] - hist[0][0])
        return 0.0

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

    def _rate_loop(self) -> None:
        while not self.stop.wait(0.5):
            self.sample_rates()

    def run(self) -> int:
        """Serve until stopped (signal, ctl/run stop, or the plant's run end)."""
        threading.Thread(target=self._rate_loop, name="rates", daemon=True).start()
        if self.plant is None:
            self.control.join_running_set(self.session)
        else:
            if not self.wait_for_peers():
                return 0
            if self.stop.wait(self.cfg.start_delay_s):
                return 0
            self.started_ns = time.monotonic_ns()
            self.t0_wall = time.perf_counter()
            self.master = LockstepMaster(self) if self.lockstep else RealtimeMaster(self, self.clock)  # type: ignore[arg-type]
            return self.master.run()
        last_save = time.monotonic()
        while not self.stop.wait(0.2):
            if self.lockstep:  # a stale warning says what each node waits for (a stall's diagnosis)
                self.watchdog.check(lambda: {**{n: {"waiting_for": c.waiting_for(), **c.dropped()}
                                                for n, c in self.consumers.items() if isinstance(c, LockstepScheduler)},
                                             "bad_messages": dict(self.bad), "overflow": self.overflow})
            if self.cfg.state_dir and time.monotonic() - last_save >= SAVE_PERIOD_S:
                last_save = time.monotonic()
                self.save_estimates()
        return 0

    def save_estimates(self) -> None:
        """Persist every controller's estimates (services.persist), between ticks."""
        for n in self.nodes:
            if n.controller is not None:
                with self.lock:
                    EstimateStore(self.cfg.state_dir, n.name).save(n.controller)

    def end_run(self) -> None:
        """The plant's run is over: log it and, with exit_at_end, stop every node."""
        self.t1_wall = time.perf_counter()
        log.info("run complete", extra={"fields": {"ticks": self.plant.tick,
                                                   "wall_s": round(self.t1_wall - (self.t0_wall or 0.0), 3)}})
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
            "hop_us": {s: v.values().tolist() for s, v in self.hop_us.items()},
            "callback_us": _pct(self.cb_us.values()),
            "step_us": {n: _pct(v.values()) for n, v in self.step_us.items()},
        }
        for n in self.nodes:
            c = self.consumers[n.name]
            if isinstance(c, LockstepScheduler):
                rep.setdefault("duplicates", {})[n.name] = c.duplicates
        if self.plant is not None and self.t0_wall is not None:
            t1 = self.t1_wall if self.t1_wall is not None else time.perf_counter()
            wall = t1 - self.t0_wall
            steady = None
            if self.t_warm is not None and self.plant.tick > WARMUP_TICKS and t1 > self.t_warm:
                steady = (self.plant.tick - WARMUP_TICKS) / (t1 - self.t_warm)
            rep["plant"] = {"ticks": self.plant.tick, "wall_s": wall,
                            "ticks_per_s_total": self.plant.tick / wall if wall > 0 else 0.0,
                            "ticks_per_s": steady if steady is not None else (self.plant.tick / wall if wall else 0.0),
                            "warmup_ticks": WARMUP_TICKS}
            if isinstance(self.master, RealtimeMaster):
                rep["realtime"] = self.master.clock.summary()
                rep["overruns"] = self.master.overruns
                rep["wake_late_us"] = _pct(self.master.wake_late_us.values())
        return rep

    def close(self) -> None:
        self.closing = True
        self.probe.close()
        with self.lock:
            for t in self.tokens:
                try:
                    t.undeclare()
                except Exception:  # zenoh may already be closing
                    pass
        if self.cfg.report:
            try:
                with open(self.cfg.report, "w") as f:
                    json.dump(self.report(), f)
            except OSError as e:
                log.error("cannot write report", extra={"fields": {"path": self.cfg.report, "error": str(e)}})
        if self.cfg.record and self.plant is not None:
            save_states(self.cfg.record, self.plant.states)
