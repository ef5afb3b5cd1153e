"""`wmm service | up | down | status`: run nodes, start/stop a whole set, list live nodes.

    wmm service arm                         # one node, default endpoints (see below)
    wmm service plant+arm --listen tcp/127.0.0.1:7447
    wmm up                                  # every node in its own process, lockstep, forever
    wmm up --group plant,arm                # plant and arm in one process, the rest alone
    wmm status                              # live nodes (liveliness) with their rates
    wmm down                                # stop the set started by `wmm up` (pid file)

Default endpoints of `wmm service` (peer mode, loopback, multicast scouting off): the
process hosting the plant listens on tcp/127.0.0.1:7447; any other process listens on
tcp/127.0.0.1:0 and connects to it (gossip completes the mesh). `wmm up` gives process i
the port base+i and connects it to every lower one (explicit full mesh).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

DEFAULT_PORT = 7447
DASHBOARD_PORT = 8800  # HTTP (FastAPI); the viser scene listens on DASHBOARD_PORT + 1
LOOPBACK = "127.0.0.1"


def _endpoint(port: int) -> str:
    return f"tcp/{LOOPBACK}:{port}"


def add_session_args(p: argparse.ArgumentParser) -> None:
    """The shared zenoh flags (zenoh examples' --mode/--listen/--connect/--config)."""
    g = p.add_argument_group("zenoh")
    g.add_argument("--robot", default="default", help="robot name: keys live under wmm/<robot>/ (default: default)")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default="peer")
    g.add_argument("--listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    g.add_argument("--connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    g.add_argument("--zenoh-config", default=None, help="JSON5 zenoh config file (flags override it)")
    g.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument("--no-lowlatency", action="store_true",
                   help="zenoh's standard unicast transport (default in peer mode: the low-latency one)")


def session_config(args, default_listen: list[str] | None = None, default_connect: list[str] | None = None):
    from services.runtime import SessionConfig

    listen = args.listen or ([] if args.zenoh_config else (default_listen or []))
    connect = args.connect or ([] if args.zenoh_config else (default_connect or []))
    return SessionConfig(mode=args.zenoh_mode, listen=tuple(listen), connect=tuple(connect),
                         config_file=args.zenoh_config, multicast=args.multicast,
                         lowlatency=False if args.no_lowlatency else None)


# ---------------------------------------------------------------------------- wmm service

def add_schedule_arg(p: argparse.ArgumentParser) -> None:
    """`--schedule` (services.nodes.SCHEDULES), defaulting to NodeConfig's."""
    from services.nodes import SCHEDULES, NodeConfig

    p.add_argument("--schedule", choices=tuple(SCHEDULES), default=NodeConfig().schedule,
                   help="lockstep schedule: serial (every command answers state k before the plant steps k), "
                        "pipelined (velocity element and wheel velocity one tick late), delayed (also the arm "
                        "torque one tick late: a one-sample computation delay); default %(default)s")


def _service_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm service", description="run one node (or a group) of the WMM controller")
    p.add_argument("nodes", help="plant | platform | arm | admittance, or a group 'plant+arm' / 'plant,arm' / 'all'")
    add_session_args(p)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--scenario", default=None, help="scenario file (default plant_sim/scenarios/default.toml)")
    p.add_argument("--duration", type=float, default=None,
                   help="run length [s] (default: the scenario's; 0: forever)")
    add_schedule_arg(p)
    p.add_argument("--no-noise", action="store_true", help="plant without sensor noise")
    p.add_argument("--telemetry-hz", type=float, default=50.0, help="telemetry rate per node [Hz] (0: off)")
    p.add_argument("--expect", default="plant,platform,arm,admittance",
                   help="nodes that must be live before the plant starts")
    p.add_argument("--pace", type=float, default=None, help="lockstep: cap at this x real time")
    p.add_argument("--exit-at-end", action="store_true", help="stop every node when the plant's run ends")
    p.add_argument("--report", default=None, help="write a JSON report (timings, counters) here at exit")
    p.add_argument("--record", default=None, help="plant: save every state to this .npz at exit")
    p.add_argument("--stale", type=float, default=1.0, help="staleness watchdog limit per stream [s]")
    p.add_argument("--log-level", default="INFO")
    p.add_argument("--nice", type=int, default=0, help="raise this process's niceness (off-critical-path nodes)")
    p.add_argument("--node-factory", default=None,
                   help="module:function(name, NodeConfig, **kw) -> Node building the nodes (bridges, test doubles)")
    return p


# On a 2-CPU machine the critical chain plant -> arm shares one CPU (they never compute at
# the same time) and the nodes that answer in its shadow take the other. Measured with
# four processes in lockstep: 0.42x real time unpinned, 0.72-0.85x with this placement
# (and the keep-warm spinner of services.keepwarm).
DEFAULT_CPUS_2 = "plant:0,arm:0,platform:1,admittance:1"
PIN_PRIORITY = ("plant", "arm", "platform", "admittance")  # a group follows its first node here


def cpu_for(names: list[str], spec: str) -> int | None:
    """The one CPU a process hosting `names` is pinned to under `spec` (None: not pinned).

    A process always gets a single CPU: one that floats between two vCPUs lets both halt
    and wake cold. Measured, real time, all four nodes in one process, keep-warm on: 6364
    of 8000 plant slots overrun when free to move, 29-1627 when pinned.
    A group follows the CPU of its most critical node (plant, then arm, platform, admittance).
    """
    table: dict[str, int] = {}
    for item in spec.split(","):
        node, _, cpu = item.partition(":")
        if cpu.strip().isdigit():
            table[node.strip()] = int(cpu)
    for n in sorted(names, key=lambda x: PIN_PRIORITY.index(x) if x in PIN_PRIORITY else len(PIN_PRIORITY)):
        if n in table:
            return table[n]
    return None


def _pin_cpus(names: list[str]) -> None:
    """CPU affinity from WMM_CPUS, e.g. "plant:0,arm:0,platform:1,admittance:1".

    Unset on a 2-CPU machine: DEFAULT_CPUS_2; on larger machines the OS places the
    processes. WMM_CPUS=none disables pinning. Set before zenoh starts its threads, so
    every thread of the process inherits it.
    """
    spec = os.environ.get("WMM_CPUS")
    if spec is None:
        spec = DEFAULT_CPUS_2 if os.cpu_count() == 2 else ""
    if not spec or spec == "none":
        return
    cpu = cpu_for(names, spec)
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as e:
            print(f"wmm service: WMM_CPUS={spec!r} ignored: {e}", file=sys.stderr)


def service_main(argv: list[str]) -> int:
    """`wmm service <nodes>`: host the nodes until SIGINT/SIGTERM (or the run's end)."""
    if argv and argv[0] == "dashboard":  # the dashboard is a zenoh node with its own flags
        from dashboard.app import main as dashboard_main

        return int(dashboard_main(argv[1:]) or 0)
    stop = threading.Event()
    from services.runtime import install_signal_handlers

    install_signal_handlers(stop)
    args = _service_parser().parse_args(argv)
    from services.nodes import NodeConfig, make_node, parse_group, schedule_fields
    from services.runtime import HostConfig, ServiceHost, open_session, setup_logging

    names = parse_group(args.nodes)
    if args.nice:
        os.nice(args.nice)
    _pin_cpus(names)
    setup_logging("+".join(names), args.log_level)
    from services.cpu_latency import hold_cpu_latency
    from services.keepwarm import start_keep_warm

    latency_us = hold_cpu_latency()
    start_keep_warm(stop)
    import logging

    log = logging.getLogger("wmm.service")
    if "plant" in names:
        sc = session_config(args, [_endpoint(DEFAULT_PORT)], [])
    else:
        sc = session_config(args, [_endpoint(0)], [_endpoint(DEFAULT_PORT)])
    ncfg = NodeConfig(scenario=args.scenario, duration=args.duration, noise=False if args.no_noise else None,
                      **schedule_fields(args.schedule))
    factory = make_node
    if args.node_factory:
        import importlib

        mod, fn = args.node_factory.split(":")
        factory = getattr(importlib.import_module(mod), fn)
    nodes = []
    for n in names:
        if stop.is_set():
            return 0
        nodes.append(factory(n, ncfg, record=bool(args.record)) if n == "plant" else factory(n, ncfg))
    for n in nodes:
        if stop.is_set():
            return 0
        spent = n.warmup()
        if spent:
            log.info("warm-up", extra={"fields": {"node": n.name, "s": round(spent, 3)}})
    if stop.is_set():
        return 0
    hcfg = HostConfig(robot=args.robot, mode=args.mode, telemetry_hz=args.telemetry_hz,
                      expect=tuple(x for x in args.expect.split(",") if x), pace=args.pace,
                      exit_at_end=args.exit_at_end, report=args.report, record=args.record, stale_s=args.stale)
    session = open_session(sc)
    rc = 0
    host = None
    try:
        host = ServiceHost(nodes, session, hcfg)
        host.stop = stop
        log.info("serving", extra={"fields": {"listen": list(sc.listen), "connect": list(sc.connect),
                                              "zid": str(session.zid()), "cpu_latency_us": latency_us,
                                              "cpus": sorted(os.sched_getaffinity(0))}})
        rc = host.run()
    except Exception:
        log.exception("service failed")
        rc = 1
    finally:
        if host is not None:
            host.close()
        try:
            session.close()
        except Exception:
            pass
        log.info("stopped", extra={"fields": {"rc": rc}})
    return rc


# ---------------------------------------------------------------------------- wmm up


def default_pid_file(robot: str) -> Path:
    return Path(tempfile.gettempdir()) / f"wmm-{robot}.json"


def _up_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm up", description="start every node as separate processes")
    p.add_argument("--group", action="append", default=[],
                   help="nodes to co-locate in one process, e.g. --group plant,arm (repeatable)")
    p.add_argument("--topology", default=None, help="full grouping: separate | all | 'plant+arm,platform,admittance'")
    p.add_argument("--robot", default="default")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--scenario", default=None)
    p.add_argument("--duration", type=float, default=0.0, help="run length [s] (default 0: forever)")
    p.add_argument("--pace", type=float, default=1.0, help="lockstep: cap at this x real time (0: unpaced)")
    p.add_argument("--port-base", type=int, default=DEFAULT_PORT, help="process i listens on port base+i")
    p.add_argument("--pid-file", default=None)
    p.add_argument("--telemetry-hz", type=float, default=50.0)
    add_schedule_arg(p)
    p.add_argument("--exit-at-end", action="store_true")
    p.add_argument("--report-dir", default=None, help="each process writes <dir>/<group>.json at exit")
    p.add_argument("--record", default=None, help="plant states .npz path")
    p.add_argument("--quiet", action="store_true", help="children log warnings only")
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument("--dashboard-port", type=int, default=DASHBOARD_PORT,
                   help="dashboard HTTP port (the 3-D scene uses the next one); default %(default)s")
    return p


def topology_groups(topology: str | None, groups: list[str]) -> list[list[str]]:
    from services.nodes import NODE_NAMES, parse_group, parse_topology

    if topology:
        return parse_topology(topology)
    out = [parse_group(g) for g in groups]
    placed = {n for g in out for n in g}
    dup = [n for g in out for n in g]
    if len(dup) != len(placed):
        raise ValueError(f"a node appears in two groups: {dup}")
    return out + [[n] for n in NODE_NAMES if n not in placed]


def spawn_set(groups: list[list[str]], port_base: int, extra: list[str], robot: str,
              report_dir: str | None = None, record: str | None = None, env: dict | None = None,
              stdout=None, stderr=None, nice_off_path: int = 0) -> list[dict]:
    """Start one `wmm service` process per group on an explicit loopback mesh."""
    children = []
    for i, g in enumerate(groups):
        name = "+".join(g)
        cmd = [sys.executable, "-m", "services.cli", "service", name, "--robot", robot,
               "--listen", _endpoint(port_base + i)]
        for j in range(i):
            cmd += ["--connect", _endpoint(port_base + j)]
        cmd += extra
        if nice_off_path and "plant" not in g and "arm" not in g:
            cmd += ["--nice", str(nice_off_path)]
        if report_dir:
            cmd += ["--report", str(Path(report_dir) / f"{name}.json")]
        if record and "plant" in g:
            cmd += ["--record", record]
        proc = subprocess.Popen(cmd, env=env, stdout=stdout, stderr=stderr)
        children.append({"pid": proc.pid, "nodes": g, "listen": _endpoint(port_base + i), "proc": proc})
    return children


def stop_set(children: list[dict], timeout: float = 4.0) -> None:
    """SIGTERM every child still running, wait, SIGKILL the rest (only our own pids)."""
    for c in children:
        if c["proc"].poll() is None:
            try:
                c["proc"].send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    for c in children:
        left = max(0.0, deadline - time.monotonic())
        try:
            c["proc"].wait(timeout=left)
        except subprocess.TimeoutExpired:
            c["proc"].kill()
            c["proc"].wait(timeout=1.0)


def _track_monitor(robot: str, endpoints: list[str], stop: threading.Event, every_s: float = 2.0) -> None:
    """Print the platform's tracking errors (its telemetry) every `every_s` seconds."""
    from services import keys
    from services.messages import MessageError, Telemetry, decode
    from services.runtime import SessionConfig, open_session

    last = {"wall": 0.0}

    def on_tel(sample) -> None:
        now = time.monotonic()
        if now - last["wall"] < every_s:
            return
        try:
            m = decode(sample.payload.to_bytes(), Telemetry)
        except MessageError:
            return
        last["wall"] = now
        a = m.arrays
        parts = [f"t = {m.t:7.2f} s"]
        if "e_q" in a:
            parts.append(f"max|q_d - q| = {np.abs(a['e_q']).max():.2e} rad")
        if "e_ee" in a:
            parts.append(f"|x_d - x_ee| = {1e3 * np.linalg.norm(a['e_ee']):.3f} mm")
        if "e_pose" in a:
            parts.append(f"platform |e_xy| = {1e3 * np.linalg.norm(a['e_pose'][:2]):.3f} mm")
        if "step_us" in a:
            parts.append(f"platform step {a['step_us'][0]:.0f} us")
        print("  " + "   ".join(parts), flush=True)

    session, err = None, None
    for _ in range(60):  # the plant may still be starting
        try:
            # a peer of the mesh (like `wmm status`): same transport, no routing through the plant
            session = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=tuple(endpoints),
                                                 connect_timeout_ms=1000))
            break
        except Exception as e:  # the monitor is optional; the nodes keep running
            err = e
            if stop.wait(0.5):
                return
    if session is None:
        print(f"wmm up: tracking monitor unavailable: {err}", file=sys.stderr)
        return
    sub = session.declare_subscriber(keys.telemetry(robot, "platform"), on_tel)
    stop.wait()
    sub.undeclare()
    session.close()


