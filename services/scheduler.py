"""When a node steps: lockstep tick matching, real-time trigger + latest values, and the
real-time plant clock with zero-order hold, late/missed accounting and a watchdog.

All three are transport-free: `offer(stream, msg)` returns the messages to publish.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from services import keys
from services.messages import Message
from services.nodes import DT, Node, PlantNode

log = logging.getLogger("wmm.scheduler")

MAX_BUFFERED = 4096  # per stream; a producer further ahead than this is a bug


def newest_due(msgs: dict[int, Message], k: int) -> Message | None:
    """The newest message of tick <= k in `msgs` (tick -> message), dropping the older
    due ones; messages for later ticks stay. None when nothing is due yet."""
    due = [j for j in msgs if j <= k]
    if not due:
        return None
    j = max(due)
    for i in due:
        if i != j:
            del msgs[i]
    return msgs[j]


class LockstepScheduler:
    """Steps `node` at tick k exactly once, when the message of tick k - lag of every port is
    present (ports before their first tick get None). Arrival order never matters, so
    any transport and any grouping of nodes into processes gives the same step sequence.

    A message for a tick already consumed on the trigger (first) port is answered by
    re-sending the outputs of the last step (lockstep recovery after a lost message).
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.next_k = 0
        self.ports = {p.stream: p for p in node.ports}
        self.trigger = node.ports[0].stream if node.ports else None
        self.buf: dict[str, dict[int, Message]] = {p.stream: {} for p in node.ports}
        self.last_out: list[tuple[str, Message]] = []
        self.steps = 0
        self.duplicates = 0
        self.overflow = 0
        self.paused = False

    def offer(self, stream: str, msg: Message) -> list[tuple[str, Message]]:
        port = self.ports.get(stream)
        if port is None:
            return []
        need = self.next_k - port.lag
        if msg.tick < need:
            self.duplicates += 1
            if stream == self.trigger and msg.tick == need - 1:
                return list(self.last_out)
            return []
        b = self.buf[stream]
        if len(b) >= MAX_BUFFERED:
            self.overflow += 1
            return []
        b[msg.tick] = msg
        return self._run()

    def set_paused(self, paused: bool) -> list[tuple[str, Message]]:
        """Pause between ticks (inputs keep buffering); resuming steps whatever is ready."""
        self.paused = paused
        return [] if paused else self._run()

    def _run(self) -> list[tuple[str, Message]]:
        out: list[tuple[str, Message]] = []
        while not self.node.done and not self.paused and self._ready():
            k = self.next_k
            inputs: dict[str, Message | None] = {}
            for s, p in self.ports.items():
                tick = k - p.lag
                inputs[s] = None if tick < p.first else self.buf[s].pop(tick)
            o = self.node.step(k, inputs)
            self.last_out = o
            out += o
            self.next_k += 1
            self.steps += 1
        return out

    def _ready(self) -> bool:
        k = self.next_k
        for s, p in self.ports.items():
            tick = k - p.lag
            if tick >= p.first and tick not in self.buf[s]:
                return False
        return True

    def waiting_for(self) -> list[str]:
        """Streams (with tick) the next step still waits for: for watchdog logs."""
        k = self.next_k
        return [f"{s}@{k - p.lag}" for s, p in self.ports.items()
                if k - p.lag >= p.first and k - p.lag not in self.buf[s]]


