"""The clock masters: the plant (or a bridge) owns the tick.

- Lockstep (`LockstepMaster`): the plant steps tick k when every command of tick k is in
  (its `LockstepScheduler`); the master publishes state 0 once every expected node is
  live, and re-sends the last state when the loop stalls (nodes answer a re-sent state
  with their last outputs).
- Real time (`RealtimePlantClock` + `RealtimeMaster`): the plant steps on the wall clock
  with the newest command of tick <= k per stream (zero-order hold), counts on-time, late
  and missed commands, and brings the robot to a safe stop when a stream goes stale or
  the arm's torque stays later than the law tolerates.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from services import keys
from services.host_api import ClockLinks, ClockPlant, HostSettings, RunState
from services.messages import Message
from services.nodes.base import DT, Node
from services.safe_stop import LATENCY_LATE_TICKS, LATENCY_TICKS, LATENCY_WINDOW_TICKS, RESUME_TICKS, STALE_TICKS
from services.samples import Samples
from services.scheduler import REALTIME_WINDOW, RESEND_DEPTH, LockstepScheduler, newest_due

log = logging.getLogger("wmm.clock")

RESEND_S = 0.02  # real-time start: state 0 is re-published this often until every command stream answered
# Publish times kept per state, for the late-command latency of each answer: 2 s at 1 kHz,
# far past the stale limit, after which an answer is stale whatever its latency.
PUBLISH_TIMES_KEPT = 2000
STARTUP_TICKS, STARTUP_STALE_TICKS = 1000, 500  # RealtimePlantClock's start-up window and its stale limit
SPIN_NS = 250_000  # the last 0.25 ms before a deadline is spun: sleep() overshoots ~0.1-0.4 ms here


def sleep_until(due_ns: int) -> None:
    """Wake at `due_ns` (monotonic) within a few microseconds: sleep most of the way, then spin.

    time.sleep overshoots by ~0.36 ms at the median on this project's VMs, which alone
    made the real-time plant miss most 1 ms slots (docs/services.md).
    """
    remaining = due_ns - time.monotonic_ns()
    if remaining > SPIN_NS:
        time.sleep((remaining - SPIN_NS) / 1e9)
    while time.monotonic_ns() < due_ns:
        time.sleep(0)  # releases the GIL: command callbacks run during the spin


@dataclass
class StreamStats:
    """Per command stream, at the real-time plant.

    on_time: commands of tick j that arrived before the plant stepped tick j.
    too_early: commands for a tick beyond REALTIME_WINDOW ahead of the plant (refused).
    late: commands that arrived after their tick was stepped (the held value was used).
    missed: ticks whose command never arrived (computed at the end: stepped - on_time - late).
    latency_ns: arrival - publication of the state the command answers.
    hold_age: ticks between the tick stepped and the tick of the command used (ZOH age).
    Of the ticks stepped with the stop released, since the last latch (which empties both
    counts): late_run, consecutive ticks up to now whose age exceeded the stream's latency
    limit, late_run_max its longest; late_in_window, those of the newest latency_window_ticks
    ticks (`late_ring` says which), late_in_window_max its largest; latency_events: the stops
    it latched so.
    """

    on_time: int = 0
    late: int = 0
    latency_ns: Samples = field(default_factory=Samples)  # the newest (fixed memory)
    hold_age: Samples = field(default_factory=Samples)
    stale_events: int = 0
    too_early: int = 0
    late_run: int = 0
    late_run_max: int = 0
    late_ring: bytearray = field(default_factory=bytearray)  # 1: late, per tick of the window
    late_at: int = 0  # the ring's slot of the next tick
    late_in_window: int = 0
    late_in_window_max: int = 0
    latency_events: int = 0


class RealtimePlantClock:
    """Real-time plant: at each wall-clock tick, step with the latest commands (ZOH).

    At tick k the plant uses, per stream, the newest command whose tick is <= k, exactly the
    command lockstep would use when it is on time (a pipelined command labelled k + 1 waits
    for tick k + 1). So a real-time run without late commands steps like the lockstep run.

    Args:
        node: the plant node.
        answers: stream -> how many ticks before its own tick the answered state is
            (the pipelined wheel velocity of tick j answers state j - 1).
        stale_ticks: a command stream older than this latches the plant's safe stop (wheels
            to zero, arm held by vdc_core.hold; `PlantNode.latch_estop`), released only by
            an explicit reset (run control "reset").
        resume_ticks: after the reset, the applied commands blend linearly from the hold
            command to the fresh ones over this many ticks (docs/design.md §4: no jump on resume).
        startup_ticks, startup_stale_ticks: during the first `startup_ticks` ticks the limit
            is `startup_stale_ticks`: a node's first real steps (caches, page faults, a
            busy host) can take tens of milliseconds, which must not latch a stop that only
            an operator can release. Measured: a 51-tick gap at tick 70 on a loaded 2-CPU
            host, none after.
        latency_ticks: stream -> its latency limit (default: the arm torque's, LATENCY_TICKS).
            A stream whose age exceeded its limit on `latency_late_ticks` of the newest
            `latency_window_ticks` ticks latches the stop as a stale one does: a steady
            latency below the stale limit that the law does not tolerate. From the clock's
            start: exempt, the start-up window let 20 ticks of latency swing the arm 0.79 rad
            before the stop.
    """

    def __init__(self, node: Node, answers: dict[str, int], stale_ticks: int = STALE_TICKS,
                 startup_ticks: int = STARTUP_TICKS, startup_stale_ticks: int = STARTUP_STALE_TICKS,
                 resume_ticks: int = RESUME_TICKS, latency_ticks: dict[str, int] | None = None,
                 latency_window_ticks: int = LATENCY_WINDOW_TICKS,
                 latency_late_ticks: int = LATENCY_LATE_TICKS) -> None:
        self.node = node  # the Consumer protocol: commands are offered to the clock, not the node
        self.stepping = False  # a step is under way or about to start (RealtimeMaster; status "paused")
        node.resume_ticks = max(1, int(resume_ticks))  # type: ignore[attr-defined]
        self.answers = answers
        self.stale_ticks = stale_ticks
        self.startup_ticks, self.startup_stale_ticks = startup_ticks, startup_stale_ticks
        lat = {keys.ARM_TORQUE: LATENCY_TICKS} if latency_ticks is None else latency_ticks
        self.latency_ticks = {s: n for s, n in lat.items() if s in answers}
        if not 0 < latency_late_ticks <= latency_window_ticks:
            raise ValueError(f"the latency stop needs 0 < late ticks <= window ticks, got {latency_late_ticks} "
                             f"of {latency_window_ticks}")
        self.latency_window_ticks, self.latency_late_ticks = latency_window_ticks, latency_late_ticks
        self.latest: dict[str, Message | None] = {s: None for s in answers}
        self.pending: dict[str, dict[int, Message]] = {s: {} for s in answers}
        self.stats = {s: StreamStats() for s in answers}
        for s in self.latency_ticks:
            self.stats[s].late_ring = bytearray(latency_window_ticks)
        self.pub_ns: dict[int, int] = {}  # tick -> wall ns the state was published
        self.stepped = -1  # highest tick stepped
        self.stale: dict[str, bool] = {s: False for s in answers}
        self.first_tick = {p.stream: p.first for p in node.ports}
        self._was_latched = False  # the stop was latched at the last step (a latch empties the latency count)
        self.lock = threading.Lock()  # commands arrive on zenoh threads; never held during a step

    def on_command(self, stream: str, msg: Message, now_ns: int) -> None:
        with self.lock:
            self._on_command(stream, msg, now_ns)

    def offer(self, stream: str, msg: Message, now_ns: int | None = None) -> list[tuple[str, Message]]:
        """The Consumer protocol: a command is held until the clock steps its tick."""
        self.on_command(stream, msg, time.time_ns() if now_ns is None else now_ns)
        return []

    def _on_command(self, stream: str, msg: Message, now_ns: int) -> None:
        st = self.stats.get(stream)
        if st is None:
            return
        if msg.tick > self.stepped + REALTIME_WINDOW:
            st.too_early += 1
            return
        if msg.tick <= self.stepped:
            st.late += 1
        else:
            st.on_time += 1
        pub = self.pub_ns.get(msg.tick - self.answers[stream])
        if pub is not None:
            st.latency_ns.append(now_ns - pub)
        if msg.tick <= self.stepped:  # its tick is past: it can only replace an older hold
            old = self.latest[stream]
            if old is None or msg.tick > old.tick:
                self.latest[stream] = msg
        else:  # for a tick still to come (pipelined streams): held back until that tick
            self.pending[stream][msg.tick] = msg

    def _take(self, k: int) -> dict[str, Message | None]:
        """For each stream, the newest command with tick <= k (never one meant for a later tick)."""
        for s, pend in self.pending.items():
            m = newest_due(pend, k)
            if m is not None:
                del pend[m.tick]
                old = self.latest[s]
                if old is None or m.tick > old.tick:
                    self.latest[s] = m
        return dict(self.latest)

    def published(self, tick: int, now_ns: int) -> None:
        self.pub_ns[tick] = now_ns
        self.pub_ns.pop(tick - PUBLISH_TIMES_KEPT, None)

    def step(self) -> list[tuple[str, Message]]:
        """Step tick k = current plant tick with the held commands; return the new state."""
        with self.lock:
            k = self.node.tick
            self.stepped = k
            held = self._take(k)
        inputs: dict[str, Message | None] = {}
        stale_any = False
        late: list[str] = []  # streams held past their latency limit on latency_late_ticks of the window
        limit = self.startup_stale_ticks if k < self.startup_ticks else self.stale_ticks
        latched = self.node.estop_latched  # type: ignore[attr-defined]
        if latched and not self._was_latched:
            self._empty_latency_counts()
        self._was_latched = latched
        for s, st in self.stats.items():
            m = held[s]
            if m is None:
                if k >= self.first_tick.get(s, 0) + limit:
                    stale_any = True
                inputs[s] = None
                continue
            age = k - m.tick
            st.hold_age.append(age)
            lat = self.latency_ticks.get(s)
            if lat is not None and not latched:  # held, the commands are not applied
                over = age > lat
                st.late_run = st.late_run + 1 if over else 0
                st.late_run_max = max(st.late_run_max, st.late_run)
                ring, i = st.late_ring, st.late_at
                st.late_in_window += over - ring[i]
                ring[i] = over
                st.late_at = i + 1 if i + 1 < len(ring) else 0
                if st.late_in_window > st.late_in_window_max:
                    st.late_in_window_max = st.late_in_window
                if st.late_in_window >= self.latency_late_ticks:
                    late.append(s)
            if age > limit:
                if not self.stale[s]:
                    st.stale_events += 1
                    log.warning("stale command stream, safe stop", extra={"fields": {"stream": s, "age_ticks": age}})
                self.stale[s] = True
                stale_any = True
            elif self.stale[s]:  # the safe stop stays latched until an explicit reset
                log.info("command stream fresh again; the safe stop holds until reset",
                         extra={"fields": {"stream": s}})
                self.stale[s] = False
            inputs[s] = m
        if (stale_any or late) and not self.node.estop_latched:  # type: ignore[attr-defined]
            if stale_any:
                stale = [s for s in self.stats if self.stale[s] or held[s] is None]
                reason = f"stale command stream: {', '.join(stale)}"
            else:  # like staleness, also at a reset's tick while the stream is still late
                for s in late:
                    self.stats[s].latency_events += 1
                    log.warning("late command stream, safe stop",
                                extra={"fields": {"stream": s, "age_ticks": k - held[s].tick,  # type: ignore[union-attr]
                                                  "limit_ticks": self.latency_ticks[s],
                                                  "late_in_window": self.stats[s].late_in_window,
                                                  "window_ticks": self.latency_window_ticks,
                                                  "run_ticks": self.stats[s].late_run}})
                reason = (f"late command stream: {', '.join(late)} (more than "
                          f"{', '.join(str(self.latency_ticks[s]) for s in late)} ticks late on "
                          f"{self.latency_late_ticks} of {self.latency_window_ticks} ticks)")
            self.node.latch_estop(True, reason)  # type: ignore[attr-defined]
        return self.node.run(k, inputs)  # a latched plant holds (services.nodes.plant)

    def _empty_latency_counts(self) -> None:
        """A latch, of any cause, starts the latency count anew: held, the robot does not apply
        the commands, and after the reset their lateness counts again from zero, as from the
        clock's start (a killed node's outage would otherwise re-latch the reset)."""
        for s in self.latency_ticks:
            st = self.stats[s]
            st.late_ring[:] = bytes(len(st.late_ring))
            st.late_at = st.late_in_window = st.late_run = 0

    def dropped(self) -> dict[str, int]:
        """Counters of refused or late commands (status): also the longest run of ticks a
        stream with a latency limit was held past it, and the stops that latched."""
        lat = [self.stats[s] for s in self.latency_ticks]
        return {"too_early": sum(st.too_early for st in self.stats.values()),
                "late": sum(st.late for st in self.stats.values()),
                "late_run_max": max((st.late_run_max for st in lat), default=0),
                "late_in_window_max": max((st.late_in_window_max for st in lat), default=0),
                "latency_stops": sum(st.latency_events for st in lat)}

    def summary(self) -> dict:
        ticks = max(self.stepped + 1, 0)
        out = {}
        for s, st in self.stats.items():
            lat = st.latency_ns.values() / 1e3
            expected = max(ticks - self.first_tick.get(s, 0), 0)
            missed = max(expected - st.on_time - st.late, 0)
            ages = st.hold_age.values() if len(st.hold_age) else np.zeros(1)
            out[s] = {
                "ticks": expected,
                "on_time": st.on_time,
                "late": st.late,
                "missed": missed,
                "late_fraction": st.late / expected if expected else 0.0,
                "deadline_miss_fraction": (st.late + missed) / expected if expected else 0.0,
                "latency_us": {
                    "p50": float(np.percentile(lat, 50)) if lat.size else None,
                    "p99": float(np.percentile(lat, 99)) if lat.size else None,
                    "max": float(lat.max()) if lat.size else None,
                },
                "hold_age_ticks": {"mean": float(ages.mean()), "p99": float(np.percentile(ages, 99)),
                                   "max": int(ages.max())},
                "stale_events": st.stale_events,
                **({"latency_limit_ticks": self.latency_ticks[s], "late_run_max_ticks": st.late_run_max,
                    "late_in_window_max_ticks": st.late_in_window_max,
                    "latency_events": st.latency_events} if s in self.latency_ticks else {}),
                "too_early": st.too_early,
            }
        return out


def states_to_resend(sched: LockstepScheduler, start: list[tuple[str, Message]]) -> list[Message]:
    """What a stalled lockstep master re-sends: the states of the plant's last kept steps
    (services.scheduler.RESEND_DEPTH) and, within the first RESEND_DEPTH steps, the initial
    state (`start`: the plant's start() outputs). The initial state matters most: a consumer
    whose subscription had not reached its producer yet loses the answer to state 0."""
    first = [m for s, m in start if s == keys.STATE] if sched.next_k < RESEND_DEPTH else []
    return first + sched.recent(keys.STATE)


class LockstepMaster:
    """Drives a lockstep run from the plant's process: start, stall recovery, end of run.

    Args:
        plant: the clock master node; sched: its scheduler.
        run: the host's run state (reads the pause and resume flags, counts re-sent states).
        links: the host's step lock, stop event, emit / publish, rate sampler, end of run.
        cfg: the host's settings (`stale_s`: the stall limit).
    """

    def __init__(self, plant: ClockPlant, sched: LockstepScheduler, run: RunState, links: ClockLinks,
                 cfg: HostSettings) -> None:
        self.plant, self.sched, self.run_state, self.links, self.cfg = plant, sched, run, links, cfg

    def run(self) -> int:
        plant, run, links = self.plant, self.run_state, self.links
        lock, stop = links.lock, links.stop
        with lock:
            start = plant.start()
            links.emit(start)
        last_tick, last_change = -1, time.monotonic()
        while not stop.is_set():
            stop.wait(0.05)
            now = time.monotonic()
            if plant.done:
                links.end_run()
                return 0
            if run.resume_pending:
                run.resume_pending = False
                with lock:
                    links.emit(self.sched.set_paused(False))
            if plant.tick != last_tick or run.paused:
                last_tick, last_change = plant.tick, now
            elif now - last_change > self.cfg.stale_s:
                with lock:
                    # the recent states, not only the newest: with a pipelined schedule the
                    # plant is a tick ahead, and the lost message may answer the state before
                    again = states_to_resend(self.sched, start)
                    log.warning("lockstep stalled, re-sending states",
                                extra={"fields": {"tick": plant.tick, "waiting_for": self.sched.waiting_for(),
                                                  "resent": [m.tick for m in again]}})
                    links.publish([(keys.STATE, m) for m in again])
                    run.resent_states += len(again)
                last_change = now
        return 0


class RealtimeMaster:
    """Steps the plant on the wall clock (1 ms slots); never runs faster to catch up.

    Args:
        plant: the clock master node; clock: its `RealtimePlantClock`.
        run: the host's run state (reads the pause flag).
        links: the host's step lock, stop event, emit, rate sampler, end of run.
        cfg: the host's settings (`pace`: the slot is DT / pace; `max_samples`).
    """

    def __init__(self, plant: ClockPlant, clock: RealtimePlantClock, run: RunState, links: ClockLinks,
                 cfg: HostSettings) -> None:
        self.plant, self.clock, self.run_state, self.links, self.cfg = plant, clock, run, links, cfg
        self.overruns = 0
        self.wake_late_us = Samples(cfg.max_samples)

    def run(self) -> int:
        clock, plant, run, links = self.clock, self.plant, self.run_state, self.links
        lock, stop, emit = links.lock, links.stop, links.emit
        dt_ns = int(DT * 1e9 / (self.cfg.pace or 1.0))  # a slot per tick (HostConfig.pace)
        with lock:
            emit(plant.start())
        if not self._await_first_answers():
            return 0
        t0 = time.monotonic_ns()
        k = 0
        while not stop.is_set() and not plant.done:
            if run.paused:  # sim time frozen; the slots restart from now on resume
                stop.wait(0.001)
                t0 = time.monotonic_ns() - k * dt_ns
                continue
            k += 1
            due = t0 + k * dt_ns
            now = time.monotonic_ns()
            if due > now:
                sleep_until(due)
            else:
                # The plant itself missed its slot: count it and re-anchor the clock (never
                # run faster than real time to catch up); yield so command callbacks get the lock.
                self.overruns += 1
                if now - due > dt_ns:
                    t0 = now - k * dt_ns
                    due = now
                time.sleep(0)
            woke = time.monotonic_ns()
            self.wake_late_us.append((woke - due) / 1e3)
            with lock:
                clock.stepping = True  # before the pause check, as LockstepScheduler._run
                try:
                    if run.paused:  # paused while this slot was waited for: it is not stepped
                        k -= 1
                        continue
                    emit(clock.step())
                finally:
                    clock.stepping = False
        if plant.done:
            links.end_run()
        return 0

    def _await_first_answers(self) -> bool:
        """Start the wall clock once every command stream answered state 0, the pipelined
        ones too (their first command, of tick 1, answers state 0). Until then the state is
        re-published every RESEND_S (a controller that saw state 0 before its other inputs
        answers the re-sent one), and what is missing is logged every 2 s.

        Waiting for the tick-0 streams alone let the clock run while the wheel velocity's
        chain (platform, then admittance) was still on its first step: on a busy two-core
        host that took over 500 ms, and the start-up stale limit latched the stop at tick
        501 (the fault suite's "at start-up" retries)."""
        clock, plant, links = self.clock, self.plant, self.links
        first = [s for s in clock.latest if clock.first_tick.get(s, 0) - clock.answers[s] <= 0]
        t_start = last_send = last_log = time.monotonic()
        while not links.stop.is_set():
            with clock.lock:
                missing = [s for s in first if clock.latest[s] is None and not clock.pending[s]]
            if not missing:
                return True
            now = time.monotonic()
            if now - last_send >= RESEND_S and plant.last_state is not None:
                last_send = now
                with links.lock:  # to remote and local consumers alike
                    links.emit([(keys.STATE, plant.last_state)])
            if now - last_log >= 2.0:
                last_log = now
                log.info("real time: waiting for the first commands", extra={"fields": {
                    "missing": missing, "waited_s": round(now - t_start, 1)}})
            links.stop.wait(0.001)
        return False
