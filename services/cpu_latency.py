"""Keep the CPUs out of their halt state while a node runs: a PM QoS CPU-latency request.

Measured on this project's 2-vCPU VMs (cpuidle driver haltpoll): an idle vCPU halts,
and a node woken on it runs on cold caches and clocks, and a cross-CPU wake-up costs a
reschedule interrupt (a VM exit). Holding /dev/cpu_dma_latency at 0 us makes the idle
loop poll instead (what cyclictest and tuned's latency profiles do):

- zenoh ping-pong across the two CPUs: RTT p50 189 -> 84 us, CPU per round trip and
  side 121-140 -> 80-85 us;
- four-process lockstep loop, interleaved runs: 0.83 / 0.87x real time with the
  SCHED_IDLE keep-warm spinner of `services.keepwarm`, 1.19 / 0.94x with this request
  instead (and 0.79 / 0.84x with both).

The request lasts while the file descriptor is open, so it ends with the process, and
the kernel honours the smallest request of all processes. It needs write access to the
device (root); without it the node runs as is and says so once.
WMM_CPU_LATENCY=off disables it; WMM_CPU_LATENCY=<us> requests another bound.
"""

from __future__ import annotations

import logging
import os
import struct

log = logging.getLogger("wmm.cpu_latency")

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