def up_main(argv: list[str]) -> int:
    """`wmm up`: start the set, print what runs where, stop everything on Ctrl-C."""
    args = _up_parser().parse_args(argv)
    stop = threading.Event()
    got: list[int] = []

    def handler(signum, frame):  # noqa: ARG001
        got.append(signum)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    try:
        groups = topology_groups(args.topology, args.group)
    except ValueError as e:
        print(f"wmm up: {e}", file=sys.stderr)
        return 2
    extra = ["--mode", args.mode, "--telemetry-hz", str(args.telemetry_hz), "--duration", str(args.duration)]
    if args.scenario:
        extra += ["--scenario", args.scenario]
    if args.pace and args.mode == "lockstep":
        extra += ["--pace", str(args.pace)]
    extra += ["--schedule", args.schedule]
    if args.exit_at_end:
        extra.append("--exit-at-end")
    if args.quiet:
        extra += ["--log-level", "WARNING"]
    children = spawn_set(groups, args.port_base, extra, args.robot, args.report_dir, args.record)
    if not args.no_dashboard:
        cmd = [sys.executable, "-m", "services.cli", "service", "dashboard", "--robot", args.robot,
               "--http-port", str(args.dashboard_port), "--viser-port", str(args.dashboard_port + 1)]
        for c in children:
            cmd += ["--connect", c["listen"]]
        proc = subprocess.Popen(cmd)
        children.append({"pid": proc.pid, "nodes": ["dashboard"], "listen": "", "proc": proc,
                         "url": f"http://{LOOPBACK}:{args.dashboard_port}/"})
    pid_file = Path(args.pid_file) if args.pid_file else default_pid_file(args.robot)
    info = {"pid": os.getpid(), "pgid": os.getpgid(0), "robot": args.robot, "mode": args.mode,
            "connect": _endpoint(args.port_base),
            "children": [{k: v for k, v in c.items() if k != "proc"} for c in children]}
    try:
        pid_file.write_text(json.dumps(info, indent=1))
    except OSError as e:
        print(f"wmm up: cannot write pid file {pid_file}: {e}", file=sys.stderr)
    print(f"wmm up: robot {args.robot!r}, mode {args.mode}, peer mode on loopback, no router; pid file {pid_file}")
    print(f"  {'pid':>7}  {'listen':<22}  nodes")
    for c in children:
        print(f"  {c['pid']:>7}  {c['listen']:<22}  {'+'.join(c['nodes'])}")
    for c in children:
        if "url" in c:
            print(f"  dashboard: {c['url']}")
    print("  Ctrl-C (or `wmm down`) stops them all", flush=True)
    if not args.quiet:
        threading.Thread(target=_track_monitor, args=(args.robot, [c["listen"] for c in children if c["listen"]], stop),
                         daemon=True).start()
    rc = 0
    try:
        while not stop.is_set():
            stop.wait(0.2)
            codes = [c["proc"].poll() for c in children]
            if all(x is not None for x in codes):
                rc = 0 if all(x == 0 for x in codes) else 1
                break
            failed = [c for c, x in zip(children, codes, strict=True) if x not in (None, 0)]
            if failed:
                print(f"wmm up: {'+'.join(failed[0]['nodes'])} exited with {failed[0]['proc'].returncode}; stopping",
                      file=sys.stderr)
                rc = 1
                break
    finally:
        stop_set(children, timeout=4.0)
        try:
            if pid_file.exists() and json.loads(pid_file.read_text()).get("pid") == os.getpid():
                pid_file.unlink()
        except (OSError, ValueError):
            pass
    return rc


