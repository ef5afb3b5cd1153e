"""Timing series in fixed memory (services.samples)."""

from __future__ import annotations

import numpy as np
import pytest

from services.samples import Samples


def test_keeps_the_newest_values_in_order():
    s = Samples(5)
    assert len(s) == 0 and s.values().size == 0
    for x in range(3):
        s.append(x)
    np.testing.assert_array_equal(s.values(), [0, 1, 2])
    for x in range(3, 13):
        s.append(x)
    assert len(s) == 5 and s.count == 13
    np.testing.assert_array_equal(s.values(), [8, 9, 10, 11, 12])
    s.values()[0] = -1  # a copy
    assert s.values()[0] == 8


def test_memory_does_not_grow_with_the_run():
    s = Samples(1000)
    buf = s._buf
    for x in range(100_000):
        s.append(float(x))
    assert s._buf is buf and s._buf.nbytes == 8000  # the same preallocated ring
    assert s.values()[-1] == 99_999.0 and s.values()[0] == 99_000.0


def test_refuses_a_non_positive_capacity():
    with pytest.raises(ValueError, match="capacity"):
        Samples(0)
