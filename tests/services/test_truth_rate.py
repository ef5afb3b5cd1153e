"""sim/truth on the wire: every TRUTH_EVERY ticks, and at least every TRUTH_PERIOD_S of wall
time when the loop runs slower than 1x (else the dashboard's 32 Hz scene starves: 12.5 Hz
at 0.25x); every tick when the run is recorded."""

from __future__ import annotations

import math

import numpy as np

from services import keys
from services.nodes import plant as plant_node
from services.nodes.plant import TRUTH_EVERY, TRUTH_PERIOD_S, PlantNode


def _truth_ticks(monkeypatch, wall_per_tick_s: float, ticks: int, record: bool = False) -> list[int]:
    clock = [100.0]
    monkeypatch.setattr(plant_node.time, "monotonic", lambda: clock[0])
    node = PlantNode(record=record)
    zero = {keys.ARM_TORQUE: None, keys.WHEEL_VELOCITY: None}
    out, got = node.start(), []
    for k in range(ticks + 1):
        got += [m.tick for s, m in out if s == keys.TRUTH]
        clock[0] += wall_per_tick_s
        out = node.step(k, zero)
    return got


def test_truth_is_decimated_by_ticks_at_1x_and_by_wall_time_below(monkeypatch):
    fast = _truth_ticks(monkeypatch, 0.2e-3, 100)  # 5x: the tick rule alone
    assert fast == list(range(0, 101, TRUTH_EVERY))
    dt = 2.0**-8  # ~0.26x, in exact binary steps: 20 ms is 5.12 ticks, so every 6th
    slow = _truth_ticks(monkeypatch, dt, 100)
    step = math.ceil(TRUTH_PERIOD_S / dt)
    assert set(fast) <= set(slow) and np.all(np.diff(slow) <= step)  # the tick rule still holds
    assert len(slow) <= 101 // step + 101 // TRUTH_EVERY + 2  # and no more often than the two rules
    assert _truth_ticks(monkeypatch, 4e-3, 30, record=True) == list(range(31))
