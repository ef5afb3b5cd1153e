"""`wmm estop | reset | pause | resume`: run control of a running set (RunControl on ctl/run).

    wmm estop     # latch the plant's safe stop: wheels to zero velocity, arm held
    wmm reset     # release a latched safe stop; commands blend in over 50 ms
    wmm pause     # freeze the clock master between ticks; `wmm resume` continues

Each waits for the clock master's answer and exits 0 only once it has seen it: `estop` and
`reset` the plant's (or the bridge's) announcement on ctl/run (src "plant", docs/bridge.md
"The safe stop"), printed with its tick and reason; `pause` and `resume` the plant's status
(`paused`). Otherwise exit 1 with the reason in one line: nothing answers at the endpoints
(no set running), no plant of that robot is live, the set is paused or not stepping, or
the plant is live and announced nothing within --timeout, for which a router's ACL that
refused the put is the likely cause (a refused put is dropped silently). A reset that the
plant follows at once with a new latch (a stream still stale at the reset tick) is reported
as such, exit 1. Exit 2: a bad flag or a mesh that cannot be joined; 3: no answer at all
within the hard deadline (docs/cli.md).
"""

from __future__ import annotations

import sys
import threading
import time

from services import keys
from services.commands.common import (
    Parser,
    add_session_args,
    hard_deadline,
    observer_session,
    one_line_errors,
    positive,
)
from services.messages import MessageError, RunControl, decode, encode
from services.safe_stop import PLANT
from services.session import live_nodes, plant_status

ANNOUNCED = ("estop", "reset")  # the commands the clock master announces on ctl/run
RELATCH_WAIT_S = 0.5  # after a reset's announcement: a re-latch is announced within one step
ACL_HINT = ("a router's ACL refusing this client's put on {key} is the likely cause (a refused put is dropped "
            "silently; deploy/zenoh-router-secure.json5 lets only the dashboard identity send run control)")


def parser(command: str) -> Parser:
    what = {"estop": "latch the plant's safe stop and wait for its latch announcement",
            "reset": "release a latched safe stop and wait for the release announcement",
            "pause": "freeze the clock master between ticks (waits until its status says paused)",
            "resume": "continue after a pause (waits until its status says running)"}[command]
    p = Parser(prog=f"wmm {command}", description=what)
    add_session_args(p)
    p.add_argument("--pid-file", default=None,
                   help="the set's pid file (default: the one `wmm up --robot R` wrote, /tmp/wmm-<robot>.json): "
                        "its endpoints (a --without plant set's: the robot bridge's too) are joined when --connect is "
                        "not given")
    p.add_argument("--timeout", type=positive, default=3.0,
                   help="wait this long for a live plant, and again for its answer [s] (default %(default)s)")
    return p


class Announcements:
    """The clock master's run-control messages on ctl/run, as they arrive."""

    def __init__(self) -> None:
        self.got: list[RunControl] = []
        self.cond = threading.Condition()

    def on_sample(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RunControl)
        except MessageError:
            return
        if m.src != PLANT or m.command not in ANNOUNCED:
            return  # an operator's command (ours among them), not an announcement
        with self.cond:
            self.got.append(m)
            self.cond.notify_all()

    def wait(self, command: str, start: int, deadline: float) -> RunControl | None:
        """The first announcement of `command` from index `start` on, or None at `deadline`."""
        with self.cond:
            while True:
                for m in self.got[start:]:
                    if m.command == command:
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)

    def after(self, first: RunControl, command: str, deadline: float) -> RunControl | None:
        """An announcement of `command` that came after `first`, or None at `deadline`."""
        with self.cond:
            i = next(i for i, m in enumerate(self.got) if m is first) + 1
        return self.wait(command, i, deadline)


def live_robots(session, timeout: float = 0.5) -> list[str]:
    """The robot names with a live node at the joined endpoints."""
    out = set()
    for r in session.liveliness().get(keys.alive("*", "*"), timeout=timeout):
        if r.ok is not None:
            parts = str(r.ok.key_expr).split("/")
            if len(parts) >= 2:
                out.add(parts[1])
    return sorted(out)


def main(argv: list[str], command: str) -> int:
    args = parser(command).parse_args(argv)
    hard_deadline(2 * args.timeout + 10.0, f"wmm {command}")
    prog, robot = f"wmm {command}", args.robot
    session, connect, nlinks = observer_session(args, prog)
    at = ", ".join(connect) if connect else f"the endpoints of {args.zenoh_config}"
    try:
        ann = Announcements()
        sub = session.declare_subscriber(keys.key(robot, keys.RUN), ann.on_sample)  # before the put
        try:
            return _run(session, args, command, ann, at, nlinks)
        finally:
            sub.undeclare()
    finally:
        session.close()


def _fail(prog: str, text: str) -> int:
    print(f"{prog}: {text}", file=sys.stderr, flush=True)
    return 1


