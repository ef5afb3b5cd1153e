"""The bridge wire contract in machine-readable form (`bridgecheck/bridge_schema.json`), a
strict validator of raw payloads against it, and the example messages whose hex dumps
docs/bridge.md shows.

The validator needs only msgpack: it is what an outsider's bridge must satisfy, checked
field by field and stricter than `services.messages.decode` where the document says
"must" (``t`` a msgpack float, ``src`` the stream's producer). `wmm bridge check` runs it
on every state it receives; tests/bridgecheck/test_bridge_contract.py keeps the schema equal
to services.messages (fields, optional fields with their defaults, the contract version),
services.keys, the limits in vdc_core and the document.

    python -m bridgecheck.bridge_contract          # print the hex dumps of docs/bridge.md
    python -m bridgecheck.bridge_contract --sync   # rewrite the schema's fields from services.messages
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from services import messages as m

SCHEMA_PATH = Path(__file__).with_name("bridge_schema.json")
EXAMPLE_STAMP_NS = 1_700_000_000_000_000_000  # fixed wall stamp of the example messages


@lru_cache(maxsize=1)
def schema() -> dict:
    """The contract (bridgecheck/bridge_schema.json) as a dict."""
    return json.loads(SCHEMA_PATH.read_text())


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_scalar(name: str, want: str, val: Any) -> str | None:
    if want == "int" and not _is_int(val):
        return f"{name}: must be a msgpack int, got {type(val).__name__} {val!r}"
    if want == "float":
        if not isinstance(val, float):
            return f"{name}: must be a msgpack float 64, got {type(val).__name__} {val!r}"
        if not math.isfinite(val):
            return f"{name}: must be finite, got {val!r}"
    if want == "str" and not isinstance(val, str):
        return f"{name}: must be a msgpack str, got {type(val).__name__}"
    if want == "bool" and not isinstance(val, bool):
        return f"{name}: must be a msgpack bool, got {type(val).__name__} {val!r}"
    if want == "map" and not isinstance(val, dict):
        return f"{name}: must be a msgpack map, got {type(val).__name__}"
    return None


def _check_array(name: str, shape: list[int], raw: Any) -> str | None:
    if not isinstance(raw, list) or len(raw) != 2:
        return f"{name}: must be a msgpack array [shape, data], got {type(raw).__name__}"
    rshape, data = raw
    if not isinstance(rshape, list) or not all(_is_int(s) and s >= 0 for s in rshape):
        return f"{name}: shape must be a msgpack array of non-negative ints, got {rshape!r}"
    if rshape != list(shape):
        return f"{name}: shape must be {list(shape)}, got {rshape}"
    if not isinstance(data, bytes):
        return f"{name}: data must be msgpack bin (little-endian float64), got {type(data).__name__}"
    n = 8 * math.prod(shape)
    if len(data) != n:
        return f"{name}: data must hold {n} bytes (float64 of shape {list(shape)}), got {len(data)}"
    if not np.isfinite(np.frombuffer(data, dtype="<f8")).all():
        return f"{name}: values must be finite"
    return None


def validate(payload: bytes, type_tag: str) -> tuple[dict | None, list[str]]:
    """Check one raw payload against the contract for message `type_tag`.

    Returns:
        (the unpacked map or None, the list of violations: empty when it conforms).
        Unknown extra fields and optional fields left out (their default is used) are not
        violations but are listed as notes prefixed with ``note:``.
    """
    sch = schema()
    spec = sch["messages"][type_tag]
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several types
        return None, [f"payload is not msgpack: {e}"]
    if not isinstance(d, dict):
        return None, [f"payload must be a msgpack map, got {type(d).__name__}"]
    errs: list[str] = []
    for name, h in sch["header"].items():
        if name not in d:
            errs.append(f"{name}: missing (header field)")
            continue
        e = _check_scalar(name, h["type"], d[name])
        if e:
            errs.append(e)
        elif "const" in h and d[name] != h["const"]:
            errs.append(f"{name}: must be {h['const']}, got {d[name]!r}")
    if d.get("type") != type_tag:
        errs.append(f"type: must be {type_tag!r} on {spec['key']}, got {d.get('type')!r}")
    if spec.get("src") and d.get("src") != spec["src"]:
        errs.append(f"src: must be {spec['src']!r} on {spec['key']}, got {d.get('src')!r}")
    for name, f in spec["fields"].items():
        if name not in d:
            if f.get("optional"):
                errs.append(f"note: {name} left out: optional, receivers use {f['default']!r}")
            else:
                errs.append(f"{name}: missing")
            continue
        if "array" in f:
            e = _check_array(name, f["array"], d[name])
        else:
            e = _check_scalar(name, f["type"], d[name])
            if not e and "enum" in f and d[name] not in f["enum"]:
                e = f"{name}: must be one of {f['enum']}, got {d[name]!r}"
            if not e and "required_keys" in f:
                miss = [k for k in f["required_keys"] if k not in d[name]]
                e = f"{name}: missing keys {miss}" if miss else None
        if e:
            errs.append(e)
    extra = sorted(set(d) - set(sch["header"]) - set(spec["fields"]))
    errs += [f"note: extra field {x!r} (ignored by receivers)" for x in extra]
    return d, errs


def violations(errs: list[str]) -> list[str]:
    """The errors that break the contract (notes left out)."""
    return [e for e in errs if not e.startswith("note:")]


# ---------------------------------------------------------------------------- examples


def example_messages() -> dict[str, m.Message]:
    """One message of each bridge-facing type, with fixed values (docs/bridge.md hex dumps)."""
    ini = schema()["initial_state"]
    values = {n: np.zeros(sh) for n, sh in m.PlantState.ARRAYS.items()}
    values.update(theta=ini["q"], ee_pose=[0.6, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0])
    if "pose_stamp" in values:
        values["pose_stamp"] = [-1.0]
    state = m.PlantState.make(0, 0.0, "plant", **values)
    return {
        "plant_state": state,
        "arm_torque": m.ArmTorque.make(1, 0.001, "arm", tau=[1.5, -2.0, 0.0, 0.25, 0.0, 0.0, -9.0]),
        "wheel_velocity": m.WheelVelocity.make(1, 0.001, "admittance", omega=[1.0, -1.0, 1.0, -1.0]),
        "run_control": m.RunControl(tick=0, t=0.0, src="cli", command="pause", arg=""),
        "node_status": m.NodeStatus(tick=42, t=0.042, src="plant", node="plant", mode="realtime", rate_hz=1000.0,
                                    pid=1234, host="robot", counters={"tick": 42, "paused": 0, "estop_latched": 0}),
    }


def example_payload(tag: str) -> bytes:
    return m.encode(example_messages()[tag], stamp_ns=EXAMPLE_STAMP_NS)


def hexdump(data: bytes, width: int = 16) -> str:
    """Offset, hex bytes and ASCII, like `xxd -g1`."""
    lines = []
    for i in range(0, len(data), width):
        chunk = data[i:i + width]
        hx = " ".join(f"{b:02x}" for b in chunk)
        asc = "".join(chr(b) if 32 <= b < 127 else "." for b in chunk)
        lines.append(f"{i:08x}: {hx:<{3 * width - 1}}  {asc}")
    return "\n".join(lines)


def dumps_markdown() -> str:
    """The hex dump blocks of docs/bridge.md (a test keeps the document equal to this)."""
    out = []
    for tag in example_messages():
        out += [f"`{tag}` ({len(example_payload(tag))} bytes):", "", f"```hex {tag}", hexdump(example_payload(tag)),
                "```", ""]
    return "\n".join(out).rstrip() + "\n"


# ---------------------------------------------------------------------------- code -> schema

_SCALAR_NAMES = {str: "str", bool: "bool", int: "int", dict: "map"}


_CODE_KEYS = ("array", "type", "optional", "default")  # what the code decides of a field


def fields_from_code(tag: str) -> dict[str, dict]:
    """The wire fields of message `tag` as services.messages declares them (schema form);
    an optional field (Message.OPTIONAL) also has ``"optional": true`` and its ``"default"``."""
    cls = m.MESSAGE_TYPES[tag]
    out: dict[str, dict] = {n: {"array": list(sh)} for n, sh in cls.ARRAYS.items()}
    for n, typ in cls.SCALARS.items():
        out[n] = {"type": "float" if typ == (float, int) else _SCALAR_NAMES[typ]}  # type: ignore[index]
    for n, value in cls.OPTIONAL.items():
        out[n].update(optional=True, default=list(value) if n in cls.ARRAYS else value)
    return out


def optional_fields() -> list[tuple[str, str, Any]]:
    """(message tag, field, default) of every optional field of the bridge-facing messages."""
    sch = schema()
    return [(tag, n, f["default"]) for tag, spec in sch["messages"].items() for n, f in spec["fields"].items()
            if f.get("optional")]


def optional_markdown() -> str:
    """The table of optional fields in docs/bridge.md, "Contract versions" (a test keeps it equal)."""
    lines = ["| message | field | a receiver uses when it is left out |", "|---|---|---|"]
    lines += [f"| `{tag}` | `{n}` | `{json.dumps(d)}` |" for tag, n, d in optional_fields()]
    return "\n".join(lines)


def synced_schema() -> dict:
    """The schema with every message's field names, shapes, types and optional defaults
    taken from the code; the documentation entries (units, enums, required keys) of existing
    fields are kept, a new field gets unit "?" (a test refuses it until documented)."""
    sch = json.loads(SCHEMA_PATH.read_text())
    sch["contract_version"] = m.SCHEMA_VERSION
    sch["header"]["v"]["const"] = m.SCHEMA_VERSION
    for tag, spec in sch["messages"].items():
        old = spec["fields"]
        new = {}
        for n, f in fields_from_code(tag).items():
            extra = {k: v for k, v in old.get(n, {}).items() if k not in _CODE_KEYS}
            if "array" in f and "unit" not in extra:
                extra["unit"] = "?"
            new[n] = {**f, **extra}
        spec["fields"] = new
    return sch


def write_schema(sch: dict) -> None:
    SCHEMA_PATH.write_text(json.dumps(sch, indent=2) + "\n")
    schema.cache_clear()


if __name__ == "__main__":
    import sys

    if "--sync" in sys.argv:
        write_schema(synced_schema())
        print(f"wrote {SCHEMA_PATH}")
    else:
        print(dumps_markdown(), end="")
