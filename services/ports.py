"""Free loopback ports for a set of processes (tests, benches, the fault suite)."""

from __future__ import annotations

import os
import socket
import time

import numpy as np


def free_port_base(n: int, lo: int = 20000, hi: int = 60000) -> int:
    """A base port with n consecutive free loopback TCP ports."""
    rng = np.random.default_rng(os.getpid() ^ time.time_ns())
    for _ in range(200):
        base = int(rng.integers(lo, hi - n))
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.bind(("127.0.0.1", base + i))
                socks.append(s)
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range found")
