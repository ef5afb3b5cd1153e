"""Adaptive estimates kept across a node restart: saved at a low rate, loaded at start.

A controller node killed and restarted by its supervisor (`wmm up`) starts from the
estimates it had learnt instead of the nominal table. Only estimates are kept (filters and
required-velocity integrators re-initialise from the measurements). A file that does not
fit (shape, non-finite values, outside the projection bounds) is ignored and logged.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("wmm.persist")

SAVE_PERIOD_S = 1.0  # estimates move on the time scale of seconds


def _estimates(controller: Any) -> np.ndarray | None:
    state = getattr(controller, "state", None)
    theta = getattr(state, "theta", None)
    return theta if isinstance(theta, np.ndarray) else None


class EstimateStore:
    """`<dir>/<node>.npy` holds a node's flat estimate vector (controller.state.theta)."""

    def __init__(self, directory: str | Path, node: str) -> None:
        self.path = Path(directory) / f"{node}.npy"
        self.node = node

    def save(self, controller: Any) -> bool:
        theta = _estimates(controller)
        if theta is None:
            return False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp.npy")
        np.save(tmp, np.array(theta, dtype=float))
        os.replace(tmp, self.path)  # atomic: a crash never leaves half a file
        return True

    def load_into(self, controller: Any) -> bool:
        """Replace the controller's estimates with the saved ones if they fit; True if loaded."""
        theta = _estimates(controller)
        if theta is None or not self.path.exists():
            return False
        try:
            saved = np.load(self.path)
        except (OSError, ValueError) as e:
            log.warning("saved estimates unreadable, starting from nominal",
                        extra={"fields": {"node": self.node, "path": str(self.path), "error": str(e)}})
            return False
        params = getattr(controller, "params", None)
        lo, hi = getattr(params, "lower", None), getattr(params, "upper", None)
        ok = saved.shape == theta.shape and np.isfinite(saved).all()
        if ok and lo is not None and hi is not None:
            ok = bool(np.all(saved >= lo) and np.all(saved <= hi))
        if not ok:
            log.warning("saved estimates do not fit this controller, starting from nominal",
                        extra={"fields": {"node": self.node, "path": str(self.path)}})
            return False
        controller.state.theta = saved.copy()
        log.info("estimates loaded", extra={"fields": {"node": self.node, "path": str(self.path)}})
        return True
