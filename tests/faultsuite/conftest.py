"""Shared by the in-process fault tools' tests (skipped_steps, torque_delay)."""

from __future__ import annotations

import numpy as np
import pytest

from services.inprocess import run_lockstep
from services.nodes import NodeConfig

PLAIN_SECONDS = 0.3


@pytest.fixture(scope="session")
def plain_q() -> np.ndarray:
    """The true joint angles per tick of the plain lockstep run of PLAIN_SECONDS: the run a
    tool's wrapped run must equal bit for bit when it injects nothing."""
    plain = run_lockstep(NodeConfig(duration=PLAIN_SECONDS))
    return np.array([t.q for t in plain["truth_states"]])
