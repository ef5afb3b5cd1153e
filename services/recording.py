"""Plant states of a run as arrays (field -> (N, ...) array, plus tick and t)."""

from __future__ import annotations

import numpy as np

from services.messages import PlantState


def states_to_arrays(states: list[PlantState]) -> dict[str, np.ndarray]:
    arrays = {n: np.stack([getattr(s, n) for s in states]) for n in PlantState.ARRAYS} if states else {}
    arrays["tick"] = np.array([s.tick for s in states], dtype=np.int64)
    arrays["t"] = np.array([s.t for s in states], dtype=float)
    return arrays


def save_states(path: str, states: list[PlantState]) -> None:
    """All recorded plant states as one .npz (see `states_to_arrays`)."""
    with open(path, "wb") as f:
        np.savez(f, **states_to_arrays(states))
