"""`wmm record` writes every wmm key to MCAP (topic = key, msgpack, zstd) and `wmm replay`
puts a recording back on zenoh."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from services.launch import endpoint, free_port_base
from services.messages import PlantState, decode
from services.record import read_mcap
from tests.services.conftest import ROOT, unique_robot

pytestmark = pytest.mark.slow


def test_record_a_bridge_check_run_then_replay_it(procs, tmp_path):
    robot, port, port_r = unique_robot(), free_port_base(1), free_port_base(1)
    procs.start([sys.executable, "-m", "tests.services.toy_bridge", "--robot", robot, "--listen", endpoint(port)])
    out = tmp_path / "run.mcap"
    rec = procs.start([sys.executable, "-m", "services.cli", "record", "--out", str(out), "--robot", robot,
                       "--connect", endpoint(port), "--listen", endpoint(port_r)], stdout=subprocess.PIPE)
    time.sleep(1.5)
    chk = subprocess.run([sys.executable, "-m", "services.cli", "bridge", "check", "--robot", robot, "--connect",
                          endpoint(port), "--connect", endpoint(port_r), "--timeout", "8"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert chk.returncode == 0, chk.stdout
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=15)
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        chans = {c.topic: c for c in summ.channels.values()}
        counts = {summ.channels[k].topic: v for k, v in summ.statistics.channel_message_counts.items()}
        assert {c.compression for c in summ.chunk_indexes} == {"zstd"}
    for suffix in ("plant/state", "cmd/arm/torque", "cmd/wheels/velocity", "ctl/run"):
        key = f"wmm/{robot}/{suffix}"
        assert chans[key].message_encoding == "msgpack", key
    assert counts[f"wmm/{robot}/plant/state"] > 1000 and counts[f"wmm/{robot}/cmd/arm/torque"] > 1000
    runs = [decode(m.data).command for m in read_mcap(out, lambda t: t.endswith("ctl/run"))]  # type: ignore[attr-defined]
    assert {"estop", "reset", "pause", "resume", "stop"} <= set(runs)
    ticks = [decode(m.data, PlantState).tick for m in read_mcap(out, lambda t: t.endswith("plant/state"))]
    assert ticks[0] == 0 and max(ticks) == len(set(ticks)) - 1  # every tick recorded

    # replay the states (as fast as possible) into a second recorder under another robot name
    robot2, port2 = unique_robot(), free_port_base(1)
    out2 = tmp_path / "replayed.mcap"
    rec2 = procs.start([sys.executable, "-m", "services.cli", "record", "--out", str(out2), "--robot", robot2,
                        "--listen", endpoint(port2)])
    time.sleep(1.5)
    rp = subprocess.run([sys.executable, "-m", "services.cli", "replay", str(out), "--speed", "0", "--robot", robot2,
                         "--topics", "plant/state", "--connect", endpoint(port2), "--listen", endpoint(0)],
                        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert rp.returncode == 0, rp.stderr
    time.sleep(1.0)
    rec2.send_signal(signal.SIGINT)
    rec2.wait(timeout=15)
    a = [m.data for m in read_mcap(out, lambda t: t.endswith("plant/state"))]
    b = [m.data for m in read_mcap(out2, lambda t: t.endswith("plant/state"))]
    assert b == a  # byte for byte, in order
