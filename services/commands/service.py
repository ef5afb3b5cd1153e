"""`wmm service <nodes>`: host one node or a group of nodes in this process.

    wmm service arm                         # one node, default endpoints (see below)
    wmm service plant+arm --listen tcp/127.0.0.1:7447
    wmm service dashboard                   # the dashboard node (dashboard.app, its own flags)

Default endpoints (peer mode, loopback, multicast scouting off): the process hosting the
plant listens on tcp/127.0.0.1:7447; any other process listens on tcp/127.0.0.1:0 and
connects to it (gossip completes the mesh).
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import sys
import threading
from dataclasses import replace
from pathlib import Path

from services.commands.common import (
    BadInput,
    Parser,
    add_run_args,
    add_session_args,
    apply_cpu_priority,
    check_scenario,
    check_zenoh_config,
    cpu_priority,
    deprecated_alias,
    one_line_errors,
    open_checked,
    record_kind,
    session_config,
)
from services.cpu import freeze_heap, hold_cpu_latency, pin_cpus, start_keep_warm
from services.host import HostConfig, ServiceHost, fault_injection
from services.launch import DEFAULT_PORT, endpoint
from services.logs import install_signal_handlers, setup_logging
from services.nodes import NodeConfig, make_node, parse_group, schedule_fields
from services.persist import EstimateStore

log = logging.getLogger("wmm.service")

RESTART_EXIT = 75  # a restart was requested on ctl/run: the supervisor starts the set again
RESTART_FILE = "restart.json"  # in --state-dir: the trajectory the restarted set runs
# A zenoh config's connect/timeout_ms -1 (deploy/zenoh-client.json5: "keep retrying until the
# router is up") would wait for ever, silently; `wmm service` gives up after this long instead,
# with one line and exit 2 (a supervisor starts it again), unless --connect-timeout -1.
CONNECT_BOUND_S = 30.0


def parser() -> Parser:
    p = Parser(prog="wmm service", description="run one node (or a group) of the WMM controller")
    p.add_argument("nodes", help="plant | platform | arm | admittance | dashboard, or a group 'plant+arm' / 'all'")
    add_session_args(p)
    add_run_args(p)
    p.add_argument("--expect", default="plant,platform,arm,admittance",
                   help="nodes that must be live before the plant starts")
    p.add_argument("--report", default=None, help="write a JSON report (timings, counters) here at exit")
    p.add_argument("--record", default=None, metavar="FILE.npz",
                   help="plant: save every state to this file at exit (numpy .npz, what wmm replay-bridge reads); "
                        "every message as MCAP: wmm record --out FILE.mcap, or wmm up --record FILE.mcap")
    p.add_argument("--state-dir", default=None,
                   help="keep the controllers' estimates here (saved once a second, loaded at start)")
    p.add_argument("--cpu-priority", type=cpu_priority, default="normal",
                   help="this process's CPU priority: normal (default), idle (SCHED_IDLE), or a niceness 0..19 "
                        "(off-critical-path nodes; the same values as wmm service dashboard's)")
    deprecated_alias(p, "--nice", "--cpu-priority", type=cpu_priority)
    p.add_argument("--node-factory", default=None,
                   help="module:function(name, NodeConfig, **kw) -> Node building the nodes (bridges, test doubles)")
    p.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="give up joining the mesh after S seconds: one line, exit 2 (-1: retry for ever). "
                        "Default: zenoh's, or the config file's connect/timeout_ms, where -1 (for ever, "
                        f"deploy/zenoh-client.json5) is bounded to {CONNECT_BOUND_S:g} s")
    return p


def connect_timeout_ms(sc, flag: float | None) -> int | None:
    """connect/timeout_ms for `open`: the flag's; else a config file's -1 (for ever) bounded
    to CONNECT_BOUND_S; else None (zenoh's: a peer retries in the background, a client
    fails at once)."""
    if flag is not None:
        return -1 if flag < 0 else int(round(flag * 1000))
    if not sc.config_file:
        return None
    from services.session import zenoh_config

    try:
        raw = json.loads(zenoh_config(sc).get_json("connect/timeout_ms"))
    except Exception:  # a config that does not load: open_checked says why
        return None
    if isinstance(raw, dict):  # per mode: {router: ..., peer: ..., client: ...}
        raw = raw.get(sc.mode)
    return int(CONNECT_BOUND_S * 1000) if isinstance(raw, int | float) and raw < 0 else None


def _factory(spec: str | None):
    """`module:function` building the nodes (None: services.nodes.make_node)."""
    if not spec:
        return make_node
    mod, _, fn = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError, ValueError) as e:
        raise ValueError(f"--node-factory {spec!r}: {e}") from None


@one_line_errors("wmm service")
def main(argv: list[str]) -> int:
    """Host the nodes until SIGINT/SIGTERM (or the run's end)."""
    stop = threading.Event()
    install_signal_handlers(stop)
    args = parser().parse_args(argv)
    try:
        names = parse_group(args.nodes)
        factory = _factory(args.node_factory)
        if not args.node_factory:
            check_scenario(args.scenario, plant="plant" in names)
        if (fi := fault_injection()) is not None:
            fi.Faults.from_env()  # a malformed WMM_FAULTS is refused before anything starts
        record_kind(args.record, (".npz",), "; every message as MCAP: wmm record --out FILE.mcap beside it, "
                                            "or wmm up --record FILE.mcap")
    except ValueError as e:
        print(f"wmm service: {e}", file=sys.stderr)
        return 2
    if "plant" in names:
        sc = session_config(args, [endpoint(DEFAULT_PORT)], [])
    else:
        sc = session_config(args, [endpoint(0)], [endpoint(DEFAULT_PORT)])
    check_zenoh_config(sc)  # a config file that does not load: one line before any node is built
    sc = replace(sc, connect_timeout_ms=connect_timeout_ms(sc, args.connect_timeout))
    apply_cpu_priority(args.cpu_priority)
    pin_cpus(names)
    setup_logging("+".join(names), args.log_level)
    latency_us = hold_cpu_latency()
    start_keep_warm(stop)
    ncfg = NodeConfig(scenario=args.scenario, duration=args.duration, noise=False if args.no_noise else None,
                      trajectory=args.trajectory, **schedule_fields(args.schedule))
    nodes = []
    for n in names:
        if stop.is_set():
            return 0
        nodes.append(factory(n, ncfg, record=bool(args.record)) if n == "plant" else factory(n, ncfg))
    for n in nodes:
        if stop.is_set():
            return 0
        if args.state_dir and n.controller is not None:
            EstimateStore(args.state_dir, n.name).load_into(n.controller)
        spent = n.warmup()
        if spent:
            log.info("warm-up", extra={"fields": {"node": n.name, "s": round(spent, 3)}})
    if stop.is_set():
        return 0
    log.info("heap frozen", extra={"fields": freeze_heap()})  # after the warm-up: no full collection stalls the loop
    hcfg = HostConfig(robot=args.robot, mode=args.mode, telemetry_hz=args.telemetry_hz,
                      expect=tuple(x for x in args.expect.split(",") if x), pace=args.pace or None,
                      exit_at_end=args.exit_at_end, report=args.report, record=args.record, stale_s=args.stale,
                      state_dir=args.state_dir)
    try:
        session = open_checked(sc)
    except BadInput as e:
        bounded = args.connect_timeout is None and sc.connect_timeout_ms is not None
        raise BadInput(f"{e}" + (f" (gave up after {CONNECT_BOUND_S:g} s; --connect-timeout -1 retries for ever)"
                                 if bounded else "")) from None
    rc = 0
    host = None
    try:
        host = ServiceHost(nodes, session, hcfg, stop=stop)
        log.info("serving", extra={"fields": {"listen": list(sc.listen), "connect": list(sc.connect),
                                              "zid": str(session.zid()), "cpu_latency_us": latency_us,
                                              "cpus": sorted(os.sched_getaffinity(0))}})
        rc = host.run()
        if host.restart is not None:  # the supervisor restarts the set (services.commands.up)
            if args.state_dir:
                Path(args.state_dir, RESTART_FILE).write_text(json.dumps({"trajectory": host.restart}))
            rc = RESTART_EXIT
    except Exception:
        log.exception("service failed")
        rc = 1
    finally:
        if host is not None:
            host.close()
        try:
            session.close()
        except Exception:  # zenoh may already be closed by a signal
            pass
        log.info("stopped", extra={"fields": {"rc": rc}})
    return rc