def _run(session, args, command: str, ann: Announcements, at: str, nlinks: int) -> int:
    prog, robot = f"wmm {command}", args.robot
    if nlinks == 0:
        return _fail(prog, f"nothing answers at {at}: no set is running there (start one with `wmm up`, "
                           "or give its endpoints with --connect)")
    deadline = time.monotonic() + args.timeout
    while PLANT not in live_nodes(session, robot, timeout=0.3):
        if time.monotonic() > deadline:
            others = [r for r in live_robots(session) if r != robot]
            hint = f"; live there: robot {', '.join(map(repr, others))} (--robot)" if others else ""
            return _fail(prog, f"no plant (or bridge) of robot {robot!r} is live at {at}{hint}")
        time.sleep(0.05)
    before = plant_status(session, robot)
    key = keys.key(robot, keys.RUN)
    start = len(ann.got)
    session.put(key, encode(RunControl(tick=0, t=0.0, src="cli", command=command)))
    if command not in ANNOUNCED:
        return _confirm_pause(session, args, command, prog, key)
    if before is not None and command == "estop" and before.get("estop_latched"):
        print(f"{prog}: robot {robot!r} was already latched at tick {before.get('latched_at', '?')} "
              "(a repeated e-stop changes nothing and is not announced)")
        return 0
    if before is not None and command == "reset" and not before.get("estop_latched"):
        print(f"{prog}: robot {robot!r} is not latched: nothing to release")
        return 0
    paused = before is not None and bool(before.get("paused"))
    # a paused master acts on the command but announces it only at its next step
    waited = min(1.0, args.timeout) if paused else args.timeout
    m = ann.wait(command, start, time.monotonic() + waited)
    if m is None:
        return _fail(prog, _why_silent(session, args, command, before, key, waited))
    if command == "estop":
        print(f"{prog}: robot {robot!r} latched at tick {m.tick} (t = {m.t:.3f} s), reason: {m.arg or 'none given'}")
        return 0
    again = ann.after(m, "estop", time.monotonic() + RELATCH_WAIT_S)
    if again is not None:
        return _fail(prog, f"robot {robot!r} released (announced at tick {m.tick}) and latched again at the reset "
                           f"tick {again.tick}, reason: {again.arg or 'none given'} (a stream still stale at the "
                           "reset: start its node, see `wmm status`, then `wmm reset` again)")
    print(f"{prog}: robot {robot!r} released at tick {m.tick} (commands blend in over 50 ticks)")
    return 0


def _why_silent(session, args, command: str, before: dict | None, key: str, waited: float) -> str:
    """Why no announcement came, from the plant's status now against before the put."""
    now = plant_status(session, args.robot)
    head = f"the plant of robot {args.robot!r} is live but announced no {'latch' if command == 'estop' else 'release'} "
    head += f"within {waited:g} s"
    if now is None:
        return head + " and answers no status query; " + ACL_HINT.format(key=key)
    latched = bool(now.get("estop_latched"))
    if now.get("paused"):
        state = f"; its status says {'latched at tick ' + str(now.get('latched_at')) if latched else 'released'}"
        return (head + f": the set is paused at tick {now.get('tick')}{state}; it announces the change at its next "
                "step (`wmm resume`)")
    if before is not None and now.get("tick") == before.get("tick"):  # it announces after a step
        state = f"; its status says {'latched at tick ' + str(now.get('latched_at')) if latched else 'released'}"
        return head + (f": it has not stepped since tick {now.get('tick')}{state} (a set waiting for a node? "
                       "`wmm status`)")
    if latched == (command == "estop"):
        return (f"the plant's status says {'latched at tick ' + str(now.get('latched_at')) if latched else 'released'}"
                f", but nothing was announced on {key} (a bridge that does not announce: docs/bridge.md, "
                "'The safe stop')")
    return head + "; " + ACL_HINT.format(key=key)


def _confirm_pause(session, args, command: str, prog: str, key: str) -> int:
    want = command == "pause"
    deadline = time.monotonic() + args.timeout
    st = None
    while time.monotonic() < deadline:
        st = plant_status(session, args.robot, timeout=min(1.0, args.timeout))
        if st is not None and bool(st.get("paused")) == want:
            print(f"{prog}: robot {args.robot!r} {'paused' if want else 'running'} at tick {st.get('tick', '?')}")
            return 0
        time.sleep(0.05)
    if st is None:
        return _fail(prog, f"sent, but the plant of robot {args.robot!r} answered no status query within "
                           f"{args.timeout:g} s to confirm it")
    return _fail(prog, f"the plant of robot {args.robot!r} is live but not {'paused' if want else 'running'} "
                       f"after {args.timeout:g} s; " + ACL_HINT.format(key=key))


@one_line_errors("wmm estop")
def estop_main(argv: list[str]) -> int:
    return main(argv, "estop")


@one_line_errors("wmm reset")
def reset_main(argv: list[str]) -> int:
    return main(argv, "reset")


@one_line_errors("wmm pause")
def pause_main(argv: list[str]) -> int:
    return main(argv, "pause")


@one_line_errors("wmm resume")
def resume_main(argv: list[str]) -> int:
    return main(argv, "resume")