class RealtimeScheduler:
    """Steps on every new message of the trigger (first) port with, for each other port,
    the newest message of tick <= k - lag (the one lockstep would use; an older one is held
    when that has not arrived: zero-order hold). A port with nothing yet gets None; the arm
    cannot run without a velocity element and skips such ticks."""

    REQUIRED = {keys.VELOCITY}
    KEEP = 8  # messages kept per port (newer than the trigger, pipelined)

    def __init__(self, node: Node) -> None:
        self.node = node
        self.trigger = node.ports[0].stream
        self.lag = {p.stream: p.lag for p in node.ports[1:]}
        self.recent: dict[str, dict[int, Message]] = {p.stream: {} for p in node.ports[1:]}
        self.last_k = -(10**9)
        self.steps = 0
        self.skipped = 0

    def offer(self, stream: str, msg: Message) -> list[tuple[str, Message]]:
        if stream != self.trigger:
            r = self.recent.get(stream)
            if r is not None:
                r[msg.tick] = msg
                if len(r) > self.KEEP:
                    r.pop(min(r))
            return []
        if msg.tick <= self.last_k:
            return []
        self.last_k = msg.tick
        inputs: dict[str, Message | None] = {self.trigger: msg}
        for s in self.recent:
            inputs[s] = newest_due(self.recent[s], msg.tick - self.lag[s])
        if any(inputs.get(s) is None for s in self.REQUIRED if s in inputs):
            self.skipped += 1
            return []
        self.steps += 1
        return self.node.step(msg.tick, inputs)


@dataclass
class StreamStats:
    """Per command stream, at the real-time plant.

    on_time: commands of tick j that arrived before the plant stepped tick j.
    late: commands that arrived after their tick was stepped (the held value was used).
    missed: ticks whose command never arrived (computed at the end: stepped - on_time - late).
    latency_ns: arrival - publication of the state the command answers.
    hold_age: ticks between the tick stepped and the tick of the command used (ZOH age).
    """

    on_time: int = 0
    late: int = 0
    latency_ns: list[int] = field(default_factory=list)
    hold_age: list[int] = field(default_factory=list)
    stale_events: int = 0


