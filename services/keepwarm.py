"""Keep a node's CPU from going idle between ticks (a SCHED_IDLE spinner).

Measured on this project's VMs: a MuJoCo plant tick costs 150 us of CPU when ticks
run back to back. With a 0.6 ms idle gap between ticks, which is what a node waiting for
its peers sees, the same tick costs ~400 us, because the vCPU halts and wakes with cold
caches and clocks. A thread that spins at SCHED_IDLE priority uses only cycles nobody else
wants, so the vCPU never halts. With it the gapped tick costs ~170 us.

The spinner holds no GIL: it loops in compiled code (numba, nogil). It is off by default
(WMM_KEEP_WARM=1 turns it on): the kernel-side PM QoS request of services.cpu_latency
keeps the CPUs polling without it, measured faster, and without starving other processes.
"""

from __future__ import annotations

import os
import threading

from numba import njit

SPIN_N = int(os.environ.get("WMM_KEEP_WARM_N", "2000000"))  # loop count of one GIL-free spin call


@njit(nogil=True, cache=True)
def _spin(n: int) -> float:
    x = 0.0
    for i in range(n):
        x += 1e-9 * i
    return x


def _loop(stop: threading.Event) -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # this thread only
    except (AttributeError, OSError):
        return  # no SCHED_IDLE here: better no spinner than one that competes
    while not stop.is_set():
        _spin(SPIN_N)  # ~1 ms per call without the GIL


def start_keep_warm(stop: threading.Event) -> threading.Thread | None:
    """Start the spinner if WMM_KEEP_WARM=1 (off by default); it ends when `stop` is set.

    Off by default since services.cpu_latency does the same job in the kernel: with the
    spinners of four busy node processes on two CPUs, an unrelated process (`wmm status`,
    a shell's `python -c "import numpy"`) was measured starved for up to 36 s.
    """
    if os.environ.get("WMM_KEEP_WARM", "0") != "1":
        return None
    _spin(10)  # compile (or load from the cache) before the loop starts
    t = threading.Thread(target=_loop, args=(stop,), name="keep-warm", daemon=True)
    t.start()
    return t