# ---------------------------------------------------------------------------- wmm down


def _is_ours(pid: int) -> bool:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return False
    return b"services" in cmd or b"wmm" in cmd


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def down_main(argv: list[str]) -> int:
    """`wmm down`: stop the set recorded in the pid file of `wmm up`."""
    p = argparse.ArgumentParser(prog="wmm down")
    p.add_argument("--robot", default="default")
    p.add_argument("--pid-file", default=None)
    p.add_argument("--timeout", type=float, default=5.0)
    args = p.parse_args(argv)
    pid_file = Path(args.pid_file) if args.pid_file else default_pid_file(args.robot)
    try:
        info = json.loads(pid_file.read_text())
    except (OSError, ValueError):
        print(f"wmm down: no running set (no pid file {pid_file})", file=sys.stderr)
        return 1
    pids = [info["pid"]] + [c["pid"] for c in info.get("children", [])]
    pids = [x for x in pids if _alive(x) and _is_ours(x)]
    if info["pid"] in pids:
        os.kill(info["pid"], signal.SIGTERM)
    else:
        for x in pids:
            os.kill(x, signal.SIGTERM)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and any(_alive(x) for x in pids):
        time.sleep(0.05)
    left = [x for x in pids if _alive(x) and _is_ours(x)]
    for x in left:
        os.kill(x, signal.SIGKILL)
    try:
        pid_file.unlink()
    except OSError:
        pass
    print(f"wmm down: stopped {len(pids)} process(es)" + (f", killed {left}" if left else ""))
    return 0


