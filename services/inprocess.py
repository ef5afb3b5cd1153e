"""The same nodes wired directly in one process, no zenoh (tests, benchmarks, experiments).

`InProcessBus` delivers every published message to the schedulers of the nodes that
consume its stream, in FIFO order (`services.routing.Router`, the same routing the zenoh
host uses), until no message is pending; with ``wire=True`` each message is encoded and
decoded on the way (the exact bytes a zenoh run would carry). Because `LockstepScheduler`
matches inputs by tick, the step sequence of every node is the one a multi-process run
produces, whatever the arrival order there.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import replace

from services import keys
from services.messages import Message, decode, encode
from services.nodes import DEFAULT_CONFIG, NODE_NAMES, Node, NodeConfig, make_node
from services.routing import Router
from services.scheduler import LockstepScheduler


class InProcessBus:
    """Route messages between local lockstep schedulers.

    Args:
        nodes: the nodes to wire (messages for absent consumers are dropped unless `sink`
            takes them).
        wire: round-trip every message through encode/decode.
        sink: called with (stream, message) for every published message.
    """

    def __init__(self, nodes: Iterable[Node], wire: bool = False,
                 sink: Callable[[str, Message], None] | None = None) -> None:
        self.nodes = list(nodes)
        self.scheds = {n.name: LockstepScheduler(n) for n in self.nodes}
        self.router = Router(self.scheds.values(), self._transport)
        self.wire = wire
        self.sink = sink

    @property
    def routes(self):
        return self.router.routes

    @property
    def queue(self):
        return self.router.queue

    def _transport(self, out: list[tuple[str, Message]]) -> list[tuple[str, Message]]:
        """The wire round trip (if on) and the sink, for every published message. Without a
        sink, a message no node here consumes (a recorded run's sim/truth, every tick) is
        dropped as it is: it crosses no wire, so it is not encoded."""
        if not self.wire and self.sink is None:
            return out
        delivered = []
        routes = self.router.routes
        for stream, m in out:
            if self.wire and (self.sink is not None or stream in routes):
                m = decode(encode(m), keys.stream_type(stream))
            if self.sink is not None:
                self.sink(stream, m)
            delivered.append((stream, m))
        return delivered

    def publish(self, msgs: Iterable[tuple[str, Message]]) -> None:
        self.router.put(list(msgs))

    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Deliver until the queue is empty (or `until()` is true)."""
        self.router.drain(until=until)


def run_lockstep(cfg: NodeConfig = DEFAULT_CONFIG, ticks: int | None = None, wire: bool = False,
                 nodes: list[Node] | None = None, partial_on_interrupt: bool = False) -> dict:
    """Run the four nodes in lockstep in this process.

    Args:
        cfg: node configuration (scenario, schedule, duration).
        ticks: number of plant steps (overrides cfg.duration).
        wire: encode/decode every message.
        nodes: pre-built nodes (tests); default the four real nodes.
        partial_on_interrupt: Ctrl-C (KeyboardInterrupt) ends the run and returns what ran so
            far, with "interrupted": True (interactive commands print the partial result).

    Returns:
        {"states": [PlantState messages, tick 0..N], "truth_states": [PlantTruth messages, tick
        0..N] (the exact state, for scoring; empty for a plant without one), "wall_s": float,
        "ticks": N, "nodes": [...], "interrupted": bool}
    """
    if nodes is None:
        if ticks is not None:
            cfg = replace(cfg, duration=ticks * 1e-3)
        nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    plant = next(n for n in nodes if n.clock_master)
    plant.record = True  # type: ignore[attr-defined]
    if ticks is not None:
        plant.n_ticks = ticks  # type: ignore[attr-defined]
    bus = InProcessBus(nodes, wire=wire)
    t0 = time.perf_counter()
    interrupted = False
    try:
        bus.publish(plant.start())
        bus.run()
    except KeyboardInterrupt:
        if not partial_on_interrupt:
            raise
        interrupted = True
    wall = time.perf_counter() - t0
    return {"states": plant.states, "truth_states": getattr(plant, "truth_states", []), "wall_s": wall,
            "ticks": plant.tick, "nodes": nodes, "interrupted": interrupted}  # type: ignore[attr-defined]
