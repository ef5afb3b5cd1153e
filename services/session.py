"""The zenoh session: configuration and opening, and presence (liveliness) queries.

Every process of the project (nodes, CLI clients, the dashboard, tests) opens its
session through `open_session(SessionConfig(...))`, so the defaults (peer mode, loopback,
multicast scouting off) are set in one place.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import zenoh

from services import keys
from services.messages import MessageError, NodeStatus, decode
from services.safe_stop import PLANT


@dataclass(frozen=True)
class SessionConfig:
    """How to open the zenoh session.

    Attributes:
        mode: "peer" (default), "client" (through a router) or "router".
        listen: endpoints to listen on, e.g. ["tcp/127.0.0.1:7447"].
        connect: endpoints to connect to.
        config_file: a JSON5 zenoh config file; the fields above override it only when set.
        multicast: multicast scouting (off by default: explicit endpoints on loopback).
        lowlatency: zenoh's low-latency unicast transport; None: on in peer mode without a
            config file (the embedded mesh), off otherwise. Both ends of a link must agree.
        connect_timeout_ms: how long `open` waits for every connect endpoint (None: zenoh's
            default, forever for peers); tools that only look (`wmm status`) bound it.
        gossip: gossip scouting (peers tell each other about peers). None: zenoh's default
            (on), which `wmm service` with default endpoints needs to complete the mesh.
            Off for `wmm up`'s explicit full mesh and for observers: a peer joining or leaving
            a gossiping mesh can deadlock zenoh 1.10.2 (zenoh issue 2581), docs/services.md.
        ingress_hz: (key expression, rate [Hz]) pairs this session receives at most at that
            rate: zenoh's ingress downsampling drops the rest before any callback runs. For
            observers of the 1 kHz streams (the dashboard); never for a control node. It
            replaces a `downsampling` section of the config file.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    multicast: bool = False
    lowlatency: bool | None = None
    connect_timeout_ms: int | None = None
    gossip: bool | None = None
    ingress_hz: tuple[tuple[str, float], ...] = ()


def add_session_args(p: argparse.ArgumentParser) -> None:
    """The shared zenoh flags (zenoh examples' --mode/--listen/--connect/--config)."""
    g = p.add_argument_group("zenoh")
    g.add_argument("--robot", default="default", help="robot name: keys live under wmm/<robot>/ (default: default)")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default="peer",
                   help="peer (default: the loopback mesh), client (through a router: wmm router), or router")
    g.add_argument("--listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    g.add_argument("--connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    g.add_argument("--zenoh-config", "--config", dest="zenoh_config", default=None,
                   help="JSON5 zenoh config file (deploy/*.json5; flags override it)")
    g.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument("--no-lowlatency", action="store_true",
                   help="zenoh's standard unicast transport (default in peer mode: the low-latency one)")
    g.add_argument("--no-gossip", action="store_true",
                   help="gossip scouting off: every peer this process needs is in --connect (wmm up's full mesh)")


def session_config(args: argparse.Namespace, default_listen: list[str] | None = None,
                   default_connect: list[str] | None = None, connect_timeout_ms: int | None = None,
                   gossip: bool | None = None) -> SessionConfig:
    listen = args.listen or ([] if args.zenoh_config else (default_listen or []))
    connect = args.connect or ([] if args.zenoh_config else (default_connect or []))
    if args.no_gossip:
        gossip = False
    return SessionConfig(mode=args.zenoh_mode, listen=tuple(listen), connect=tuple(connect),
                         config_file=args.zenoh_config, multicast=args.multicast,
                         lowlatency=False if args.no_lowlatency else None, connect_timeout_ms=connect_timeout_ms,
                         gossip=gossip)


def zenoh_config(sc: SessionConfig) -> zenoh.Config:
    """Build a zenoh.Config (file first, then explicit overrides)."""
    conf = zenoh.Config.from_file(sc.config_file) if sc.config_file else zenoh.Config()
    if not sc.config_file or sc.mode != "peer":
        conf.insert_json5("mode", json.dumps(sc.mode))
    if sc.listen or not sc.config_file:
        conf.insert_json5("listen/endpoints", json.dumps(list(sc.listen) or ["tcp/127.0.0.1:0"]))
    if sc.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(sc.connect)))
    if sc.connect_timeout_ms is not None:
        conf.insert_json5("connect/timeout_ms", json.dumps(int(sc.connect_timeout_ms)))
    if not sc.config_file or sc.multicast:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(sc.multicast)))
    if sc.gossip is not None:
        conf.insert_json5("scouting/gossip/enabled", json.dumps(bool(sc.gossip)))
    if sc.ingress_hz:
        rules = [{"key_expr": k, "freq": float(hz)} for k, hz in sc.ingress_hz]
        conf.insert_json5("downsampling", json.dumps([{"flows": ["ingress"], "messages": ["put"], "rules": rules}]))
    low = sc.lowlatency if sc.lowlatency is not None else (sc.mode == "peer" and not sc.config_file)
    if low:
        # zenoh's low-latency unicast transport: no TX pipeline thread, no QoS lanes.
        # Measured ping-pong between two processes: CPU per round trip 168 -> 114 us per
        # side, RTT p50 280 -> 200 us. Both ends of a link must agree on it: on by default
        # for the embedded peer mesh only (a router's clients and config files choose).
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


def open_session(sc: SessionConfig) -> zenoh.Session:
    return zenoh.open(zenoh_config(sc))


def wait_connected(session: zenoh.Session, peers: int, timeout: float = 1.0) -> int:
    """Wait until `session` has `peers` connected peers (bounded); returns how many it has.

    `zenoh.open` returns once its connect endpoints are dialled or its connect timeout ran
    out; on a loaded host a link can come up later, and a liveliness query sent before it
    misses that process's nodes (measured: 1 observer join in 500 saw 3 of the 4 nodes)."""
    deadline = time.monotonic() + timeout
    while True:
        n = len(session.info.peers_zid())
        if n >= peers or time.monotonic() >= deadline:
            return n
        time.sleep(0.01)


def plant_status(session: zenoh.Session, robot: str, timeout: float = 1.0) -> dict | None:
    """The clock master's status counters (tick, paused, estop_latched, latched_at...), or
    None when no reply decodes (a reply that does not is skipped)."""
    for r in session.get(keys.status(robot, PLANT), timeout=timeout):
        if r.ok is None:
            continue
        try:
            return dict(decode(r.ok.payload.to_bytes(), NodeStatus).counters)
        except MessageError:
            continue
    return None


def live_nodes(session: zenoh.Session, robot: str, timeout: float = 0.5) -> list[str]:
    """Names of nodes whose liveliness token is visible."""
    names = []
    for r in session.liveliness().get(keys.alive(robot, "*"), timeout=timeout):
        if r.ok is not None:
            names.append(str(r.ok.key_expr).rsplit("/", 1)[-1])
    return sorted(set(names))


