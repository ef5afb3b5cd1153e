"""The bridge check's stall detector: a real-time probe whose states arrived far apart (or
with one missing) is repeated rather than judged (`StandIn.max_gap_ms`)."""

from __future__ import annotations

import math
import threading
from types import SimpleNamespace

from services.bridge_check import STALL_MS, StandIn


def _standin(arrivals):
    return SimpleNamespace(cond=threading.Condition(), arrivals=arrivals)


def test_max_gap_is_the_longest_interval_and_a_missing_state_counts_as_a_stall():
    ms = 1_000_000
    steady = [(t, t * ms) for t in range(10)] + [(5, 50 * ms)]  # a re-sent state keeps its first arrival
    assert StandIn.max_gap_ms(_standin(steady), 2, 7) == 1.0 < STALL_MS
    stalled = [(t, t * ms + (402 * ms if t >= 5 else 0)) for t in range(10)]
    assert StandIn.max_gap_ms(_standin(stalled), 2, 7) == 403.0
    assert StandIn.max_gap_ms(_standin([(t, t * ms) for t in range(10) if t != 4]), 2, 7) == math.inf
