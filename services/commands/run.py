"""`wmm estop | reset | pause | resume`: run control of a running set (RunControl on ctl/run).

    wmm estop     # latch the plant's safe stop: wheels to zero velocity, arm held
    wmm reset     # release a latched safe stop; commands blend in over 50 ms
    wmm pause     # freeze the clock master between ticks; `wmm resume` continues
"""

from __future__ import annotations

import argparse
import sys
import time

from services import keys
from services.commands.common import add_session_args, hard_deadline, observer_session, positive
from services.messages import RunControl, encode
from services.session import live_nodes


def main(argv: list[str], command: str) -> int:
    p = argparse.ArgumentParser(prog=f"wmm {command}", description=f"send run control {command!r} to a running set")
    add_session_args(p)
    p.add_argument("--pid-file", default=None)
    p.add_argument("--timeout", type=positive, default=3.0, help="wait this long for the plant [s]")
    args = p.parse_args(argv)
    hard_deadline(args.timeout + 10.0, f"wmm {command}")
    session, connect = observer_session(args, f"wmm {command}")
    if session is None:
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
