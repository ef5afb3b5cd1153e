"""The machine-readable bridge contract (bridgecheck/bridge_schema.json) equals the code and
docs/bridge.md: messages, keys, src, limits, hold gains, timing, initial state, hex dumps."""

from __future__ import annotations

import re
from pathlib import Path

import msgpack
import numpy as np
import pytest

from bridgecheck import bridge_contract as bc
from services import keys
from services import messages as m
from vdc_core import hold
from vdc_core.robot_params import ARM_JOINTS, CONTROL_DT, Q_PAPER0
from vdc_core.run_config import load_run_config

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "bridge.md").read_text()
SCH = bc.schema()


def test_schema_fields_equal_the_message_classes():
    assert bc.synced_schema()["messages"] == SCH["messages"], \
        "bridgecheck/bridge_schema.json is behind services.messages: run `python -m bridgecheck.bridge_contract --sync`"
    for tag, spec in SCH["messages"].items():
        for name, f in spec["fields"].items():
            assert f.get("unit", "") != "?", f"{tag}.{name}: document its unit in bridgecheck/bridge_schema.json"


def test_schema_keys_and_src_equal_streams():
    for tag, spec in SCH["messages"].items():
        if spec["key"] in keys.STREAMS:
            s = keys.STREAMS[spec["key"]]
            assert s.type.TYPE == tag and s.src == spec["src"]
    assert list(SCH["header"]) == ["v", "type", "tick", "t", "stamp_ns", "src"]
    assert SCH["header"]["v"]["const"] == m.SCHEMA_VERSION == SCH["contract_version"]


def test_schema_numbers_equal_the_code():
    from services.clock import RESEND_S, STARTUP_STALE_TICKS, STARTUP_TICKS
    from services.host import HostConfig
    from services.safe_stop import LATENCY_LATE_TICKS, LATENCY_TICKS, LATENCY_WINDOW_TICKS, RESUME_TICKS
    from services.scheduler import REALTIME_WINDOW, RESEND_DEPTH
    from vdc_core.robot_params import WHEEL_RATE_LIMIT  # the one definition (the plant clips to it)

    assert SCH["limits"]["arm_tau_limit_Nm"] == [j.tau_limit for j in ARM_JOINTS]
    assert SCH["limits"]["wheel_rate_limit_rad_s"] == WHEEL_RATE_LIMIT
    assert SCH["hold"]["kp_Nm_per_rad"] == list(hold.HOLD_KP)
    assert SCH["hold"]["kd_Nms_per_rad"] == list(hold.HOLD_KD)
    assert SCH["hold"]["window_ticks"] == hold.HOLD_WINDOW_TICKS
    t = SCH["timing"]
    assert t["dt_s"] == CONTROL_DT and t["startup_resend_s"] == RESEND_S
    assert t["stale_ticks"] == HostConfig().stale_ticks and t["resume_ticks"] == RESUME_TICKS
    assert t["start_delay_s"] == HostConfig().start_delay_s
    assert (t["startup_ticks"], t["startup_stale_ticks"]) == (STARTUP_TICKS, STARTUP_STALE_TICKS)
    assert (t["arm_latency_ticks"], t["arm_latency_window_ticks"], t["arm_latency_late_ticks"]) == \
        (LATENCY_TICKS, LATENCY_WINDOW_TICKS, LATENCY_LATE_TICKS)
    assert t["lockstep_stall_resend_s"] == HostConfig().stale_s and t["lockstep_resend_states"] == RESEND_DEPTH
    assert t["realtime_window_ticks"] == REALTIME_WINDOW and t["estop_reset_blend_ticks"] == RESUME_TICKS
    import scenarios

    rc = load_run_config(scenarios.resolve("default"))
    assert np.allclose(rc.initial_q, SCH["initial_state"]["q"]) and np.allclose(Q_PAPER0, SCH["initial_state"]["q"])
    assert list(rc.initial_pose) == SCH["initial_state"]["pose"]


def test_document_states_every_field_and_number():
    for tag, spec in SCH["messages"].items():
        assert f"`{tag}`" in DOC and f"`{spec['key']}`" in DOC, tag
        for name in spec["fields"]:
            assert f"`{name}`" in DOC, f"docs/bridge.md does not name {tag}.{name}"
    for x in [*SCH["limits"]["arm_tau_limit_Nm"][::4], SCH["limits"]["wheel_rate_limit_rad_s"],
              *SCH["hold"]["kp_Nm_per_rad"][::4], *SCH["hold"]["kd_Nms_per_rad"][::4]]:
        assert f"{x:g}" in DOC
    for k, v in SCH["zenoh"]["peer_loopback_config"].items():
        assert k in DOC and str(v).lower() in DOC


def test_document_hex_dumps_equal_the_encoder():
    blocks = dict(re.findall(r"```hex (\w+)\n(.*?)```", DOC, re.S))
    assert set(blocks) == set(bc.example_messages()), "docs/bridge.md: run `python -m bridgecheck.bridge_contract`"
    for tag, text in blocks.items():
        want = bc.example_payload(tag)
        assert text.strip() == bc.hexdump(want), f"hex dump of {tag} is stale: `python -m bridgecheck.bridge_contract`"
        d, errs = bc.validate(want, tag)
        assert not errs, errs
        assert m.decode(want, m.MESSAGE_TYPES[tag]).TYPE == tag


