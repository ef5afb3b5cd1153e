"""When a node steps: lockstep tick matching, and the real-time trigger with the latest
other inputs. Both are transport-free `services.routing.Consumer`s: `offer(stream, msg)`
returns the messages to publish. (The real-time plant's clock is `services.clock`.)
"""

from __future__ import annotations

import logging

from services import keys
from services.messages import Message
from services.nodes.base import Node

log = logging.getLogger("wmm.scheduler")

# Lockstep: a producer is at most a few ticks ahead of its consumer (every node waits on
# the state), so a message further ahead than this is refused, not buffered.
LOCKSTEP_WINDOW = 16
RESEND_DEPTH = 4  # lockstep: the outputs of this many last steps are kept to answer a re-sent trigger
# Lockstep join: re-sent states (RESEND_DEPTH per stall) a joining node takes in without any
# message on its bootstrap input before it concludes that input's producer joins too.
JOIN_PATIENCE = 3 * RESEND_DEPTH
REALTIME_WINDOW = 64  # real time: ticks a command or input may run ahead of the trigger
REANCHOR_RUN = 10  # consecutive far-ahead trigger ticks after which a real-time node follows them again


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

    A message for a tick already consumed on the trigger (first) port is answered (except by
    the clock master) by re-sending the outputs of the step it triggered, if that is one of
    the last RESEND_DEPTH (lockstep recovery after a lost message: the clock master re-sends
    its recent states when the loop stalls, services.clock.LockstepMaster).
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.next_k = 0  # the tick the node steps next
        self.ports = {p.stream: p for p in node.ports}
        self.trigger = node.ports[0].stream if node.ports else None
        self.buf: dict[str, dict[int, Message]] = {p.stream: {} for p in node.ports}
        self.sent: dict[int, list[tuple[str, Message]]] = {}  # step -> its outputs, the last RESEND_DEPTH
        self.duplicates = 0  # a trigger for a tick already answered (answered again: recovery)
        # The clock master does not answer repeats: it re-sends on its own stall timer, and a
        # master that answered a repeated torque with the state again would echo with the arm
        # (state, torque, state, ...) for as long as the loop stalls (seen in the 100 000-
        # payload fuzz case: ~2400 echoes per node).
        self.answer_repeats = not node.clock_master
        self.too_late = 0  # ticks already consumed: dropped
        self.too_early = 0  # ticks beyond LOCKSTEP_WINDOW ahead: dropped
        self.paused = False
        # True from just before the loop checks whether it may step until that step is
        # done: paused and not stepping means no step is under way or can start (status).
        self.stepping = False
        self.joining: int | None = None  # joining a running set near this tick (`join`)
        self._join_triggers = 0  # trigger messages taken in while joining

    @property
    def steps(self) -> int:
        return self.node.steps

    @property
    def origin(self) -> int:
        """The tick the node's inputs start from (Node.origin): 0, or where a whole set joined."""
        return self.node.origin

    def join(self, tick: int) -> None:
        """This node (re)started while the set runs at `tick` (a supervisor's restart): it
        cannot start at tick 0. It steps first at the earliest tick near `tick` for which
        every input is there (the clock master re-sends its last states when the loop
        stalls, and the other nodes answer them again), and goes on from there.

        When the whole controller set restarted, no such tick comes: the nodes wait on each
        other's answers. The node with a `bootstrap` input (the platform) then starts as at
        tick 0, without it, at the tick whose answers the stalled master waits for, and the
        others join on its outputs (`_bootstrap_tick`)."""
        if self.node.steps == 0 and tick > 0:
            self.joining = int(tick)
            self._join_triggers = 0

    def _join_tick(self) -> int | None:
        for k in sorted(m + self.ports[self.trigger].lag for m in self.buf[self.trigger]):
            if all(k - p.lag in self.buf[s] for s, p in self.ports.items()):
                return k
        return None

    def _bootstrap_tick(self, stream: str) -> int | None:
        """Where a node whose `bootstrap` input never came starts: after JOIN_PATIENCE re-sent
        states without one (a live producer answers the first), at the newest state's tick
        less `bootstrap_lead`, with every other input there. None: not (yet)."""
        b = self.node.bootstrap
        if b is None or stream != self.trigger:
            return None
        self._join_triggers += 1
        if self._join_triggers < JOIN_PATIENCE or self.buf[b]:
            return None
        k = max(self.buf[self.trigger]) + self.ports[self.trigger].lag - self.node.bootstrap_lead
        return k if all(k - p.lag in self.buf[s] for s, p in self.ports.items() if s != b) else None

    def offer(self, stream: str, msg: Message, now_ns: int | None = None) -> list[tuple[str, Message]]:
        port = self.ports.get(stream)
        if port is None:
            return []
        if self.joining is not None:
            return self._offer_joining(stream, msg)
        need = self.next_k - port.lag
        if msg.tick < need:
            again = self.sent.get(msg.tick + port.lag) if stream == self.trigger else None
            if again is not None:
                self.duplicates += 1
                return list(again) if self.answer_repeats else []
            self.too_late += 1
            return []
        if msg.tick > need + LOCKSTEP_WINDOW:
            self.too_early += 1
            return []
        self.buf[stream][msg.tick] = msg
        return self._run()

    def _offer_joining(self, stream: str, msg: Message) -> list[tuple[str, Message]]:
        lo, hi = self.joining - 2 * LOCKSTEP_WINDOW, self.joining + LOCKSTEP_WINDOW  # type: ignore[operator]
        if msg.tick < lo:
            self.too_late += 1
            return []
        if msg.tick > hi:
            self.too_early += 1
            return []
        self.buf[stream][msg.tick] = msg
        k = self._join_tick()
        if k is None:
            k = self._bootstrap_tick(stream)
            if k is None:
                return []
            self.node.origin = k  # its inputs before k are None, as a set's before tick 0
            log.warning("no live producer of a lagged input: starting as at tick 0",
                        extra={"fields": {"node": self.node.name, "tick": k, "without": self.node.bootstrap}})
        self.joining, self.next_k = None, k
        for st, p in self.ports.items():  # what came before the join tick is never consumed
            for j in [j for j in self.buf[st] if j < k - p.lag]:
                del self.buf[st][j]
        return self._run()

    def dropped(self) -> dict[str, int]:
        """Counters of refused inputs (status, stall logs)."""
        return {"too_late": self.too_late, "too_early": self.too_early, "duplicates": self.duplicates}

    def set_paused(self, paused: bool) -> list[tuple[str, Message]]:
        """Pause between ticks (inputs keep buffering); resuming steps whatever is ready."""
        self.paused = paused
        return [] if paused else self._run()

    def _run(self) -> list[tuple[str, Message]]:
        out: list[tuple[str, Message]] = []
        while True:
            self.stepping = True  # before the pause check: a pause set from here on is seen
            if self.node.done or self.paused or not self._ready():
                self.stepping = False
                return out
            k, origin = self.next_k, self.node.origin
            inputs: dict[str, Message | None] = {}
            for s, p in self.ports.items():
                tick = k - p.lag
                inputs[s] = None if tick < p.first + origin else self.buf[s].pop(tick)
            try:
                o = self.node.run(k, inputs)
                self.sent[k] = o
                self.sent.pop(k - RESEND_DEPTH, None)
                out += o
                self.next_k += 1
            finally:
                self.stepping = False  # after next_k moved: a status read sees the step done

    def recent(self, stream: str) -> list[Message]:
        """The messages of `stream` among the kept outputs, oldest first (what a stalled
        clock master re-sends)."""
        return [m for k in sorted(self.sent) for s, m in self.sent[k] if s == stream]

    def _ready(self) -> bool:
        k, origin = self.next_k, self.node.origin
        for s, p in self.ports.items():
            tick = k - p.lag
            if tick >= p.first + origin and tick not in self.buf[s]:
                return False
        return True

    def missing(self) -> list[str]:
        """Streams whose message for the next step has not arrived (empty while paused or done)."""
        if self.paused or self.node.done:
            return []
        k, origin = self.next_k, self.node.origin
        return [s for s, p in self.ports.items() if k - p.lag >= p.first + origin and k - p.lag not in self.buf[s]]

    def waiting_for(self) -> list[str]:
        """Streams (with tick) the next step still waits for: for watchdog logs."""
        return [f"{s}@{self.next_k - self.ports[s].lag}" for s in self.missing()]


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
        self.skipped = 0
        self.too_late = 0  # trigger ticks at or before the last one stepped
        self.too_early = 0  # ticks beyond REALTIME_WINDOW ahead of the last step
        self.reanchored = 0  # times the trigger stream resumed far ahead (its producer restarted)
        self.repeats = 0  # a re-sent trigger of the last step, answered again with its outputs
        self.last_out: list[tuple[str, Message]] = []
        self._early = (0, 0)  # (last too-early trigger tick, length of its consecutive run)

    def dropped(self) -> dict[str, int]:
        return {"too_late": self.too_late, "too_early": self.too_early, "skipped": self.skipped,
                "reanchored": self.reanchored, "repeats": self.repeats}

    def _resumed_far_ahead(self, msg: Message) -> bool:
        """A trigger stream that comes back beyond the window (its producer restarted, or this
        node's input was cut for longer than the window) is followed again once REANCHOR_RUN
        consecutive ticks arrived: a live stream, not a single far-future message (the
        fuzz case's kind, which stays refused)."""
        last, run = self._early
        run = run + 1 if msg.tick == last + 1 else 1
        self._early = (msg.tick, run)
        if run < REANCHOR_RUN:
            return False
        self.reanchored += 1
        self.last_k = msg.tick - 1
        for r in self.recent.values():
            r.clear()
        return True

    @property
    def steps(self) -> int:
        return self.node.steps

    def offer(self, stream: str, msg: Message, now_ns: int | None = None) -> list[tuple[str, Message]]:
        if self.last_k > -(10**9) and msg.tick > self.last_k + REALTIME_WINDOW:
            if stream != self.trigger or not self._resumed_far_ahead(msg):
                self.too_early += 1
                return []
        if stream != self.trigger:
            r = self.recent.get(stream)
            if r is not None:
                r[msg.tick] = msg
                if len(r) > self.KEEP:
                    r.pop(min(r))
            return []
        if msg.tick == self.last_k and self.last_out:
            # the plant re-sends state 0 until every command stream answered it: a consumer
            # whose subscription reached this node after the first answer gets it again
            # (else the real-time start stalled at tick 0, ~1 start in 4 on a busy host)
            self.repeats += 1
            return list(self.last_out)
        if msg.tick <= self.last_k:
            self.too_late += 1
            return []
        inputs: dict[str, Message | None] = {self.trigger: msg}
        for s in self.recent:
            inputs[s] = newest_due(self.recent[s], msg.tick - self.lag[s])
        if any(inputs.get(s) is None for s in self.REQUIRED if s in inputs):
            self.skipped += 1  # not stepped: a re-sent state of this tick is answered later
            return []
        self.last_k = msg.tick
        self.last_out = self.node.run(msg.tick, inputs)
        return self.last_out




def consumer_for(node: Node, lockstep: bool) -> LockstepScheduler | RealtimeScheduler:
    """The scheduler of a controller node in the given mode."""
    return LockstepScheduler(node) if lockstep else RealtimeScheduler(node)
