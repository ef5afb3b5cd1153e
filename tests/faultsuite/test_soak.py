"""The soak's figures (faultsuite.soak); the 30-minute run itself is documented, not run here."""

from __future__ import annotations

import gc
import os

import numpy as np
import pytest

from faultsuite.soak import _slope_per_h, case_soak, rss_mb


def test_slope_is_the_least_squares_rate_per_hour():
    t = np.arange(0.0, 1800.0, 30.0)
    y = 100.0 + 4.0 * t / 3600.0 + np.where(np.arange(len(t)) % 2, 0.01, -0.01)
    assert abs(_slope_per_h(t, y) - 4.0) < 0.05
    y[3] = np.nan  # a process gone for a window: skipped, not poisoning the fit
    assert abs(_slope_per_h(t, y) - 4.0) < 0.05
    assert np.isnan(_slope_per_h(t[:2], y[:2]))


def test_rss_of_a_live_and_of_a_missing_process():
    gc.collect()  # an earlier test's garbage freed now, not while `big` is measured (CI read 38 of 50 MB)
    mine = rss_mb(os.getpid())
    assert 10.0 < mine < 4000.0
    big = np.ones(200_000_000 // 8)  # 200 MB touched: what other threads free meanwhile is small beside it
    assert rss_mb(os.getpid()) - mine > 160.0
    del big
    assert np.isnan(rss_mb(2**22 + 12345))


@pytest.mark.slow
@pytest.mark.realtime
def test_short_soak_reports_memory_latency_and_rate():
    """10 s in 2 s windows (the figures' plumbing; growth needs the long run)."""
    case = case_soak(minutes=1 / 6, window_s=2.0)
    f = case.figures
    assert "error" not in f, f
    assert f["windows"] >= 5 and f["loop_never_stopped"]
    assert set(f["rss_slope_mb_per_h"]) == {"plant", "platform", "arm", "admittance"}
    assert all(np.isfinite(v) for v in f["rss_slope_mb_per_h"].values())
    assert all(100.0 < a < 1000.0 for a, _ in f["rss_first_last_mb"].values())  # measured 160-290 MB
    assert 0.0 < f["latency_p50_us"] < 5000.0  # measured 0.6-1.6 ms on a host 2.8x slower than usual
    assert 0.0 < f["rate_hz_median"] < 1050.0  # paced: never faster than real time (1 kHz)