class RealtimePlantClock:
    """Real-time plant: at each wall-clock tick, step with the latest commands (ZOH).

    At tick k the plant uses, per stream, the newest command whose tick is <= k, exactly the
    command lockstep would use when it is on time (a pipelined command labelled k + 1 waits
    for tick k + 1). So a real-time run without late commands steps like the lockstep run.

    Args:
        node: the plant node.
        answers: stream -> how many ticks before its own tick the answered state is
            (the pipelined wheel velocity of tick j answers state j - 1).
        stale_ticks: a command stream older than this brings the plant to a safe stop
            (wheels to zero, arm held by plant_sim.control.HoldController); fresh
            commands resume it.
        resume_ticks: after a safe stop, the applied commands blend linearly from the hold
            command to the fresh ones over this many ticks (DESIGN 7: no jump on resume).
    """

    def __init__(self, node: PlantNode, answers: dict[str, int], stale_ticks: int = 50,
                 resume_ticks: int = 50) -> None:
        self.node = node
        self.resume_ticks = max(1, int(resume_ticks))
        self._ramp = 0  # ticks since fresh commands resumed after a safe stop
        self.answers = answers
        self.stale_ticks = stale_ticks
        self.latest: dict[str, Message | None] = {s: None for s in answers}
        self.pending: dict[str, dict[int, Message]] = {s: {} for s in answers}
        self.stats = {s: StreamStats() for s in answers}
        self.pub_ns: dict[int, int] = {}  # tick -> wall ns the state was published
        self.stepped = -1  # highest tick stepped
        self.stale: dict[str, bool] = {s: False for s in answers}
        self.holding = False  # in a safe stop, or ramping out of one
        self._hold = None  # plant_sim.control.HoldController of the current safe stop
        self.first_tick = {s: p.first for s, p in ((p.stream, p) for p in node.ports)}
        import threading

        self.lock = threading.Lock()  # commands arrive on zenoh threads; never held during a step

    def on_command(self, stream: str, msg: Message, now_ns: int) -> None:
        with self.lock:
            self._on_command(stream, msg, now_ns)

    def _on_command(self, stream: str, msg: Message, now_ns: int) -> None:
        st = self.stats.get(stream)
        if st is None:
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
            if len(self.pending[stream]) > 64:  # a producer far ahead of the plant: keep the newest
                self.pending[stream].pop(min(self.pending[stream]))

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
        self.pub_ns.pop(tick - 2000, None)

    def step(self) -> list[tuple[str, Message]]:
        """Step tick k = current plant tick with the held commands; return the new state."""
        with self.lock:
            k = self.node.tick
            self.stepped = k
            held = self._take(k)
        inputs: dict[str, Message | None] = {}
        stale_any = False
        for s, st in self.stats.items():
            m = held[s]
            if m is None:
                if k >= self.first_tick.get(s, 0) + self.stale_ticks:
                    stale_any = True
                inputs[s] = None
                continue
            age = k - m.tick
            st.hold_age.append(age)
            if age > self.stale_ticks:
                if not self.stale[s]:
                    st.stale_events += 1
                    log.warning("stale command stream, safe stop", extra={"fields": {"stream": s, "age_ticks": age}})
                self.stale[s] = True
                stale_any = True
            elif self.stale[s]:
                log.info("command stream fresh again, resuming", extra={"fields": {"stream": s}})
                self.stale[s] = False
            inputs[s] = m
        if stale_any:
            self._ramp = 0
            return self._safe_step()
        if self.holding:
            return self._resume_step(k, inputs)
        return self.node.step(k, inputs)

    def _hold_torque(self) -> np.ndarray:
        """Arm hold command at the last state (HoldController), started on the first safe tick."""
        state = self.node.last_state
        if self._hold is None and state is not None:
            try:
                from plant_sim.control import HoldController

                self._hold = HoldController(phi0=np.array(state.phi), tau0=np.array(state.tau_t))
            except ImportError:  # no plant_sim: hold with zero torque
                pass
        if self._hold is not None and state is not None:
            return self._hold.tau0 + self._hold.kp * (self._hold.phi0 - state.phi) - self._hold.kd * state.dphi
        return np.zeros(7)

    def _safe_step(self) -> list[tuple[str, Message]]:
        from services.messages import ArmTorque, WheelVelocity

        self.holding = True
        tau = self._hold_torque()
        k = self.node.tick
        return self.node.step(k, {keys.ARM_TORQUE: ArmTorque.make(k, k * DT, "safe", tau=tau),
                                  keys.WHEEL_VELOCITY: WheelVelocity.make(k, k * DT, "safe", omega=np.zeros(4))})

    def _resume_step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        """Fresh commands after a safe stop: blend from the hold command over resume_ticks."""
        from services.messages import ArmTorque, WheelVelocity

        self._ramp += 1
        a = min(1.0, self._ramp / self.resume_ticks)
        tau_hold = self._hold_torque()
        tau_cmd = inputs[keys.ARM_TORQUE].tau if inputs.get(keys.ARM_TORQUE) is not None else tau_hold
        w_cmd = inputs[keys.WHEEL_VELOCITY].omega if inputs.get(keys.WHEEL_VELOCITY) is not None else np.zeros(4)
        if a >= 1.0:
            self.holding, self._hold, self._ramp = False, None, 0
            log.info("resume ramp complete", extra={"fields": {"ticks": self.resume_ticks}})
        blended = {keys.ARM_TORQUE: ArmTorque.make(k, k * DT, "resume", tau=tau_hold + a * (tau_cmd - tau_hold)),
                   keys.WHEEL_VELOCITY: WheelVelocity.make(k, k * DT, "resume", omega=a * np.asarray(w_cmd))}
        return self.node.step(k, blended)

    def summary(self) -> dict:
        ticks = max(self.stepped + 1, 0)
        out = {}
        for s, st in self.stats.items():
            lat = np.array(st.latency_ns, dtype=float) / 1e3
            expected = max(ticks - self.first_tick.get(s, 0), 0)
            missed = max(expected - st.on_time - st.late, 0)
            ages = np.array(st.hold_age or [0])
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
                "hold_age_ticks": {"mean": float(ages.mean()), "max": int(ages.max())},
                "stale_events": st.stale_events,
            }
        return out
