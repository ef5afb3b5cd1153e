"""The arm node tells its law how many ticks passed since its last step (the rate
observers predict through a gap: vdc_core.observers)."""

from __future__ import annotations

import numpy as np

from services import keys
from services.messages import VelocityElementMsg
from services.nodes.arm import ArmNode
from services.nodes.signals import rest_state
from services.safe_stop import STALE_TICKS
from vdc_core.controllers import ArmController


def test_the_arm_node_tells_its_law_how_many_ticks_passed():
    """Ticks since the last state stepped: 1 in lockstep, the gap after lost or passed-over
    states, and 1 again past the stale limit (the plant has stopped the robot by then)."""
    seen: list[int] = []

    class Recording(ArmController):
        def step(self, meas, vel, telemetry=True, ticks=1):
            seen.append(ticks)
            return super().step(meas, vel, telemetry, ticks)

    node = ArmNode(controller=Recording())
    s = rest_state()
    z6, z7 = np.zeros(6), np.zeros(7)
    for k in (0, 1, 2, 5, 6, 6 + STALE_TICKS, 7 + 2 * STALE_TICKS):
        ve = VelocityElementMsg.make(k - 1, 0.0, "platform", V=z6, V_r=z6, dV_r=z6, q_r=s.theta, dq_r=z7, ddq_r=z7)
        node.step(k, {keys.STATE: s, keys.VELOCITY: ve})
    assert seen == [1, 1, 1, 3, 1, STALE_TICKS, 1]
