"""The zenoh session: configuration and opening, and presence (liveliness) queries.

Every process of the project (nodes, CLI clients, the dashboard, tests) opens its
session through `open_session(SessionConfig(...))`, so the defaults (peer mode, loopback,
multicast scouting off) are set in one place.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import zenoh

from services import keys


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
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    multicast: bool = False
    lowlatency: bool | None = None
    connect_timeout_ms: int | None = None
    gossip: bool | None = None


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


def live_nodes(session: zenoh.Session, robot: str, timeout: float = 0.5) -> list[str]:
    """Names of nodes whose liveliness token is visible."""
    names = []
    for r in session.liveliness().get(keys.alive(robot, "*"), timeout=timeout):
        if r.ok is not None:
            names.append(str(r.ok.key_expr).rsplit("/", 1)[-1])
    return sorted(set(names))


