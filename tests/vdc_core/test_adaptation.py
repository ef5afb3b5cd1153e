"""The projection function of Definition 2 (eqs. 27-28) in discrete time."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vdc_core.adaptation import projection_step, projection_step_literal
from vdc_core.jit import clamp_step


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_estimates_stay_in_bounds_and_inequality_28_holds(seed):
    rng = np.random.default_rng(seed)
    n, dt = 20, 1e-3
    lo = rng.uniform(-2, 0, n)
    hi = lo + rng.uniform(0.0, 3, n)  # includes a = b
    rho = rng.uniform(0.1, 100, n)
    P = lo + rng.uniform(0, 1, n) * (hi - lo)
    constants = lo[None] + np.linspace(0, 1, 7)[:, None] * (hi - lo)[None]  # P_c in [a, b]
    for _ in range(300):
        s = rng.normal(scale=rng.choice([0.1, 10, 1e4]), size=n)  # large s hits the bounds
        P_new = projection_step(P, s, rho, lo, hi, dt)
        assert np.all(P_new >= lo) and np.all(P_new <= hi)
        dP = (P_new - P) / dt
        # (28) in its discrete (projected) form: (P_c - P+) (s - dP/k) <= 0 for every P_c
        assert np.all((constants - P_new) * (s - dP / rho) <= 1e-9 * (1 + np.abs(s)))
        np.testing.assert_allclose(P_new, projection_step_literal(P, s, rho, lo, hi, dt), rtol=0, atol=1e-12)
        P_jit = P.copy()
        clamp_step(P_jit, s, rho, lo, hi, dt)  # the compiled update of the control steps
        np.testing.assert_array_equal(P_jit, P_new)
        P = P_new


def test_kappa_freezes_at_the_bounds():
    lo, hi, rho = np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.ones(2)
    P = np.array([0.0, 1.0])
    out = projection_step(P, np.array([-5.0, 5.0]), rho, lo, hi, 1e-3)  # pushing outwards
    np.testing.assert_array_equal(out, P)
    out = projection_step(P, np.array([5.0, -5.0]), rho, lo, hi, 1e-3)  # pushing inwards moves
    np.testing.assert_allclose(out, [5e-3, 1 - 5e-3])


def test_zero_gain_freezes_estimates():
    P = np.array([0.3])
    assert projection_step(P, np.array([1e6]), np.zeros(1), np.zeros(1), np.ones(1), 1e-3)[0] == 0.3
