"""`wmm estop | reset | pause | resume`: run control of a running set (RunControl on ctl/run).

    wmm estop     # latch the plant's safe stop: wheels to zero velocity, arm held
    wmm reset     # release a latched safe stop; commands blend in over 50 ms
    wmm pause     # freeze the clock master between ticks; `wmm resume` continues
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from services import keys
from services.commands.common import add_session_args, hard_deadline, positive, session_config
from services.launch import DEFAULT_PORT, default_pid_file, endpoint
from services.messages import RunControl, encode
from services.session import live_nodes, open_session


def main(argv: list[str], command: str) -> int:
    p = argparse.ArgumentParser(prog=f"wmm {command}", description=f"send run control {command!r} to a running set")
    add_session_args(p)
    p.add_argument("--pid-file", default=None)
    p.add_argument("--timeout", type=positive, default=3.0, help="wait this long for the plant [s]")
    args = p.parse_args(argv)
    hard_deadline(args.timeout + 10.0, f"wmm {command}")
    connect, full_mesh = args.connect, False
    if not connect and not args.zenoh_config:
        pid_file = Path(args.pid_file) if args.pid_file else default_pid_file(args.robot)
        try:
            info = json.loads(pid_file.read_text())
            connect = [c["listen"] for c in info.get("children", []) if c.get("listen")] or [info["connect"]]
            full_mesh = True
        except (OSError, ValueError, KeyError):
            connect = [endpoint(DEFAULT_PORT)]
    args.connect = connect
    sc = session_config(args, [endpoint(0)], connect, connect_timeout_ms=1000, gossip=False if full_mesh else None)
    try:
        session = open_session(sc)
    except Exception as e:  # zenoh raises its own error types
        print(f"wmm {command}: cannot join the mesh at {', '.join(connect)}: {e}", file=sys.stderr)
        return 1
    try:
        deadline = time.monotonic() + args.timeout
        while "plant" not in live_nodes(session, args.robot, timeout=0.3):
            if time.monotonic() > deadline:
                print(f"wmm {command}: no plant (or bridge) of robot {args.robot!r} is live at "
                      f"{', '.join(connect)}", file=sys.stderr)
                return 1
            time.sleep(0.05)
        session.put(keys.key(args.robot, keys.RUN),
                    encode(RunControl(tick=0, t=0.0, src="cli", command=command)))
        time.sleep(0.2)  # let the sample leave before the session closes
    finally:
        session.close()
    print(f"wmm {command}: sent to robot {args.robot!r}")
    return 0


def estop_main(argv: list[str]) -> int:
    return main(argv, "estop")


def reset_main(argv: list[str]) -> int:
    return main(argv, "reset")


def pause_main(argv: list[str]) -> int:
    return main(argv, "pause")


def resume_main(argv: list[str]) -> int:
    return main(argv, "resume")
