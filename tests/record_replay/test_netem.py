"""`wmm netem`: the relay delays, jitters and drops the impaired streams as configured
(measured), keeps the order per key unless told otherwise, passes the rest at once, mirrors
liveliness; a lockstep run through it is unchanged bit for bit, only slower."""

from __future__ import annotations

import json
import statistics
import struct
import sys
import time

import pytest

from record_replay.netem import NetemConfig, NetemRelay
from services.inprocess import run_lockstep
from services.launch import free_port_base
from services.nodes import NodeConfig
from services.session import SessionConfig, live_nodes, open_session
from tests.services.conftest import DOUBLES, ROOT, unique_robot


@pytest.fixture
def mesh():
    port = free_port_base(1)
    hub = open_session(SessionConfig(listen=(f"tcp/127.0.0.1:{port}",), gossip=False))
    others = [open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",),
                                         gossip=False)) for _ in range(2)]
    yield hub, others[0], others[1]
    for s in (*others, hub):
        s.close()


def _send(pub_session, sub_session, src_key, dst_key, n=1000, period_s=0.001):
    """n samples (seq, send time) at `period_s`; returns [(seq, delay_ms)] in arrival order."""
    got = []
    sub = sub_session.declare_subscriber(
        dst_key, lambda s: got.append((struct.unpack("<qq", s.payload.to_bytes()), time.monotonic_ns())))
    pub = pub_session.declare_publisher(src_key)
    time.sleep(0.5)
    t0 = time.monotonic_ns()
    for i in range(n):
        while time.monotonic_ns() < t0 + int(i * period_s * 1e9):
            time.sleep(0.0001)
        pub.put(struct.pack("<qq", i, time.monotonic_ns()))
    time.sleep(0.3)
    sub.undeclare()
    return [(seq, (arr - sent) / 1e6) for (seq, sent), arr in got]


@pytest.mark.slow
@pytest.mark.realtime  # timing quantiles: not beside another test
def test_delay_jitter_loss_as_configured(mesh):
    hub, a, b = mesh
    relay = NetemRelay(hub, "raw", "ctl", NetemConfig(delay_ms=20.0, jitter_ms=5.0, loss=0.2, reorder=True, seed=1))
    try:
        _send(a, b, "wmm/raw/plant/state", "wmm/ctl/plant/state", n=50)  # warm-up: declarations, routes
        dropped0 = relay.summary()["dropped"].get("plant/state", 0)
        res = _send(a, b, "wmm/raw/plant/state", "wmm/ctl/plant/state")
    finally:
        relay.close()
    delays = sorted(d for _, d in res)
    loss = 1 - len(res) / 1000
    assert 0.14 < loss < 0.26, loss  # binomial(1000, 0.2): 4.7 sigma either side
    assert relay.summary()["dropped"]["plant/state"] - dropped0 == 1000 - len(res)
    # 20 +- 5 ms uniform, plus ~0.3 ms of two hops. Robust figures: a scheduling hiccup of the
    # shared host delays a few messages by tens of ms (one CI run: p99 41 ms, p1 15.5).
    q = lambda f: delays[int(len(delays) * f)]  # noqa: E731
    assert 14.5 < q(0.01) < 16.0 and 23.5 < q(0.95) < 26.0, (q(0.01), q(0.95))
    assert sum(d > 30.0 for d in delays) <= 0.03 * len(delays), delays[-20:]
    assert abs(statistics.median(delays) - 20.3) < 1.0, statistics.median(delays)
    assert 4.0 < q(0.75) - q(0.25) < 6.0, q(0.75) - q(0.25)  # uniform +-5: IQR 5


@pytest.mark.slow
@pytest.mark.realtime  # a timing quantile too: beside another test, one CI run saw p96 at 8.1 ms
def test_order_kept_per_key_and_other_streams_pass_at_once(mesh):
    hub, a, b = mesh
    relay = NetemRelay(hub, "raw", "ctl", NetemConfig(delay_ms=10.0, jitter_ms=4.0, seed=2))
    try:
        _send(a, b, "wmm/ctl/cmd/arm/torque", "wmm/raw/cmd/arm/torque", n=20)  # warm-up
        res = _send(a, b, "wmm/ctl/cmd/arm/torque", "wmm/raw/cmd/arm/torque", n=300)  # the other direction
        fast = _send(a, b, "wmm/raw/telemetry/plant", "wmm/ctl/telemetry/plant", n=100)
    finally:
        relay.close()
    assert [s for s, _ in res] == list(range(300))  # nothing lost, nothing overtaken
    assert min(d for _, d in res) > 5.5
    # unaffected streams pass at once: the median hop, and no more than a hiccup's few late
    fast_d = sorted(d for _, d in fast)
    assert len(fast) == 100 and fast_d[50] < 2.0 and fast_d[96] < 8.0, fast_d[-10:]


