"""Tracking errors of a run, scored on the plant's exact state (docs/design.md §1.9).

    r = run_lockstep(NodeConfig(scenario="realistic"))
    E = tracking_errors(reference, r["truth_states"])          # true errors
    E_meas = tracking_errors(reference, r["states"], measured=True)  # what the sensors say

Rows are ticks. Joint references: columns [e_q (7), e_pose (3)] = desired - actual [rad,
m]; EE references: [e_ee (3), e_pose (3)] with e_ee = desired - actual EE position in
the world [m] (e_pose = 0 where the reference has no platform target, i.e. ee mode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vdc_core.task import Reference


def tracking_errors(ref: Reference, states: Sequence[Any], measured: bool = False) -> np.ndarray:
    """desired - actual per tick, from TrueState-like records (tick, t, q, pose, ee_pose).

    Args:
        ref: the reference the controllers tracked.
        states: exact states (`plant.truth`, `sim/truth` messages); or, with measured=True,
            sensor states, whose pose is the localisation fix and whose link angle is the
            estimate from the motor side (RobotState.q_est; joint errors only then).
    """
    rows = []
    for s in states:
        d = ref.desired(s.t)
        e_pose = d.q_p - np.asarray(s.pose)
        if d.mode == "joint":
            rows.append(np.concatenate([d.q - np.asarray(s.q_est if measured else s.q), e_pose]))
        else:
            if d.mode == "ee":
                e_pose = np.zeros(3)
            rows.append(np.concatenate([d.x_ee - np.asarray(s.ee_pose[:3]), e_pose]))
    return np.array(rows)


def rms(E: np.ndarray) -> np.ndarray:
    """Column RMS."""
    return np.sqrt((E**2).mean(axis=0))
