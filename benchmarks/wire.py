"""`wmm bench wire --json`: the CPU and latency of one zenoh message between two processes.

The transport's share of the four-process loop's host path: two processes on loopback, each with
the session every node opens (`services.session`: peer mode, the low-latency transport),
bounce one payload the size of a `plant_state` message back and forth. No node, no
decoding, no scheduler: what is left is zenoh's put, its receive thread and the wake-up of
the waiting thread. Prints one JSON line

    {"round_trips": N, "payload_bytes": B, "rtt_us": {"p50", "p99"},
     "cpu_us_per_round_trip": {"ping", "pong"}, "cpu_us_per_message", "lowlatency"}

cpu_us_per_round_trip is each process's CPU (every thread, user + system) over the timed
round trips, divided by N; a round trip is two messages, so cpu_us_per_message is the sum
of both over 2: the CPU one message costs its sender and its receiver together. The
lockstep loop sends about six such messages per tick across processes (`wmm bench loop
--topology separate`: messages_per_tick). The figure depends on how busy the host is (about
3x lower with other work on the cores): docs/performance.md, "The transport's cost".
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time

import numpy as np

STOP = b"stop"
ANSWER_S = 2.0  # the longest wait for one answer [s]
WARMUP = 200  # round trips before the timed ones


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _session(listen: str | None, connect: str | None, lowlatency: bool):
    from services.session import SessionConfig, open_session

    return open_session(SessionConfig(listen=(listen,) if listen else (), connect=(connect,) if connect else (),
                                      lowlatency=None if lowlatency else False, gossip=False))


def state_payload_bytes() -> int:
    """The size of an encoded `plant_state` message [bytes] (the loop's largest per-tick one)."""
    from services.messages import PlantState, encode
    from services.nodes.signals import rest_state

    s = rest_state()
    return len(encode(PlantState.make(0, 0.0, "plant", **{n: getattr(s, n) for n in PlantState.ARRAYS})))


def pong(listen: str, prefix: str, lowlatency: bool) -> int:
    """The answering process (`python -m benchmarks.wire_answer`, started by `bench_wire`):
    every payload back on <prefix>/pong; on `stop`, its CPU since the first timed payload as
    one JSON line."""
    import zenoh

    s = _session(listen, None, lowlatency)
    pub = s.declare_publisher(f"{prefix}/pong", congestion_control=zenoh.CongestionControl.BLOCK)
    done = threading.Event()
    mark: list[float] = []

    def cb(sample) -> None:
        b = sample.payload.to_bytes()
        if b == STOP:
            mark.append(_cpu_s())
            done.set()
            return
        if b[:1] == b"T" and not mark:  # the first timed payload
            mark.append(_cpu_s())
        pub.put(b)

    sub = s.declare_subscriber(f"{prefix}/ping", cb)
    parent = os.getppid()
    ok = False
    try:
        print("ready", flush=True)
        deadline = time.monotonic() + 600.0
        # ends with the bench: its `stop`, or the bench gone (a killed bench leaves no answerer)
        while not (ok := done.wait(0.5)) and os.getppid() == parent and time.monotonic() < deadline:
            pass
        if ok:
            print(json.dumps({"cpu_s": (mark[1] - mark[0]) if len(mark) == 2 else None}), flush=True)
    except OSError:  # the bench's end of the pipe is gone
        ok = False
    finally:  # zenoh's threads would keep the interpreter from exiting
        sub.undeclare()
        s.close()
    return 0 if ok else 3


def bench_wire(argv: list[str] | None = None) -> int:
    """Entry point of `wmm bench wire`; returns the exit code."""
    p = argparse.ArgumentParser(prog="wmm bench wire", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON line (the default output anyway)")
    p.add_argument("--round-trips", type=int, default=5000, help="timed round trips (default 5000)")
    p.add_argument("--payload", type=int, default=None,
                   help="payload size [bytes] (default: an encoded plant_state message)")
    p.add_argument("--no-lowlatency", action="store_true", help="zenoh's standard unicast transport on both ends")
    a = p.parse_args(argv)
    low = not a.no_lowlatency
    if not 1 <= a.round_trips <= 10_000_000:
        p.error(f"--round-trips must be 1..10000000, got {a.round_trips}")
    size = state_payload_bytes() if a.payload is None else a.payload
    if not 1 <= size <= 1 << 20:
        p.error(f"--payload must be 1..1048576 bytes, got {size}")
    return _ping(a.round_trips, size, low)


def _ping(n: int, size: int, low: bool) -> int:
    from services.ports import free_port_base

    endpoint = f"tcp/127.0.0.1:{free_port_base(1)}"
    prefix = f"wmm/bench-wire-{os.getpid()}"
    argv = [sys.executable, "-m", "benchmarks.wire_answer", endpoint, prefix, "1" if low else "0"]
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        if child.stdout is None or child.stdout.readline().strip() != "ready":
            print("wmm bench wire: the answering process did not start", file=sys.stderr)
            return 3
        s = _session(None, endpoint, low)
        try:  # closed on every path: zenoh's threads would keep the interpreter from exiting
            timed = _round_trips(s, prefix, n, size)
        finally:
            s.close()
        if timed is None:
            return 3
        rtt, cpu_ping = timed
        out, _ = child.communicate(timeout=10.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    lines = out.strip().splitlines()
    cpu_pong = json.loads(lines[-1]).get("cpu_s") if lines and lines[-1].startswith("{") else None
    if cpu_pong is None:
        print("wmm bench wire: the answering process reported no CPU", file=sys.stderr)
        return 3
    us = rtt / 1e3
    per_rt = {"ping": round(cpu_ping / n * 1e6, 2), "pong": round(cpu_pong / n * 1e6, 2)}
    print(json.dumps({"round_trips": n, "payload_bytes": size,
                      "rtt_us": {"p50": round(float(np.percentile(us, 50)), 2),
                                 "p99": round(float(np.percentile(us, 99)), 2)},
                      "cpu_us_per_round_trip": per_rt,
                      "cpu_us_per_message": round((per_rt["ping"] + per_rt["pong"]) / 2, 2),
                      "lowlatency": low}))
    return 0


def _round_trips(s, prefix: str, n: int, size: int) -> tuple[np.ndarray, float] | None:
    """The warm-up and the n timed round trips on session s, then `stop`: each round trip's
    time [ns] and this process's CPU over the timed ones [s]; None (said on stderr) when an
    answer does not come."""
    import zenoh

    got = threading.Event()
    sub = s.declare_subscriber(f"{prefix}/pong", lambda _sample: got.set())
    pub = s.declare_publisher(f"{prefix}/ping", congestion_control=zenoh.CongestionControl.BLOCK)
    warm, timed = b"W" * size, b"T" * size
    deadline = time.monotonic() + 10.0  # the link and the subscriptions' routes come up
    while True:
        got.clear()
        pub.put(warm)
        if got.wait(0.2):
            break
        if time.monotonic() > deadline:
            print("wmm bench wire: no answer from the answering process in 10 s", file=sys.stderr)
            return None
    rtt = np.empty(n)
    cpu0 = 0.0
    for i in range(WARMUP + n):
        if i == WARMUP:
            cpu0 = _cpu_s()
        got.clear()
        t0 = time.perf_counter_ns()
        pub.put(warm if i < WARMUP else timed)
        if not got.wait(ANSWER_S):
            print(f"wmm bench wire: no answer to round trip {i} within {ANSWER_S} s", file=sys.stderr)
            return None
        if i >= WARMUP:
            rtt[i - WARMUP] = time.perf_counter_ns() - t0
    cpu = _cpu_s() - cpu0
    pub.put(STOP)
    sub.undeclare()
    return rtt, cpu


if __name__ == "__main__":
    sys.exit(bench_wire())
