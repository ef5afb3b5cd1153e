"""`wmm bridge check`: run the conformance suite against a running bridge (or the plant).

    wmm service plant &                     # or your robot's bridge
    wmm bridge check                        # connects to tcp/127.0.0.1:7447, robot "default"
    wmm bridge check --connect tcp/robot:7447 --robot gen3 --mode realtime

Exit status 0 when every requirement passed, 1 when one failed (docs/bridge.md).
"""

from __future__ import annotations

import argparse
import json
import sys

from services.commands.common import add_session_args, positive, session_config
from services.launch import DEFAULT_PORT, endpoint


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm bridge", description="robot bridge tools")
    sub = p.add_subparsers(dest="action", required=True)
    c = sub.add_parser("check", help="conformance suite against a running bridge (docs/bridge.md)")
    add_session_args(c)
    c.add_argument("--mode", choices=("auto", "lockstep", "realtime"), default="auto",
                   help="the bridge's mode (auto: from its status/plant reply)")
    c.add_argument("--timeout", type=positive, default=30.0, help="bound on each wait for the bridge [s]")
    c.add_argument("--no-stop", action="store_true", help="leave the bridge running (skip the 'stop' requirement)")
    c.add_argument("--max-jitter-ms", type=positive, default=5.0, help="real time: p99 interval jitter allowed")
    c.add_argument("--json", action="store_true", help="print the results as JSON after the lines")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    from services.bridge_check import CheckConfig, run_check

    sc = session_config(args, [endpoint(0)], [endpoint(DEFAULT_PORT)], gossip=False)
    cfg = CheckConfig(robot=args.robot, session=sc, mode=args.mode, timeout_s=args.timeout, stop=not args.no_stop,
                      max_jitter_ms=args.max_jitter_ms)
    ok, results = run_check(cfg)
    if args.json:
        print(json.dumps([r.__dict__ for r in results]))
    sys.stdout.flush()
    return 0 if ok else 1
