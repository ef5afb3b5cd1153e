"""Estimates survive a node restart: saved atomically, loaded only when they fit."""

from __future__ import annotations

import numpy as np

from services.persist import EstimateStore
from vdc_core.controllers import ArmController, PlatformController


def test_saved_estimates_are_loaded_by_a_fresh_controller(tmp_path):
    a = ArmController()
    rng = np.random.default_rng(0)
    span = a.params.upper - a.params.lower
    a.state.theta = a.params.lower + rng.uniform(0.2, 0.8, span.shape) * span  # "learnt" values
    store = EstimateStore(tmp_path, "arm")
    assert store.save(a)
    fresh = ArmController()
    assert not np.array_equal(fresh.state.theta, a.state.theta)
    assert store.load_into(fresh)
    np.testing.assert_array_equal(fresh.state.theta, a.state.theta)


def test_estimates_that_do_not_fit_are_refused(tmp_path):
    store = EstimateStore(tmp_path, "arm")
    a = ArmController()
    bad = a.params.upper + 1.0  # outside every projection bound
    np.save(tmp_path / "arm.npy", bad)
    nominal = a.state.theta.copy()
    assert not store.load_into(a)
    np.testing.assert_array_equal(a.state.theta, nominal)
    np.save(tmp_path / "arm.npy", np.zeros(3))  # wrong shape
    assert not store.load_into(a)
    p = PlatformController(trajectory="hold")  # another node's file never fits
    np.save(tmp_path / "arm.npy", nominal)
    assert not EstimateStore(tmp_path, "arm").load_into(p)
    (tmp_path / "arm.npy").write_bytes(b"garbage")
    assert not store.load_into(a)
