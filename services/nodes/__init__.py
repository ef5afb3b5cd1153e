"""The nodes, one per file, each a plain object with `ports`, `outputs` and `step`.

`make_node` imports a node's module only when it is built, so a process hosting the
controllers never imports the simulator (`plant.py` is the only node that does).
"""

from __future__ import annotations

import importlib
from typing import Any

from services.nodes.base import DEFAULT_CONFIG, DT, SCHEDULES, Node, NodeConfig, Port, schedule_fields

__all__ = ["DEFAULT_CONFIG", "DT", "NODE_NAMES", "SCHEDULES", "Node", "NodeConfig", "Port", "make_node",
           "node_class", "parse_group", "parse_topology", "schedule_fields"]

# name -> "module:Class" (imported on demand)
NODE_CLASSES: dict[str, str] = {
    "plant": "services.nodes.plant:PlantNode",
    "platform": "services.nodes.platform:PlatformNode",
    "arm": "services.nodes.arm:ArmNode",
    "admittance": "services.nodes.admittance:AdmittanceNode",
}
NODE_NAMES = tuple(NODE_CLASSES)


def node_class(name: str) -> type[Node]:
    """The class of node `name` (an unknown name lists the valid ones)."""
    if name not in NODE_CLASSES:
        raise ValueError(f"unknown node {name!r}; valid: {', '.join(NODE_CLASSES)}")
    module, cls = NODE_CLASSES[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_node(name: str, cfg: NodeConfig = DEFAULT_CONFIG, **kwargs: Any) -> Node:
    """Build a node by name (an unknown name lists the valid ones)."""
    return node_class(name)(cfg, **kwargs)


def parse_group(text: str) -> list[str]:
    """'plant+arm' or 'plant,arm' -> ['plant', 'arm'] (validated)."""
    names = [n.strip() for n in text.replace("+", ",").split(",") if n.strip()]
    if names == ["all"]:
        return list(NODE_NAMES)
    for n in names:
        if n not in NODE_CLASSES:
            raise ValueError(f"unknown node {n!r}; valid: {', '.join(NODE_CLASSES)} (or 'all')")
    if not names:
        raise ValueError(f"no node named; valid: {', '.join(NODE_CLASSES)} (or 'all')")
    return names


def parse_topology(text: str) -> list[list[str]]:
    """Process groups: 'separate' | 'all' | 'plant+arm+platform,admittance' (',' separates
    processes, '+' joins nodes in one process). Every node must appear exactly once."""
    if text == "separate":
        groups = [[n] for n in NODE_NAMES]
    elif text == "all":
        groups = [list(NODE_NAMES)]
    else:
        groups = [parse_group(g) for g in text.split(",") if g.strip()]
    seen = [n for g in groups for n in g]
    if sorted(seen) != sorted(NODE_NAMES):
        raise ValueError(f"topology {text!r} must place each of {', '.join(NODE_NAMES)} exactly once; got {seen}")
    return groups
