"""Butterworth low-pass (Section V-A) against scipy, and the filtered differentiators."""

import numpy as np
import pytest
import scipy.signal as ss

from vdc_core.filters import butterworth_lowpass, derivative_initial_state, filtered_derivative


def _run(f, u, x0=None):
    x = np.zeros((f.order, 1)) if x0 is None else x0
    y = np.empty(len(u))
    for k, uk in enumerate(u):
        x, yk = f.step(x, np.array([uk]))
        y[k] = yk[0]
    return y


@pytest.mark.parametrize("fc,dt", [(3.0, 1e-3), (10.0, 1e-3), (3.0, 2e-3)])
def test_lowpass_matches_scipy_butter(fc, dt):
    u = np.random.default_rng(0).normal(size=3000)
    b, a = ss.butter(4, fc, fs=1 / dt)
    np.testing.assert_allclose(_run(butterworth_lowpass(fc, dt), u), ss.lfilter(b, a, u), atol=1e-9)


def test_lowpass_dc_gain_and_minus_3db_at_cutoff():
    f = butterworth_lowpass(3.0, 1e-3)
    x = f.initial_state(np.array([2.5]))
    assert abs(f.step(x, np.array([2.5]))[1][0] - 2.5) < 1e-12
    t = np.arange(20000) * 1e-3
    y = _run(f, np.sin(2 * np.pi * 3.0 * t))
    assert abs(np.abs(y[10000:]).max() - 1 / np.sqrt(2)) < 5e-3


def test_derivative_of_ramp_and_sine():
    dt = 1e-3
    t = np.arange(6000) * dt
    d1 = filtered_derivative(3.0, dt)
    y = _run(d1, 0.7 * t + 1.0, derivative_initial_state(d1, np.array([1.0])))
    assert abs(y[-1] - 0.7) < 1e-9  # exact slope once settled
    d2 = filtered_derivative(3.0, dt, derivative=2)
    y2 = _run(d2, 0.5 * t**2, derivative_initial_state(d2, np.array([0.0]), 2))
    assert abs(y2[-1] - 1.0) < 1e-6
    w = 2 * np.pi * 0.2
    y = _run(d1, np.sin(w * t))
    # amplitude of a 0.2 Hz sine's derivative within 1 % (far below the 3 Hz cutoff)
    assert abs(np.abs(y[3000:]).max() / w - 1) < 1e-2


def test_rejects_bad_cutoff():
    with pytest.raises(ValueError, match="Nyquist"):
        butterworth_lowpass(600.0, 1e-3)


def test_compiled_filter_step_equals_state_space_step():
    from vdc_core.jit import filter_step

    f = filtered_derivative(3.0, 1e-3)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(f.order, 5))
    x_jit = x.copy()
    for _ in range(50):
        u = rng.normal(size=5)
        x, y = f.step(x, u)
        y_jit = np.empty(5)
        filter_step(f.A, f.B, f.C, f.D, x_jit, u, y_jit)
        np.testing.assert_allclose(y_jit, y, atol=1e-12)
        np.testing.assert_allclose(x_jit, x, atol=1e-12)