# ---------------------------------------------------------------------------- wmm status


def status_main(argv: list[str]) -> int:
    """`wmm status`: live nodes (liveliness tokens) with their rates (status queryables)."""
    p = argparse.ArgumentParser(prog="wmm status")
    add_session_args(p)
    p.add_argument("--pid-file", default=None)
    p.add_argument("--json", action="store_true")
    p.add_argument("--timeout", type=float, default=1.0)
    args = p.parse_args(argv)
    connect = args.connect
    if not connect and not args.zenoh_config:
        pid_file = Path(args.pid_file) if args.pid_file else default_pid_file(args.robot)
        try:
            info = json.loads(pid_file.read_text())
            connect = [c["listen"] for c in info.get("children", []) if c.get("listen")] or [info["connect"]]
        except (OSError, ValueError, KeyError):
            connect = [_endpoint(DEFAULT_PORT)]
    args.connect = connect
    import dataclasses

    from services import keys
    from services.messages import MessageError, NodeStatus, decode
    from services.runtime import live_nodes, open_session

    # bounded: a node that is still starting (not yet listening) must not hang `wmm status`
    sc = dataclasses.replace(session_config(args, [_endpoint(0)], connect), connect_timeout_ms=1000)
    session = open_session(sc)
    try:
        names: list[str] = []
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            names = live_nodes(session, args.robot, timeout=0.3)
            if names:
                break
            time.sleep(0.05)
        stats: dict[str, NodeStatus] = {}
        for r in session.get(keys.status(args.robot, "*"), timeout=args.timeout):
            if r.ok is None:
                continue
            try:
                m = decode(r.ok.payload.to_bytes(), NodeStatus)
            except MessageError:
                continue
            stats[m.node] = m
    finally:
        session.close()
    if args.json:
        print(json.dumps({n: ({"rate_hz": stats[n].rate_hz, "pid": stats[n].pid, "mode": stats[n].mode,
                               **stats[n].counters} if n in stats else {}) for n in names}))
    else:
        print(f"robot {args.robot!r}: {len(names)} live node(s)")
        print(f"  {'node':<11} {'pid':>7}  {'mode':<9} {'rate_hz':>8} {'tick':>9} {'bad':>5}")
        for n in names:
            s = stats.get(n)
            if s is None:
                print(f"  {n:<11} {'?':>7}")
            else:
                print(f"  {n:<11} {s.pid:>7}  {s.mode:<9} {s.rate_hz:>8.1f} {s.counters.get('tick', 0):>9} "
                      f"{s.counters.get('bad_messages', 0):>5}")
    return 0 if names else 1
