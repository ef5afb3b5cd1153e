"""vdc_core.hold.HoldWindow: the safe stop's set point is the mean of the newest states."""

from __future__ import annotations

import numpy as np
import pytest

from vdc_core.hold import HOLD_KD, HOLD_KP, HOLD_WINDOW_TICKS, HoldWindow


def test_the_set_point_is_the_mean_of_the_newest_window():
    rng = np.random.default_rng(3)
    phi, tau = rng.normal(size=(2 * HOLD_WINDOW_TICKS + 37, 7)), rng.normal(size=(2 * HOLD_WINDOW_TICKS + 37, 7))
    w = HoldWindow()
    for k in range(len(phi)):
        w.push(phi[k], tau[k])
        if k in (0, 41, HOLD_WINDOW_TICKS - 1, len(phi) - 1):  # fewer than the window, full, wrapped
            lo = max(0, k + 1 - HOLD_WINDOW_TICKS)
            h = w.hold()
            assert len(w) == k + 1 - lo
            np.testing.assert_allclose(h.phi0, phi[lo:k + 1].mean(axis=0), rtol=0, atol=1e-14)
            np.testing.assert_allclose(h.tau0, tau[lo:k + 1].mean(axis=0), rtol=0, atol=1e-14)
            assert list(h.kp) == list(HOLD_KP) and list(h.kd) == list(HOLD_KD)


def test_the_window_copies_what_it_is_given_and_clears():
    w = HoldWindow(3)
    assert w.hold() is None  # nothing to hold yet
    v = np.ones(7)
    w.push(v, 2 * v)
    v[:] = 5.0  # the caller's buffer is reused (the plant's state vectors)
    h = w.hold()
    assert np.array_equal(h.phi0, np.ones(7)) and np.array_equal(h.tau0, np.full(7, 2.0))
    w.clear()
    assert len(w) == 0 and w.hold() is None


def test_a_window_needs_a_tick():
    with pytest.raises(ValueError, match="at least 1 tick"):
        HoldWindow(0)
