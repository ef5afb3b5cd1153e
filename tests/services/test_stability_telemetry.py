"""The stability telemetry contract (docs/services.md, "Stability telemetry"): the documented
names are exactly the ones the controllers publish, and on a live zenoh run every one of
them is present on telemetry/<node> and finite."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from services import keys
from services.launch import free_port_base
from services.messages import Telemetry, decode
from vdc_core import stability as vs

from .conftest import ROOT, service_cmd, unique_robot, wait_live

DOC = ROOT / "docs" / "services.md"


def _expand(token: str) -> list[str]:
    """`vpf/{B1..B7}` -> vpf/B1 .. vpf/B7; `x/{a,b}` -> x/a, x/b (one brace group)."""
    m = re.search(r"\{([^}]*)\}", token)
    if m is None:
        return [token]
    head, tail, body = token[:m.start()], token[m.end():], m.group(1)
    r = re.fullmatch(r"(\D*)(\d+)\.\.(\D*)(\d+)", body)
    items = [f"{r.group(1)}{i}" for i in range(int(r.group(2)), int(r.group(4)) + 1)] if r else body.split(",")
    return [x for it in items for x in _expand(head + it + tail)]


def documented() -> dict[str, dict[str, tuple]]:
    """{node: {name: documented shape text}} from the table between the markers."""
    text = DOC.read_text()
    block = text.split("<!-- stability-telemetry:begin -->")[1].split("<!-- stability-telemetry:end -->")[0]
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in block.strip().splitlines()[2:]]
    out: dict[str, dict[str, tuple]] = {}
    for node, names, shape, _ in rows:
        node = node.strip("`")
        got = out.setdefault(node, {})
        for tok in re.findall(r"`([^`]+)`", names):
            prefix = tok.split("/", 1)[0]
            if tok.endswith("/<group>"):
                expanded = [f"{prefix}/{n[len('theta_hat/'):]}" for n in got if n.startswith("theta_hat/")]
            elif tok.endswith("/<subsystem>"):
                expanded = [f"{prefix}/{n[len('nu/'):]}" for n in got if n.startswith("nu/")]
            else:
                expanded = _expand(tok)
            for n in expanded:
                got[n] = shape
    return out


def test_documented_names_are_the_published_ones():
    doc = documented()
    assert set(doc) == {"arm", "platform"}
    for node, names in doc.items():
        assert set(names) == set(vs.telemetry_names(node)), (
            set(names) ^ set(vs.telemetry_names(node)))


def _check(node: str, arrays: dict[str, np.ndarray]) -> None:
    missing = [n for n in vs.telemetry_names(node) if n not in arrays]
    assert not missing, f"{node}: documented names missing: {missing}"
    bad = [n for n in vs.telemetry_names(node) if not np.all(np.isfinite(arrays[n]))]
    assert not bad, f"{node}: not finite: {bad}"
    for n in vs.telemetry_names(node):
        a = np.ravel(arrays[n])
        if n.startswith(("vpf/", "nu/", "diss/", "vs_margin/")):
            assert a.shape == (1,), n
        elif n.startswith(("theta_lo/", "theta_hi/", "pinned/")):
            assert a.shape == np.ravel(arrays["theta_hat/" + n.split("/", 1)[1]]).shape, n
    for n in (x for x in arrays if x.startswith("pinned/")):
        assert set(np.unique(arrays[n])) <= {0.0, 1.0}


def test_in_process_telemetry_carries_every_documented_name():
    """The controllers' telemetry dicts (in process, every message's names, 0.2 s)."""
    from services.inprocess import run_lockstep
    from services.nodes import NODE_NAMES, NodeConfig, make_node

    cfg = NodeConfig(duration=0.2, scenario="nominal")
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    seen: dict[str, list[dict]] = {"arm": [], "platform": []}
    for n in nodes:
        n.tel_every = 20
        if n.name in seen:
            def hook(node, k, _seen=seen):
                if node.telemetry_due(k):
                    _seen[node.name].append(dict(node.telemetry))
            n.after_step = hook
    run_lockstep(cfg, ticks=200, nodes=nodes)
    for node, msgs in seen.items():
        assert len(msgs) >= 10
        for arrays in msgs:
            _check(node, arrays)
        margins = [msgs[-1][f"vs_margin/{s}"][0] for s in (vs.arm_subsystems() if node == "arm"
                                                             else vs.platform_subsystems())]
        assert min(margins) >= 0.0, margins
        assert any(m > 0 for m in margins)  # the checker ran (sampled pairs after the warm-up)


@pytest.mark.slow
def test_live_zenoh_run_publishes_every_documented_name(procs):
    """Four real nodes in one service process over zenoh (loopback); a separate session
    subscribes to telemetry/arm and telemetry/platform."""
    from services.session import SessionConfig, open_session

    port, robot = free_port_base(1), unique_robot()
    ep = f"tcp/127.0.0.1:{port}"
    procs.start(service_cmd("all", robot, ep, [], "--scenario", "nominal", "--duration", "30", "--pace", "1",
                            "--telemetry-hz", "50", "--log-level", "WARNING"))
    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,)))
    got: dict[str, list[Telemetry]] = {"arm": [], "platform": []}
    try:
        for node in got:
            s.declare_subscriber(keys.telemetry(robot, node),
                                 lambda smp, _n=node: got[_n].append(decode(smp.payload.to_bytes(), Telemetry)))
        assert {"arm", "platform"} <= set(wait_live(robot, ep, {"plant", "arm", "platform", "admittance"}, 60))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and min(len(v) for v in got.values()) < 25:
            time.sleep(0.1)
        for node, msgs in got.items():
            assert len(msgs) >= 25, f"{node}: {len(msgs)} telemetry messages"
            for m in msgs[-20:]:
                assert m.node == node
                _check(node, m.arrays)
    finally:
        s.close()