def test_liveliness_is_mirrored(mesh):
    hub, a, b = mesh
    relay = NetemRelay(hub, "raw", "ctl", NetemConfig())
    try:
        tok = a.liveliness().declare_token("wmm/raw/node/plant")
        deadline = time.monotonic() + 5
        while "plant" not in live_nodes(b, "ctl", 0.2) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "plant" in live_nodes(b, "ctl", 0.3)
        tok.undeclare()
        deadline = time.monotonic() + 5
        while "plant" in live_nodes(b, "ctl", 0.2) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "plant" not in live_nodes(b, "ctl", 0.3)
    finally:
        relay.close()


@pytest.mark.slow
@pytest.mark.parametrize("loss", [0.0, 0.02])
def test_lockstep_through_netem_equals_inprocess_only_slower(tmp_path, procs, loss):
    """Delay changes nothing in lockstep; lost samples neither: the stalled plant re-sends
    its recent states after --stale and the nodes answer them again (services.clock)."""
    from tests.deploy.routed import compare_states
    from tests.services.doubles import make_node

    dur, delay = 0.2, 2.0
    cfg = NodeConfig(duration=dur)
    ref = run_lockstep(cfg, nodes=[make_node(n, cfg) for n in ("plant", "platform", "arm", "admittance")])["states"]
    port, raw, ctl = free_port_base(2), unique_robot(), unique_robot()
    ep, ep_netem = f"tcp/127.0.0.1:{port}", f"tcp/127.0.0.1:{port + 1}"  # explicit mesh, no gossip:
    wmm = [sys.executable, "-m", "services.cli"]  # a peer joining a gossiping mesh can hang zenoh 1.10.2
    log = open(tmp_path / "nodes.log", "wb")
    rec, rep, nrep = tmp_path / "states.npz", tmp_path / "plant.json", tmp_path / "netem.json"
    common = ["--mode", "lockstep", "--duration", str(dur), "--exit-at-end", "--node-factory", DOUBLES,
              "--log-level", "WARNING", "--stale", "0.1"]
    plant = procs.start(wmm + ["service", "plant", "--robot", raw, "--listen", ep, "--no-gossip", "--record",
                               str(rec), "--report", str(rep), *common], stdout=log, stderr=log, cwd=ROOT)
    netem = procs.start(wmm + ["netem", "--bridge-robot", raw, "--robot", ctl, "--connect", ep, "--listen", ep_netem,
                               "--no-gossip", "--delay-ms", str(delay), "--loss", str(loss), "--seed", "3",
                               "--report", str(nrep)], stdout=log, stderr=log, cwd=ROOT)
    ctls = procs.start(wmm + ["service", "platform+arm+admittance", "--robot", ctl, "--listen", "tcp/127.0.0.1:0",
                              "--connect", ep_netem, "--no-gossip", *common], stdout=log, stderr=log, cwd=ROOT)
    codes = [plant.wait(timeout=120), ctls.wait(timeout=30)]
    assert codes == [0, 0], (codes, (tmp_path / "nodes.log").read_text()[-3000:])
    netem.terminate()
    assert netem.wait(timeout=10) == 0
    compare_states(ref, rec)  # bit for bit, with or without loss
    summary = json.loads(nrep.read_text())
    if loss:
        assert sum(summary["dropped"].values()) >= 2, summary["dropped"]  # the loss did happen
        return
    ticks_per_s = json.loads(rep.read_text())["plant"]["ticks_per_s_total"]
    # ...but slower: in the default (delayed) schedule state k is answered by the commands of
    # tick k + 1, so one round trip (2 x delay) paces every two ticks: at most 1000 / delay.
    assert ticks_per_s < 1000 / delay, ticks_per_s
    d = summary["delay_ms"]
    assert d["n"] > 2 * 200 and 1.9 < d["p50"] < 2.5, d
