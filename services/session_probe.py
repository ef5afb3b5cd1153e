"""A node's own check that its zenoh session still delivers (the wedged-session watchdog).

zenoh 1.10.2 can deadlock a session's routing (zenoh issue 2581: an rx thread holds the
routing lock while it blocks in a send). The node's loop then stops without dying, and
nobody restarts it. `SessionProbe` puts a counter on a key of this process only
(``<robot>/probe/<node>/<pid>``, session-local both ways, so nothing reaches the wire)
every PERIOD_S and listens for it: a put and its delivery both go through the routing
tables. When no echo arrived for WEDGE_LIMIT_S, the session is wedged: the node logs one
critical line and exits with WEDGED_EXIT, `wmm up`'s supervisor restarts it with back-off,
and meanwhile the plant's staleness watchdog latches the safe stop.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections.abc import Callable

import zenoh

log = logging.getLogger("wmm.probe")

PERIOD_S = 0.5  # a probe put every 0.5 s
WEDGE_LIMIT_S = 5.0  # no echo for this long: wedged (a step takes < 1 ms; a loaded host delays seconds, not 5)
WEDGED_EXIT = 75  # exit status of a node that found its session wedged (EX_TEMPFAIL: restart it)


def exit_wedged(age_s: float, fields: dict) -> None:
    """Log, flush, and leave at once: a wedged session may never close cleanly."""
    log.critical("own zenoh session wedged: exiting for the supervisor to restart this node",
                 extra={"fields": {"no_echo_s": round(age_s, 2), **fields}})
    for h in logging.getLogger().handlers:
        try:
            h.flush()
        except Exception:  # nothing may stop the exit
            pass
    sys.stderr.flush()
    os._exit(WEDGED_EXIT)


class SessionProbe:
    """Probe `session` through `key`.

    Args:
        session: the node's zenoh session.
        key: a key no other process uses.
        before_put: called before each put (the fault suite's simulated wedge blocks in it).
        on_wedged: called once with the echo's age [s] (default: exit_wedged).
        limit_s, period_s: WEDGE_LIMIT_S, PERIOD_S.
    """

    def __init__(self, session: zenoh.Session, key: str, before_put: Callable[[], None] | None = None,
                 on_wedged: Callable[[float, dict], None] = exit_wedged, limit_s: float = WEDGE_LIMIT_S,
                 period_s: float = PERIOD_S) -> None:
        self.limit_s, self.period_s, self.on_wedged = limit_s, period_s, on_wedged
        self.sent = self.echoed = 0
        self.last_echo = time.monotonic()
        self._stop = threading.Event()
        self._sub = session.declare_subscriber(key, self._echo, allowed_origin=zenoh.Locality.SESSION_LOCAL)
        self._pub = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self.before_put = before_put
        self._threads = [threading.Thread(target=self._send, name="probe-send", daemon=True),
                         threading.Thread(target=self._watch, name="probe-watch", daemon=True)]
        for t in self._threads:
            t.start()

    def _echo(self, sample: zenoh.Sample) -> None:
        self.echoed += 1
        self.last_echo = time.monotonic()

    def _send(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                if self.before_put is not None:
                    self.before_put()
                self._pub.put(self.sent.to_bytes(8, "little"))  # blocks for good in a wedged session
                self.sent += 1
            except Exception:  # the session is closing
                return

    def _watch(self) -> None:
        while not self._stop.wait(self.period_s):
            age = time.monotonic() - self.last_echo
            if age > self.limit_s and not self._stop.is_set():
                self.on_wedged(age, {"sent": self.sent, "echoed": self.echoed})
                return

    def close(self) -> None:
        self._stop.set()
        for h in (self._sub, self._pub):
            try:
                h.undeclare()
            except Exception:  # the session may be gone already
                pass
