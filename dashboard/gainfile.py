"""Gain sets as scenario-compatible TOML: one ``[gains.<node>]`` table per node.

The same tables a scenario file carries (plant_sim/scenarios/payload.toml ``[gains]``), so
a set saved from the dashboard can be pasted into a scenario or loaded back.
"""

from __future__ import annotations

import math
import re
import tomllib

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(name: str) -> str:
    return name if _BARE_KEY.match(name) else '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _value(v: object) -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float, list, tuple)):
        raise ValueError(f"gain value {v!r} is not a number or a list of numbers")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"gain value {v!r} is not finite")
    return repr(f)


def dumps(gains: dict[str, dict[str, object]]) -> str:
    """TOML text with a ``[gains.<node>]`` table per node (numbers and lists of numbers)."""
    lines = ["# gain set saved by the wmm dashboard; scenario-compatible [gains.<node>] tables"]
    for node in sorted(gains):
        lines += ["", f"[gains.{_key(node)}]"]
        lines += [f"{_key(k)} = {_value(v)}" for k, v in sorted(gains[node].items())]
    return "\n".join(lines) + "\n"


def loads(text: str) -> dict[str, dict[str, object]]:
    """Parse the ``[gains]`` tables of a scenario or saved gain file.

    Raises:
        ValueError: invalid TOML, no ``[gains]`` table, or a node entry that is not a table.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"not valid TOML: {e}") from e
    gains = doc.get("gains")
    if not isinstance(gains, dict):
        raise ValueError("no [gains] table")
    for node, table in gains.items():
        if not isinstance(table, dict):
            raise ValueError(f"gains.{node}: expected a table of name = value")
    return {n: dict(t) for n, t in gains.items()}
