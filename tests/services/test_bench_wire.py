"""`wmm bench wire --json`: the zenoh transport's cost per message between two processes, one JSON line
(docs/performance.md, "The transport's cost")."""

from __future__ import annotations

import json

import pytest

from benchmarks.wire import bench_wire, state_payload_bytes
from services.messages import PlantState, decode


def test_the_default_payload_is_an_encoded_plant_state():
    """The payload the floor is measured with is what the plant sends every tick: its size
    is that of a message that decodes as a plant_state."""
    from services.messages import encode
    from services.nodes.signals import rest_state

    s = rest_state()
    b = encode(PlantState.make(3, 0.003, "plant", **{n: getattr(s, n) for n in PlantState.ARRAYS}))
    assert isinstance(decode(b, PlantState), PlantState)
    assert state_payload_bytes() == len(b)


def test_round_trips_between_two_processes_report_cpu_and_latency(capsys):
    """Two processes, 300 timed round trips: the JSON line's figures are the ones measured
    (positive CPU on both sides, per message the mean of the two per round trip, p99 at or
    above p50, a round trip longer than zero and shorter than the 2 s answer limit)."""
    rc = bench_wire(["--json", "--round-trips", "300"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(lines) == 1, lines
    r = json.loads(lines[0])
    assert r["round_trips"] == 300 and r["payload_bytes"] == state_payload_bytes() and r["lowlatency"] is True
    cpu = r["cpu_us_per_round_trip"]
    assert cpu["ping"] > 0 and cpu["pong"] > 0, cpu
    assert r["cpu_us_per_message"] == pytest.approx((cpu["ping"] + cpu["pong"]) / 2, abs=0.01)
    assert 0 < r["rtt_us"]["p50"] <= r["rtt_us"]["p99"] < 2e6, r["rtt_us"]


@pytest.mark.parametrize("argv, what", [(["--round-trips", "0"], "--round-trips must be"),
                                        (["--payload", "0"], "--payload must be")])
def test_bad_sizes_are_one_line_errors(capsys, argv, what):
    with pytest.raises(SystemExit) as e:
        bench_wire(argv)
    assert e.value.code == 2
    assert what in capsys.readouterr().err
