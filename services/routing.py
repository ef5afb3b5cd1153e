"""FIFO routing of messages between the consumers hosted in one process.

Both the in-process bus (`services.inprocess`) and the zenoh host (`services.host`) move
messages with this one `Router`, so the step sequence of every node is the same whatever
carries the messages between processes (the lockstep bit-equality claim rests on it).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from typing import Protocol

from services.messages import Message
from services.nodes.base import Node

Outputs = list[tuple[str, Message]]


class Consumer(Protocol):
    """Decides when its node runs: `offer` one input, get back what the node produced."""

    node: Node

    def offer(self, stream: str, msg: Message, now_ns: int | None = None) -> Outputs:
        """Take one message of `stream`; return the outputs of every step it triggered."""
        ...


class Router:
    """Deliver messages to the local consumers of their stream, in FIFO order.

    Args:
        consumers: every consumer hosted here; each receives the streams of its node's ports.
        transport: called with each step's outputs before they are delivered locally; it
            returns the messages to deliver (the zenoh host puts them on the wire and
            returns them unchanged; the in-process bus returns their decoded round trip).
    """

    def __init__(self, consumers: Iterable[Consumer], transport: Callable[[Outputs], Outputs] | None = None) -> None:
        self.consumers = list(consumers)
        self.routes: dict[str, list[Consumer]] = {}
        for c in self.consumers:
            for p in c.node.ports:
                self.routes.setdefault(p.stream, []).append(c)
        self.transport = transport
        self.queue: deque[tuple[str, Message]] = deque()

    def streams_consumed(self) -> set[str]:
        return set(self.routes)

    def put(self, out: Outputs) -> None:
        """Send `out` through the transport and queue it for the local consumers."""
        self.queue.extend(self.transport(out) if self.transport is not None else out)

    def deliver(self, stream: str, msg: Message, now_ns: int | None = None) -> None:
        """Hand `msg` to its consumers and everything they produce to theirs, until quiet."""
        self.queue.append((stream, msg))
        self.drain(now_ns)

    def drain(self, now_ns: int | None = None, until: Callable[[], bool] | None = None) -> None:
        """Deliver queued messages until none is left (or `until()` is true)."""
        q = self.queue
        while q and not (until is not None and until()):
            s, m = q.popleft()
            for c in self.routes.get(s, ()):
                out = c.offer(s, m, now_ns)
                if out:
                    self.put(out)
            now_ns = None  # only the message that arrived carries an arrival time
