"""`wmm record` / `wmm replay`: every wmm key expression to MCAP, and back onto zenoh.

    wmm up &                                  # or any running set, or a bridge
    wmm record --out run.mcap                 # until Ctrl-C (or --duration)
    wmm replay run.mcap                       # at the recorded speed; --speed 0: as fast as possible
    wmm replay run.mcap --topics plant/state --robot other

The recorder connects like `wmm status`: to the processes of `wmm up` (its pid file), else
to tcp/127.0.0.1:7447, or wherever --connect says.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from services.commands.common import add_session_args, non_negative, session_config
from services.launch import DEFAULT_PORT, default_pid_file, endpoint, set_endpoints
from services.session import open_session

PID_FILE_WAIT_S = 30.0  # a `wmm up` that is still starting writes its pid file within this


def _default_connect(args: argparse.Namespace, stop: threading.Event) -> tuple[list[str], bool]:
    """Every process of the running set (`wmm up`'s pid file, waited for while the set
    starts), or the plant's default endpoint. Returns (endpoints, full mesh).

    With --listen and no --connect the recorder is the one others connect to (a replay
    into it, a bridge): nothing to wait for."""
    if args.connect or args.zenoh_config or args.listen:
        return args.connect, False
    deadline = time.monotonic() + PID_FILE_WAIT_S
    told = False
    while True:
        found = set_endpoints(default_pid_file(args.robot))
        if found is not None:
            return found, True
        if not told:
            told = True
            print(f"wmm record: waiting up to {PID_FILE_WAIT_S:.0f} s for the pid file of `wmm up --robot "
                  f"{args.robot}` ({default_pid_file(args.robot)}); else tcp/127.0.0.1:{DEFAULT_PORT}",
                  file=sys.stderr, flush=True)
        if time.monotonic() > deadline or stop.wait(0.2):
            return [endpoint(DEFAULT_PORT)], False  # one endpoint: gossip completes the mesh


def _stop_event() -> threading.Event:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    return stop


def record_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="wmm record", description="record every wmm key expression to MCAP")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--duration", type=non_negative, default=0.0, help="stop after this long [s] (0: until Ctrl-C)")
    add_session_args(p)
    args = p.parse_args(argv)
    from services.record import McapRecorder

    stop = _stop_event()
    args.connect, full_mesh = _default_connect(args, stop)
    session = open_session(session_config(args, [endpoint(0)], args.connect, gossip=False if full_mesh else None))
    rec = McapRecorder(session, args.robot, args.out)
    print(f"wmm record: wmm/{args.robot}/** -> {args.out} (connect {args.connect}); Ctrl-C stops", flush=True)
    try:
        stop.wait(args.duration or None)
    finally:
        counts = rec.close()
        session.close()
    print(f"wmm record: {sum(counts.values())} messages on {len(counts)} keys -> {args.out}")
    for k in sorted(counts):
        print(f"  {counts[k]:>8}  {k}")
    return 0


def replay_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="wmm replay", description="re-publish a recorded MCAP run")
    p.add_argument("file", help="the .mcap file")
    p.add_argument("--speed", type=non_negative, default=1.0, help="x the recorded pace (0: as fast as possible)")
    p.add_argument("--topics", default="", help="comma-separated key suffixes to replay (default: all)")
    add_session_args(p)
    p.set_defaults(robot=None)
    args = p.parse_args(argv)
    from services.record import replay

    if not Path(args.file).exists():
        print(f"wmm replay: no such file {args.file}", file=sys.stderr)
        return 2
    wanted = tuple(x for x in args.topics.split(",") if x)
    sel = (lambda t: t.split("/", 2)[-1] in wanted) if wanted else None
    stop = _stop_event()
    session = open_session(session_config(args, [endpoint(DEFAULT_PORT)], [], gossip=False))
    try:
        counts = replay(session, args.file, args.speed, args.robot, sel, stop)
    finally:
        session.close()
    print(f"wmm replay: {sum(counts.values())} messages on {len(counts)} keys")
    return 0
