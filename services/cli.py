"""The `wmm` command: one entry point, sub-commands implemented next to their code.

Each sub-command is a `module:function` that takes the remaining argv and returns an
exit code, so every entry point is importable and testable (`main()` -> `run(cfg)`).
"""

from __future__ import annotations

import importlib
import signal
import sys

# name -> (module:function, one-line help). `bench` and `service` take a target name.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("benchmarks.demo:main", "single-process closed-loop VDC demo on the pinocchio model"),
    "sim": ("plant_sim.cli:sim_main", "run the MuJoCo plant from a scenario file, print the real-time factor"),
    "service": ("services.commands.service:main", "run one node: plant | platform | arm | admittance"),
    "up": ("services.commands.up:up_main", "start every node (and the dashboard) as separate processes"),
    "down": ("services.commands.up:down_main", "stop a running set started by `wmm up`"),
    "status": ("services.commands.status:main", "list live nodes (zenoh liveliness) with their rates"),
    "stability": ("services.commands.stability:main", "closed loop with the virtual-stability checker (margins, VPFs)"),
    "bridge": ("services.commands.bridge:main", "robot bridge tools: `wmm bridge check` (conformance suite)"),
    "record": ("services.commands.record:record_main", "record every wmm key expression to MCAP (msgpack, zstd)"),
    "replay": ("services.commands.record:replay_main", "re-publish a recorded MCAP run (recorded speed or faster)"),
    "estop": ("services.commands.run:estop_main", "latch the plant's safe stop (wheels stopped, arm held)"),
    "reset": ("services.commands.run:reset_main", "release a latched safe stop (commands blend in over 50 ms)"),
    "pause": ("services.commands.run:pause_main", "freeze the clock master between ticks"),
    "resume": ("services.commands.run:resume_main", "continue after a pause"),
    "faults": ("services.commands.faults:main", "fault-injection suite (kills, drops, delays, fuzz, gains, churn)"),
    "experiment": ("services.commands.experiment:main", "Section V experiments: vdc | pid | asmc | nnsmc | ctc"),
    "report": ("services.commands.experiment:report_main", "every experiment with every controller -> one report"),
    "tune-baselines": ("services.commands.experiment:tune_main", "the baselines' bandwidth scan (docs/baselines.md)"),
    "router": ("services.commands.router:main", "zenoh router from a JSON5 config (nodes connect as clients)"),
    "replay-bridge": ("services.bridges.replay:main", "lockstep clock master replaying a recorded run"),
    "netem": ("services.bridges.netem:main", "relay adding delay, jitter and loss between two key prefixes"),
}
DASHBOARD = "dashboard.app:main"  # `wmm service dashboard`
BENCHES: dict[str, tuple[str, str]] = {
    "control": ("benchmarks.control:bench_control", "arm and platform VDC step cost beside pinocchio rnea"),
    "scaling": ("benchmarks.control:bench_scaling", "VDC step cost of serial chains, 3..48 DoF (linear fit)"),
    "plant": ("benchmarks.plant:bench_plant", "MuJoCo plant tick cost, ideal and roller wheels"),
    "loop": ("benchmarks.loop:bench_loop", "closed loop over zenoh: lockstep / realtime"),
}


def _usage() -> str:
    lines = ["usage: wmm <command> [args]", "", "commands:"]
    lines += [f"  {name:<9} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["  bench     benchmarks printing JSON: " + ", ".join(BENCHES)]
    lines += [f"    {name:<9} {text}" for name, (_, text) in BENCHES.items()]
    return "\n".join(lines)


def _call(target: str, argv: list[str]) -> int:
    # A background job of a non-interactive shell starts with SIGINT ignored; restore it, so
    # Ctrl-C (or `kill -INT`) ends the command even while it is still importing. Commands
    # install their own handlers once they run.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    module, func = target.split(":")
    name = module.rsplit(".", 1)[-1]
    try:
        return int(getattr(importlib.import_module(module), func)(argv) or 0)
    except KeyboardInterrupt:
        print(f"wmm: {name}: interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name == "bench":
        if not rest or rest[0] not in BENCHES:
            print(f"wmm bench: choose one of {', '.join(BENCHES)}", file=sys.stderr)
            return 2
        return _call(BENCHES[rest[0]][0], rest[1:])
    if name == "service" and rest[:1] == ["dashboard"]:  # a zenoh node with its own flags
        return _call(DASHBOARD, rest[1:])
    if name not in COMMANDS:
        print(f"wmm: unknown command {name!r}; valid: {', '.join([*COMMANDS, 'bench'])}", file=sys.stderr)
        return 2
    return _call(COMMANDS[name][0], rest)


if __name__ == "__main__":
    sys.exit(main())
