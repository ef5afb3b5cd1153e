"""The `wmm` command: one entry point, sub-commands implemented next to their code.

Each sub-command is a `module:function` that takes the remaining argv and returns an
exit code, so every entry point is importable and testable (`main()` -> `run(cfg)`).
A command is imported by its module path only when it runs, so the runtime holds no
import of the tools' packages (experiments, faultsuite, bridgecheck, record_replay: their
front ends are `<package>.cli`; pyproject's contracts, docs/services.md "Layout").
docs/cli.md lists the commands, their exit status and the WMM_* environment variables.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys

DIST = "wmm-vdc"  # the distribution's name in pyproject.toml ([project] name): `wmm --version`

# name -> (module:function, one-line help). `bench` and `service` take a target name.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("benchmarks.demo:main", "closed-loop VDC in one process on the MuJoCo plant; tracking errors"),
    "sim": ("plant_sim.cli:sim_main", "the MuJoCo plant alone (joints held), print the real-time factor"),
    "scenario": ("services.commands.scenario:main", "the shipped scenarios (list) and a scenario's check"),
    "service": ("services.commands.service:main", "run one node: plant | platform | arm | admittance | dashboard"),
    "up": ("services.commands.up:up_main", "start every node (and the dashboard) as separate processes"),
    "down": ("services.commands.up:down_main", "stop a running set started by `wmm up`"),
    "status": ("services.commands.status:main", "list live nodes (zenoh liveliness) with their rates"),
    "stability": ("experiments.cli:stability_main", "closed loop with the virtual-stability checker (margins, VPFs)"),
    "bridge": ("bridgecheck.cli:main", "robot bridge tools: `wmm bridge check` (conformance suite)"),
    "record": ("record_replay.cli:record_main", "record every wmm key expression to MCAP (msgpack, zstd)"),
    "replay": ("record_replay.cli:replay_main", "re-publish a recorded MCAP run (recorded speed or faster)"),
    "estop": ("services.commands.run:estop_main", "latch the plant's safe stop (wheels stopped, arm held)"),
    "reset": ("services.commands.run:reset_main", "release a latched safe stop (commands blend in over 50 ms)"),
    "pause": ("services.commands.run:pause_main", "freeze the clock master between ticks"),
    "resume": ("services.commands.run:resume_main", "continue after a pause"),
    "faults": ("faultsuite.cli:main", "fault-injection suite (kills, drops, delays, fuzz, gains, churn)"),
    "experiment": ("experiments.cli:main", "Section V experiments: vdc | pid | asmc | nnsmc | ctc"),
    "report": ("experiments.cli:report_main", "every experiment with every controller -> one report"),
    "tune-baselines": ("experiments.cli:tune_main", "the baselines' bandwidth scan (docs/baselines.md)"),
    "router": ("services.commands.router:main", "zenoh router from a JSON5 config (nodes connect as clients)"),
    "replay-bridge": ("record_replay.replay:main", "lockstep clock master replaying a recorded run"),
    "netem": ("record_replay.netem:main", "relay adding delay, jitter and loss between two key prefixes"),
    "urdf": ("services.commands.urdf:main", "the robot as URDF from the parameter table (--out FILE, else stdout)"),
    "meshes": ("services.commands.meshes:main", "the Gen3's visual meshes, opt-in: fetch (robosuite's wheel), status"),
}
DASHBOARD = "dashboard.app:main"  # `wmm service dashboard`
BENCHES: dict[str, tuple[str, str]] = {
    "control": ("benchmarks.control:bench_control", "arm and platform VDC step cost beside pinocchio rnea"),
    "scaling": ("benchmarks.control:bench_scaling", "VDC step cost of serial chains, 3..48 DoF (linear fit)"),
    "plant": ("benchmarks.plant:bench_plant", "MuJoCo plant tick cost, ideal and roller wheels"),
    "loop": ("benchmarks.loop:bench_loop", "closed loop over zenoh: lockstep / realtime"),
    "wire": ("benchmarks.wire:bench_wire", "one zenoh message between two processes: CPU and round trip"),
}


def _usage() -> str:
    w = max(map(len, COMMANDS))
    lines = ["usage: wmm <command> [args]      (wmm <command> --help: its flags; wmm --version)", "",
             "commands:"]
    lines += [f"  {name:<{w}} {text}" for name, (_, text) in COMMANDS.items()]
    lines += [f"  {'bench':<{w}} benchmarks printing JSON: " + ", ".join(BENCHES)]
    lines += [f"    {name:<{w - 2}} {text}" for name, (_, text) in BENCHES.items()]
    lines += ["", "exit status: 0 ok, 1 failed (the command says what), 2 a mistake in the input (one line), "
              "3 no answer, 130 interrupted (docs/cli.md)"]
    return "\n".join(lines)


def version() -> str:
    """The installed distribution's version (its package metadata, from pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version(DIST)
    except PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def _call(target: str, argv: list[str], prog: str) -> int:
    # A background job of a non-interactive shell starts with SIGINT ignored; restore it, so
    # Ctrl-C (or `kill -INT`) ends the command even while it is still importing. Commands
    # install their own handlers once they run.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from services.commands.common import one_line_errors
    from services.stop_signals import settle_all

    module, func = target.split(":")
    try:
        # every command's mistakes are one line and 2, also those a command does not catch itself
        return int(one_line_errors(prog)(getattr(importlib.import_module(module), func))(argv) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    finally:
        settle_all()  # a stop signal repeated during the teardown must not replace the status


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:  # `wmm ... | head`: the reader left; no traceback, the shell's SIGPIPE status
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush at exit
        return 141


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version", "version"):
        print(f"{DIST} {version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name == "bench":
        if not rest or rest[0] not in BENCHES:
            print(f"wmm bench: choose one of {', '.join(BENCHES)}", file=sys.stderr)
            return 2
        return _call(BENCHES[rest[0]][0], rest[1:], f"wmm bench {rest[0]}")
    if name == "service" and rest[:1] == ["dashboard"]:  # a zenoh node with its own flags
        return _call(DASHBOARD, rest[1:], "wmm service dashboard")
    if name not in COMMANDS:
        print(f"wmm: unknown command {name!r}; valid: {', '.join([*COMMANDS, 'bench'])} (wmm --help)",
              file=sys.stderr)
        return 2
    return _call(COMMANDS[name][0], rest, f"wmm {name}")


if __name__ == "__main__":
    sys.exit(main())
