"""`wmm service <nodes>`: host one node or a group of nodes in this process.

    wmm service arm                         # one node, default endpoints (see below)
    wmm service plant+arm --listen tcp/127.0.0.1:7447
    wmm service dashboard                   # the dashboard node (dashboard.app, its own flags)

Default endpoints (peer mode, loopback, multicast scouting off): the process hosting the
plant listens on tcp/127.0.0.1:7447; any other process listens on tcp/127.0.0.1:0 and
connects to it (gossip completes the mesh).
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
import threading
from pathlib import Path

import scenarios
from services.commands.common import add_run_args, add_session_args, session_config
from services.cpu import hold_cpu_latency, pin_cpus, start_keep_warm
from services.faultinject import Faults
from services.host import HostConfig, ServiceHost
from services.launch import DEFAULT_PORT, endpoint
from services.logs import install_signal_handlers, setup_logging
from services.nodes import NodeConfig, make_node, parse_group, schedule_fields
from services.persist import EstimateStore
from services.session import open_session
from vdc_core.run_config import ConfigError, load_run_config

log = logging.getLogger("wmm.service")

RESTART_EXIT = 75  # a restart was requested on ctl/run: the supervisor starts the set again
RESTART_FILE = "restart.json"  # in --state-dir: the trajectory the restarted set runs


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm service", description="run one node (or a group) of the WMM controller")
    p.add_argument("nodes", help="plant | platform | arm | admittance | dashboard, or a group 'plant+arm' / 'all'")
    add_session_args(p)
    add_run_args(p)
    p.add_argument("--expect", default="plant,platform,arm,admittance",
                   help="nodes that must be live before the plant starts")
    p.add_argument("--report", default=None, help="write a JSON report (timings, counters) here at exit")
    p.add_argument("--record", default=None, help="plant: save every state to this .npz at exit")
    p.add_argument("--state-dir", default=None,
                   help="keep the controllers' estimates here (saved once a second, loaded at start)")
    p.add_argument("--nice", type=int, default=0, help="raise this process's niceness (off-critical-path nodes)")
    p.add_argument("--node-factory", default=None,
                   help="module:function(name, NodeConfig, **kw) -> Node building the nodes (bridges, test doubles)")
    return p


def _factory(spec: str | None):
    """`module:function` building the nodes (None: services.nodes.make_node)."""
    if not spec:
        return make_node
    mod, _, fn = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError, ValueError) as e:
        raise ValueError(f"--node-factory {spec!r}: {e}") from None


def _check_scenario(name: str | None, with_plant: bool) -> None:
    """The scenario resolves and loads (the plant's sections too when the plant runs here)."""
    try:
        path = scenarios.resolve(name)
        load_run_config(path)
        if with_plant:
            importlib.import_module("plant_sim.scenario").load_scenario(path)
    except (FileNotFoundError, ConfigError) as e:
        raise ValueError(str(e)) from None


def main(argv: list[str]) -> int:
    """Host the nodes until SIGINT/SIGTERM (or the run's end)."""
    stop = threading.Event()
    install_signal_handlers(stop)
    args = parser().parse_args(argv)
    try:
        names = parse_group(args.nodes)
        factory = _factory(args.node_factory)
        if not args.node_factory:
            _check_scenario(args.scenario, "plant" in names)
        Faults.from_env()  # a malformed WMM_FAULTS is refused before anything starts
    except ValueError as e:
        print(f"wmm service: {e}", file=sys.stderr)
        return 2
    if args.nice:
        os.nice(args.nice)
    pin_cpus(names)
    setup_logging("+".join(names), args.log_level)
    latency_us = hold_cpu_latency()
    start_keep_warm(stop)
    if "plant" in names:
        sc = session_config(args, [endpoint(DEFAULT_PORT)], [])
    else:
        sc = session_config(args, [endpoint(0)], [endpoint(DEFAULT_PORT)])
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
    hcfg = HostConfig(robot=args.robot, mode=args.mode, telemetry_hz=args.telemetry_hz,
                      expect=tuple(x for x in args.expect.split(",") if x), pace=args.pace or None,
                      exit_at_end=args.exit_at_end, report=args.report, record=args.record, stale_s=args.stale,
                      state_dir=args.state_dir)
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