@pytest.mark.parametrize("mutate, rule", [
    (lambda d: d.update(t=0), "t: must be a msgpack float"),
    (lambda d: d.update(src="bridge"), "src: must be 'plant'"),
    (lambda d: d.update(theta=[[7], [0.0] * 7]), "theta: data must be msgpack bin"),
    (lambda d: d.update(theta=[[6], b"\0" * 48]), "theta: shape must be [7]"),
    (lambda d: d.pop("tau_t"), "tau_t: missing"),
    (lambda d: d.update(v=1), "v: must be 2"),
])
def test_validator_names_the_broken_rule(mutate, rule):
    d = msgpack.unpackb(bc.example_payload("plant_state"), raw=False)
    mutate(d)
    _, errs = bc.validate(msgpack.packb(d, use_bin_type=True), "plant_state")
    assert any(rule in e for e in bc.violations(errs)), errs


def test_extra_fields_are_notes_not_violations():
    d = msgpack.unpackb(bc.example_payload("arm_torque"), raw=False)
    d["vendor_extension"] = 1
    _, errs = bc.validate(msgpack.packb(d, use_bin_type=True), "arm_torque")
    assert errs and not bc.violations(errs)


def test_optional_fields_are_notes_when_left_out_and_checked_when_sent():
    assert [(tag, n) for tag, n, _ in bc.optional_fields()] == [("plant_state", "pose_stamp"),
                                                                ("node_status", "simulator")]
    d = msgpack.unpackb(bc.example_payload("plant_state"), raw=False)
    d.pop("pose_stamp")
    _, errs = bc.validate(msgpack.packb(d, use_bin_type=True), "plant_state")
    assert errs and not bc.violations(errs), errs
    assert any("pose_stamp left out" in e and "[-1.0]" in e for e in errs)
    d["pose_stamp"] = [[2], b"\0" * 16]
    _, errs = bc.validate(msgpack.packb(d, use_bin_type=True), "plant_state")
    assert any("pose_stamp: shape must be [1]" in e for e in bc.violations(errs)), errs


def test_a_status_without_simulator_reads_as_a_robot():
    """A bridge of contract version 1 that never heard of `simulator` is accepted, and read
    as a robot (the safe default: the check asks before it moves it)."""
    d = msgpack.unpackb(bc.example_payload("node_status"), raw=False)
    d.pop("simulator")
    raw = msgpack.packb(d, use_bin_type=True)
    _, errs = bc.validate(raw, "node_status")
    assert errs and not bc.violations(errs), errs
    assert m.decode(raw, m.NodeStatus).simulator is False
    d["simulator"] = 1  # an int is not a bool
    assert bc.violations(bc.validate(msgpack.packb(d, use_bin_type=True), "node_status")[1])


def _section(title: str) -> str:
    parts = re.split(r"^## ", DOC, flags=re.M)
    hit = [p for p in parts if p.startswith(title + "\n")]
    assert hit, f"docs/bridge.md has no section {title!r}"
    return hit[0]


def test_document_lists_every_contract_version_and_optional_field():
    text = _section("Contract versions")
    assert m.CHANGES_DOC == 'docs/bridge.md, section "Contract versions"'
    begin, end = "<!-- optional-fields:begin -->\n", "\n<!-- optional-fields:end -->"
    assert text.split(begin, 1)[1].split(end, 1)[0] == bc.optional_markdown(), \
        "docs/bridge.md: regenerate the optional-field table with bridgecheck.bridge_contract.optional_markdown()"
    versions = [int(v) for v in re.findall(r"^### Version (\d+)", text, re.M)]
    assert versions == list(range(1, m.SCHEMA_VERSION + 1)), "one change list per contract version"
    for tag, name, default in bc.optional_fields():
        d = default[0] if isinstance(default, list) else default
        shown = ("true" if d else "false") if isinstance(d, bool) else f"{d:g}"
        assert f"`{tag}.{name}` (default {shown}" in text
        assert default == m.MESSAGE_TYPES[tag].OPTIONAL[name]
    assert "optional_fields" in SCH["encoding"] and "Contract versions" in SCH["contract_versions"]


def test_document_names_the_sections_the_code_points_to():
    for title in ("Contract versions", "The safe stop", "Running the controllers against your bridge",
                  "Field notes", "Checking a bridge"):
        _section(title)


def test_the_example_bridge_holds_the_contracts_numbers():
    """examples/toy_bridge.py is what a bridge author copies: its constants are the schema's."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("toy_bridge", ROOT / "examples" / "toy_bridge.py")
    toy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(toy)
    t, lim, h = SCH["timing"], SCH["limits"], SCH["hold"]
    assert toy.DT == t["dt_s"] and toy.RESUME_TICKS == t["resume_ticks"] and toy.STALE_TICKS == t["stale_ticks"]
    assert toy.RESEND_DEPTH == t["lockstep_resend_states"]
    assert (toy.ARM_LATENCY_TICKS, toy.ARM_LATENCY_WINDOW_TICKS, toy.ARM_LATENCY_LATE_TICKS) == \
        (t["arm_latency_ticks"], t["arm_latency_window_ticks"], t["arm_latency_late_ticks"])
    assert list(toy.TAU_LIMIT) == lim["arm_tau_limit_Nm"] and toy.WHEEL_LIMIT == lim["wheel_rate_limit_rad_s"]
    assert list(toy.KP) == h["kp_Nm_per_rad"] and list(toy.KD) == h["kd_Nms_per_rad"]
    assert toy.HOLD_WINDOW_TICKS == h["window_ticks"]
