"""The reference's own time (vdc_core.reference_clock) and the time-scaled reference."""

from __future__ import annotations

import numpy as np

from vdc_core.reference_clock import ReferenceClock
from vdc_core.task import make_reference, time_scaled

DT = 1e-3


def _trace(clock: ReferenceClock, t0: float, t1: float, events: dict[int, str]) -> np.ndarray:
    """(t, s, sigma, dsigma) per tick from t0 to t1; events: tick index -> "hold" / "release"."""
    rows = []
    for i, t in enumerate(np.arange(t0, t1, DT)):
        if events.get(i) == "hold":
            clock.hold()
        elif events.get(i) == "release":
            clock.release()
        rows.append((t, *clock.at(float(t))))
    return np.array(rows)


def test_running_clock_is_sim_time():
    clock = ReferenceClock()
    for t in (0.0, 0.5, 12.345):
        assert clock.at(t) == (t, 1.0, 0.0)


def test_hold_stops_at_the_latch_time_and_release_ramps_smoothly():
    clock = ReferenceClock(ramp_s=1.0)
    tr = _trace(clock, 0.0, 6.0, {1000: "hold", 3000: "release"})
    t, s, sig, dsig = tr.T
    clock2 = ReferenceClock()
    clock2.hold(0.8)  # an exact latch time in the past (the plant's announcement)
    assert clock2.at(1.0) == (0.8, 0.0, 0.0)
    np.testing.assert_allclose(s[1000:3001], s[1000])  # held
    assert abs(s[1000] - t[1000]) < 1e-12 and not sig[1000:3000].any()
    # the rate is the derivative of s, and dsigma the derivative of the rate (finite differences)
    fd = np.diff(s) / DT
    np.testing.assert_allclose(fd[3000:], 0.5 * (sig[3000:-1] + sig[3001:]), atol=2e-6)
    np.testing.assert_allclose(np.diff(sig)[3000:] / DT, 0.5 * (dsig[3000:-1] + dsig[3001:]), atol=5e-5)
    assert np.abs(np.diff(sig)[3000:]).max() < 2e-3  # from the release on, no rate step (1.875 / s peak)
    assert sig[3000] == 0.0 and sig[4001] == 1.0 and dsig[4001] == 0.0
    # after the ramp: sim time minus the time held and the ramp's lag of half its length
    np.testing.assert_allclose(s[4500:], t[4500:] - 2.0 - 0.5, atol=1e-9)


def test_release_while_running_and_hold_during_the_ramp():
    clock = ReferenceClock(ramp_s=1.0)
    clock.release()  # nothing held: no-op
    assert clock.at(2.0) == (2.0, 1.0, 0.0)
    tr = _trace(clock, 2.0, 5.0, {0: "hold", 500: "release", 1000: "hold", 1500: "release"})
    s = tr[:, 1]
    assert np.abs(np.diff(s)).max() <= DT + 1e-12  # never faster than real time, never a jump
    np.testing.assert_allclose(s[1000:1501], s[1000])


def test_time_scaled_reference_velocities_are_derivatives_along_the_warped_time():
    """Oracle: central differences of the positions along s(t) against the scaled velocities
    and accelerations, for the joint reference (analytic accelerations) and the dual one."""
    for name in ("joint", "dual1"):
        ref = make_reference(name)
        clock = ReferenceClock(ramp_s=1.0)
        clock.hold(3.0)
        clock.at(3.0)
        clock.release()
        ts = np.arange(3.0, 4.5, DT)
        ds = [time_scaled(ref.desired(s), sig, dsig) for s, sig, dsig in (clock.at(float(t)) for t in ts)]
        pos = np.array([np.concatenate([d.q_p, d.q, d.x_ee]) for d in ds])
        vel = np.array([np.concatenate([d.dq_p, d.dq, d.dx_ee]) for d in ds])
        fd = (pos[2:] - pos[:-2]) / (2 * DT)
        np.testing.assert_allclose(fd, vel[1:-1], atol=2e-6 * max(1.0, np.abs(vel).max()))
        assert np.abs(vel[0]).max() == 0.0  # the reference starts at rest
        if name == "joint":
            acc = np.array([np.concatenate([d.ddq_p, d.ddq]) for d in ds])
            fda = (vel[2:, :10] - vel[:-2, :10]) / (2 * DT)
            np.testing.assert_allclose(fda, acc[1:-1], atol=1e-4 * max(1.0, np.abs(acc).max()))
