"""Free loopback ports for a set of processes (tests, benches, the fault suite)."""

from __future__ import annotations

import os
import socket
import time

import numpy as np


def ephemeral_low(default: int = 32768) -> int:
    """The first port the kernel hands out to outgoing connections (Linux; else its default)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return default


def free_port_base(n: int, lo: int = 20000, hi: int | None = None) -> int:
    """A base port with n consecutive free loopback TCP ports, below the ephemeral range.

    The ports are free when checked, and bound by the nodes a moment later. A port in the
    ephemeral range can be taken in between by any outgoing connection (a CI run lost its
    plant's listener to one: "Address already in use"), so the range ends where it begins.
    """
    hi = min(60000, ephemeral_low()) if hi is None else hi
    if hi - n <= lo:
        raise RuntimeError(f"no room for {n} ports between {lo} and {hi}")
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
