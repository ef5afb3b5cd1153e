"""docs/services.md states the stream table that `services.keys.STREAMS` defines, and every
constant docs/bridge.md and docs/services.md quote (`` `NAME` = value ``) equals the code's."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from services import keys, messages

DOCS = Path(__file__).resolve().parents[2] / "docs"
DOC = DOCS / "services.md"
BRIDGE = DOCS / "bridge.md"

# `NAME` = value, NAME a constant (UPPER_CASE) or a HostConfig field, value a number or a tuple
QUOTED = re.compile(r"`((?:HostConfig\.[a-z_]+)|(?:[A-Z][A-Z0-9_]+))` = (\([-0-9., ]+\)|-?[0-9][0-9.e_-]*)")


def code_constants() -> dict[str, object]:
    """The constants the documents may quote, by the name they are quoted with."""
    from plant_sim.noise import MOTOR_TORQUE_CONSTANT  # the test may read the simulator
    from services import clock, host, launch, safe_stop, scheduler
    from services.nodes import plant
    from vdc_core import robot_params

    cfg = host.HostConfig()
    return {
        "SCHEMA_VERSION": messages.SCHEMA_VERSION,
        "CONTROL_DT": robot_params.CONTROL_DT,
        "DEFAULT_PORT": launch.DEFAULT_PORT,
        "RESEND_S": clock.RESEND_S,
        "STARTUP_TICKS": clock.STARTUP_TICKS,
        "STARTUP_STALE_TICKS": clock.STARTUP_STALE_TICKS,
        "RESUME_TICKS": plant.RESUME_TICKS,
        "RESEND_DEPTH": scheduler.RESEND_DEPTH,
        "REALTIME_WINDOW": scheduler.REALTIME_WINDOW,
        "LOCKSTEP_WINDOW": scheduler.LOCKSTEP_WINDOW,
        "ROUTE_WAIT_S": host.ROUTE_WAIT_S,
        "MOTOR_TORQUE_CONSTANT": MOTOR_TORQUE_CONSTANT,
        "HostConfig.start_delay_s": cfg.start_delay_s,
        "HostConfig.stale_ticks": cfg.stale_ticks,
        "HostConfig.stale_s": cfg.stale_s,
        "LATENCY_TICKS": safe_stop.LATENCY_TICKS,
        "LATENCY_WINDOW_TICKS": safe_stop.LATENCY_WINDOW_TICKS,
        "LATENCY_LATE_TICKS": safe_stop.LATENCY_LATE_TICKS,
    }


def quoted(path: Path) -> list[tuple[str, object]]:
    return [(name, ast.literal_eval(value.replace("_", ""))) for name, value in QUOTED.findall(path.read_text())]


def test_numbers_quoted_in_the_docs_equal_the_code():
    code = code_constants()
    for path in (BRIDGE, DOC):
        for name, value in quoted(path):
            assert name in code, f"{path.name} quotes `{name}`, which this test does not know: add it to code_constants"
            want = code[name]
            assert (tuple(value) == tuple(want)) if isinstance(want, tuple) else value == want, \
                f"{path.name}: `{name}` = {value!r}, but the code has {want!r}"
    assert f"Contract version {messages.SCHEMA_VERSION} (`v` = {messages.SCHEMA_VERSION} in every message)" \
        in BRIDGE.read_text()


def test_bridge_doc_quotes_every_timing_constant():
    names = {n for n, _ in quoted(BRIDGE)}
    missing = set(code_constants()) - names
    assert not missing, f"docs/bridge.md does not quote {sorted(missing)}"
    assert {"RESEND_DEPTH", "HostConfig.stale_s"} <= {n for n, _ in quoted(DOC)}  # the same re-send rule


def test_the_resend_rule_agrees_between_the_docs():
    bridge, services = (" ".join(p.read_text().split()) for p in (BRIDGE, DOC))  # line breaks aside
    assert "re-publishes its newest `RESEND_DEPTH` = 4 states" in bridge
    assert "re-sends the states of its last `RESEND_DEPTH` = 4 steps" in services
    assert "`HostConfig.stale_s` = 1.0" in bridge and "`HostConfig.stale_s` = 1.0" in services


def test_stream_table_in_the_docs_is_generated_from_streams():
    text = DOC.read_text()
    begin, end = "<!-- streams:begin -->\n", "\n<!-- streams:end -->"
    assert begin in text and end in text, "docs/services.md lost its stream-table markers"
    table = text.split(begin, 1)[1].split(end, 1)[0]
    assert table == keys.streams_markdown(), "regenerate with services.keys.streams_markdown()"


def test_every_control_stream_has_a_message_type_and_every_type_tag_is_documented():
    for s in keys.CONTROL_STREAMS:
        assert issubclass(keys.stream_type(s), messages.Message)
    text = DOC.read_text()
    for tag in messages.MESSAGE_TYPES:
        assert f"`{tag}`" in text, f"message type {tag!r} missing from docs/services.md"
