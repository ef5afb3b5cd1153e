"""How a node process uses the CPUs: pinning, a PM QoS latency request, an optional spinner.

- Pinning (`pin_cpus`): one CPU per process; on a 2-CPU machine the critical chain plant
  -> arm shares CPU 0 and the nodes answering in its shadow take CPU 1. WMM_CPUS
  overrides the placement ("none" disables it).
- Latency request (`hold_cpu_latency`): /dev/cpu_dma_latency held at 0 us while the
  process runs, so idle vCPUs poll instead of halting. WMM_CPU_LATENCY=off disables it.
- Keep-warm spinner (`start_keep_warm`, opt-in with WMM_KEEP_WARM=1): a SCHED_IDLE,
  GIL-free spin thread; it starved unrelated processes, so the request replaced it.
- Frozen heap (`freeze_heap`): once the nodes are built and warm, everything alive moves to
  the collector's permanent generation, so a full collection in the loop scans only what
  the loop made since. Unfrozen, a node's full collections stopped it for 50-160 ms.

The measurements behind each choice are in docs/services.md ("Idle CPUs").
"""

from __future__ import annotations

import gc
import logging
import os
import struct
import sys
import threading
import time

from numba import njit

log = logging.getLogger("wmm.cpu")

# ---------------------------------------------------------------------------- pinning

DEFAULT_CPUS_2 = "plant:0,arm:0,platform:1,admittance:1"
PIN_PRIORITY = ("plant", "arm", "platform", "admittance")  # a group follows its first node here


def cpu_for(names: list[str], spec: str) -> int | None:
    """The one CPU a process hosting `names` is pinned to under `spec` (None: not pinned).

    A process always gets a single CPU: one that floats between two vCPUs lets both halt
    and wake cold. Measured, real time, all four nodes in one process, keep-warm on: 6364
    of 8000 plant slots overrun when free to move, 29-1627 when pinned.
    A group follows the CPU of its most critical node (plant, then arm, platform, admittance).
    """
    table: dict[str, int] = {}
    for item in spec.split(","):
        node, _, cpu = item.partition(":")
        if cpu.strip().isdigit():
            table[node.strip()] = int(cpu)
    for n in sorted(names, key=lambda x: PIN_PRIORITY.index(x) if x in PIN_PRIORITY else len(PIN_PRIORITY)):
        if n in table:
            return table[n]
    return None


def pin_cpus(names: list[str]) -> None:
    """CPU affinity from WMM_CPUS, e.g. "plant:0,arm:0,platform:1,admittance:1".

    Unset on a 2-CPU machine: DEFAULT_CPUS_2; on larger machines the OS places the
    processes. WMM_CPUS=none disables pinning. Set before zenoh starts its threads, so
    every thread of the process inherits it.
    """
    spec = os.environ.get("WMM_CPUS")
    if spec is None:
        spec = DEFAULT_CPUS_2 if os.cpu_count() == 2 else ""
    if not spec or spec == "none":
        return
    cpu = cpu_for(names, spec)
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as e:
            print(f"wmm service: WMM_CPUS={spec!r} ignored: {e}", file=sys.stderr)


# ---------------------------------------------------------------------------- frozen heap


def freeze_heap() -> dict:
    """Collect once, then freeze every live object out of the cyclic collector's reach.

    A node process holds 60 000-127 000 tracked objects once its nodes are built (imports of
    pinocchio, MuJoCo and numba, and the models; measured: admittance 60 104, arm 110 093,
    plant 126 743), all alive for the process's life. Each full (generation 2)
    collection walks all of them: measured in the fault suite's real-time sets, 50-160 ms
    per collection on every node, 1-3 s after start. That is past the plant's stale limit
    (services.safe_stop.STALE_TICKS, 50 ms), so a respawned node's first full collection
    latched the safe stop again right after the operator's reset. Frozen, those objects are
    never scanned; what the loop allocates is still collected. Returns the figures logged.
    """
    t0 = time.perf_counter()
    gc.collect()
    gc.freeze()
    return {"frozen_objects": gc.get_freeze_count(), "s": round(time.perf_counter() - t0, 3)}


# ---------------------------------------------------------------------------- latency request


DEVICE = "/dev/cpu_dma_latency"
_held: list[int] = []  # file descriptors kept open for the process lifetime


def hold_cpu_latency(device: str = DEVICE) -> int | None:
    """Open the PM QoS device and request WMM_CPU_LATENCY us (default 0). Returns the
    requested bound, or None when disabled or unavailable (logged once, never raised)."""
    spec = os.environ.get("WMM_CPU_LATENCY", "0").strip().lower()
    if spec in ("off", "none", ""):
        return None
    try:
        us = int(spec)
        if us < 0:
            raise ValueError
    except ValueError:
        log.warning("WMM_CPU_LATENCY ignored: expected 'off' or microseconds >= 0",
                    extra={"fields": {"value": spec}})
        return None
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as e:
        log.info("CPU latency request unavailable; idle CPUs may halt between ticks",
                 extra={"fields": {"device": device, "error": str(e)}})
        return None
    try:
        os.write(fd, struct.pack("i", us))
    except OSError as e:
        os.close(fd)
        log.info("CPU latency request refused", extra={"fields": {"device": device, "error": str(e)}})
        return None
    _held.append(fd)
    return us


def release_all() -> None:
    """Drop every request this process holds (tests; the process exit does it anyway)."""
    while _held:
        try:
            os.close(_held.pop())
        except OSError:
            pass


# ---------------------------------------------------------------------------- keep-warm spinner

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
