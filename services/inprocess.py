"""The same nodes wired directly in one process, no zenoh (tests, benchmarks, experiments).

`InProcessBus` delivers every published message to the schedulers of the nodes that
consume its stream, in FIFO order, until no message is pending; with ``wire=True`` each
message is encoded and decoded on the way (the exact bytes a zenoh run would carry).
Because `LockstepScheduler` matches inputs by tick, the step sequence of every node is
the one a multi-process run produces, whatever the arrival order there.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable

from services import keys
from services.messages import Message, decode, encode
from services.nodes import DEFAULT_CONFIG, Node, NodeConfig, PlantNode, make_node
from services.scheduler import LockstepScheduler


class InProcessBus:
    """Route messages between local lockstep schedulers.

    Args:
        nodes: the nodes to wire (any subset; messages for absent consumers are dropped
            unless `sink` takes them).
        wire: round-trip every message through encode/decode.
        sink: called with (stream, message) for every published message.
    """

    def __init__(self, nodes: Iterable[Node], wire: bool = False,
                 sink: Callable[[str, Message], None] | None = None) -> None:
        self.nodes = list(nodes)
        self.scheds = {n.name: LockstepScheduler(n) for n in self.nodes}
        self.routes: dict[str, list[LockstepScheduler]] = {}
        for n in self.nodes:
            for p in n.ports:
                self.routes.setdefault(p.stream, []).append(self.scheds[n.name])
        self.wire = wire
        self.sink = sink
        self.queue: deque[tuple[str, Message]] = deque()
        self.delivered = 0

    def publish(self, msgs: Iterable[tuple[str, Message]]) -> None:
        for stream, m in msgs:
            if self.wire:
                m = decode(encode(m), keys.stream_type(stream))
            if self.sink is not None:
                self.sink(stream, m)
            self.queue.append((stream, m))

    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Deliver until the queue is empty (or `until()` is true)."""
        q = self.queue
        while q and not (until is not None and until()):
            stream, m = q.popleft()
            for sched in self.routes.get(stream, ()):
                out = sched.offer(stream, m)
                if out:
                    self.publish(out)
                self.delivered += 1


def run_lockstep(cfg: NodeConfig = DEFAULT_CONFIG, ticks: int | None = None, wire: bool = False,
                 nodes: list[Node] | None = None) -> dict:
    """Run the four nodes in lockstep in this process.

    Args:
        cfg: node configuration (scenario, pipelining, duration).
        ticks: number of plant steps (overrides cfg.duration).
        wire: encode/decode every message.
        nodes: pre-built nodes (tests); default the four real nodes.

    Returns:
        {"states": [PlantState messages, tick 0..N], "wall_s": float, "ticks": N}
    """
    if nodes is None:
        if ticks is not None:
            from dataclasses import replace

            cfg = replace(cfg, duration=ticks * 1e-3)
        nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in ("platform", "arm", "admittance")]
    plant = next(n for n in nodes if isinstance(n, PlantNode))
    plant.record = True
    if ticks is not None:
        plant.n_ticks = ticks
    bus = InProcessBus(nodes, wire=wire)
    t0 = time.perf_counter()
    bus.publish(plant.start())
    bus.run()
    wall = time.perf_counter() - t0
    return {"states": plant.states, "wall_s": wall, "ticks": plant.tick, "nodes": nodes}
