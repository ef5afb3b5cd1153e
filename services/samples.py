"""Timing series of a long run in fixed memory.

A host keeps per-message and per-tick timings (hop latency, callback and step time, the
real-time plant's command latency and hold age) for its report and status. As Python lists
they cost 32 bytes a sample and, in real time, grew without bound: the plant appended two
samples per command stream per tick, about 0.5 GB an hour. `Samples` keeps the newest
`capacity` values in a preallocated float64 ring (1.6 MB at the default 200 000).
"""

from __future__ import annotations

import numpy as np

CAPACITY = 200_000  # ~3 minutes of one sample per tick at 1 kHz


class Samples:
    """The newest `capacity` values appended, oldest first on read."""

    __slots__ = ("_buf", "count")

    def __init__(self, capacity: int = CAPACITY) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self._buf = np.empty(int(capacity))
        self.count = 0  # every value ever appended

    def append(self, x: float) -> None:
        self._buf[self.count % self._buf.size] = x
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self._buf.size)

    def values(self) -> np.ndarray:
        """A copy, oldest first."""
        n, cap = self.count, self._buf.size
        if n <= cap:
            return self._buf[:n].copy()
        i = n % cap
        return np.concatenate([self._buf[i:], self._buf[:i]])
