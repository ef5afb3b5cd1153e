"""Flags shared by the commands: the zenoh session flags and the run flags.

The run flags are declared once (`add_run_args`); `wmm up` validates them and hands the
very same tokens to every `wmm service` child (`run_argv`), so the two commands can
never disagree about a flag.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from pathlib import Path

from services.nodes.base import SCHEDULES, NodeConfig
from services.session import SessionConfig, add_session_args, session_config  # noqa: F401 (re-exported)
from vdc_core.task import TRAJECTORIES

MODES = ("lockstep", "realtime")


def observer_session(args: argparse.Namespace, what: str):
    """Open a short-lived observer's session on a running set (`wmm status`, `wmm estop`, ...).

    Endpoints: `--connect`, or every process of the set `wmm up` recorded in its pid file
    (then the observer joins without gossip, docs/decisions.md 21), or the default plant
    endpoint. Connecting is bounded (1 s), so a node still starting cannot hang the caller.

    Returns:
        (session, endpoints), or (None, endpoints) after printing a one-line error.
    """
    from services.launch import DEFAULT_PORT, default_pid_file, endpoint, set_endpoints
    from services.session import open_session, wait_connected

    connect, full_mesh = args.connect, False
    if not connect and not args.zenoh_config:
        found = set_endpoints(Path(args.pid_file) if args.pid_file else default_pid_file(args.robot))
        full_mesh = found is not None  # every node's endpoint: join without gossip
        connect = found or [endpoint(DEFAULT_PORT)]
    args.connect = connect
    sc = session_config(args, [endpoint(0)], connect, connect_timeout_ms=1000, gossip=False if full_mesh else None)
    try:
        session = open_session(sc)
    except Exception as e:  # zenoh raises its own error types
        print(f"{what}: cannot join the mesh at {', '.join(connect)}: {e}", file=sys.stderr)
        return None, connect
    if full_mesh:  # every process a direct peer: ask once each link is up (bounded)
        wait_connected(session, len(connect))
    return session, connect


def hard_deadline(seconds: float, what: str) -> threading.Timer:
    """Exit the process with a one-line message and status 3 if it is still running after
    `seconds`, whatever zenoh does (a CLI client must never hang its operator)."""

    def expire() -> None:
        print(f"{what}: no answer within {seconds:.0f} s; giving up", file=sys.stderr, flush=True)
        os._exit(3)

    t = threading.Timer(seconds, expire)
    t.daemon = True
    t.start()
    return t


def positive(text: str) -> float:
    x = float(text)
    if not x > 0 or x != x or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return x


def non_negative(text: str) -> float:
    x = float(text)
    if not x >= 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return x


def add_run_args(p: argparse.ArgumentParser, duration_default: float | None = None) -> argparse._ArgumentGroup:
    """The flags every node process takes, shared by `wmm service` and `wmm up`."""
    g = p.add_argument_group("run")
    g.add_argument("--mode", choices=MODES, default="lockstep")
    g.add_argument("--scenario", default=None, help="scenario file or shipped name (default: scenarios/default.toml)")
    g.add_argument("--duration", type=non_negative, default=duration_default,
                   help="run length [s] (default: the scenario's; 0: forever)")
    g.add_argument("--schedule", choices=tuple(SCHEDULES), default=NodeConfig().schedule,
                   help="lockstep schedule: serial (every command answers state k before the plant steps k), "
                        "pipelined (velocity element and wheel velocity one tick late), delayed (also the arm "
                        "torque one tick late: a one-sample computation delay); default %(default)s")
    g.add_argument("--no-noise", action="store_true", help="plant without sensor noise")
    g.add_argument("--trajectory", choices=TRAJECTORIES, default=None,
                   help="run this reference instead of the scenario's")
    g.add_argument("--telemetry-hz", type=non_negative, default=50.0, help="telemetry rate per node [Hz] (0: off)")
    g.add_argument("--pace", type=non_negative, default=None,
                   help="lockstep: cap at this x real time (0: unpaced); realtime: run the plant's clock at "
                        "this x real time (default 1; below 1 for a host that cannot keep 1 kHz)")
    g.add_argument("--exit-at-end", action="store_true", help="stop every node when the plant's run ends")
    g.add_argument("--stale", type=positive, default=1.0, help="staleness watchdog limit per stream [s]")
    g.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return g


def run_argv(group: argparse._ArgumentGroup, args: argparse.Namespace) -> list[str]:
    """The command-line tokens of every run flag of `group` as parsed into `args` (unset
    options and false switches are left out), so a child gets exactly these values."""
    out: list[str] = []
    for a in group._group_actions:
        v = getattr(args, a.dest)
        flag = a.option_strings[0]
        if a.nargs == 0:  # a switch
            if v:
                out.append(flag)
        elif v is not None:
            out += [flag, str(v)]
    return out
