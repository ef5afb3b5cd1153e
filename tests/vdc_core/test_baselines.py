"""The baseline laws (vdc_core.baselines): closed forms, bounds, the nominal-model oracle."""

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from vdc_core.baselines import (
    AsmcParams,
    AsmcState,
    CtcParams,
    NnsmcParams,
    NnsmcState,
    PidParams,
    PidState,
    asmc_step,
    ctc_arm_torque,
    nnsmc_step,
    pid_step,
    rbf_features,
)
from vdc_core.model import gen3_chain

n = 3
one = np.ones(n)
vec = st.lists(st.floats(-10, 10), min_size=n, max_size=n).map(np.array)


@given(vec, vec, vec)
def test_pid_is_its_formula_and_the_integral_is_clamped(e, de, ddr):
    p = PidParams(kp=2 * one, ki=3 * one, kd=0.5 * one, i_limit=0.1 * one, m_ff=0.7 * one)
    s, u = pid_step(p, PidState(np.zeros(n)), e, de, ddr, 1e-3)
    i = np.clip(3 * e * 1e-3, -0.1, 0.1)
    assert np.allclose(s.i_term, i)
    assert np.allclose(u, 2 * e + i + 0.5 * de + 0.7 * ddr)
    for _ in range(500):  # a persistent error winds the integral only up to its bound
        s, u = pid_step(p, s, e, de, ddr, 1e-2)
    assert np.all(np.abs(s.i_term) <= 0.1 + 1e-15)


def _asmc():
    return AsmcParams(lam=5 * one, K=2 * one, m=one, phi=0.1 * one, gamma_k=10 * one, k_max=0.5 * one, sigma_k=0.1,
                      gamma_b=50 * one, b_max=1.0 * one)


@settings(max_examples=30)
@given(st.lists(vec, min_size=1, max_size=50))
def test_asmc_estimates_stay_in_their_bounds(errs):
    p, s = _asmc(), AsmcState(np.zeros(n), np.zeros(n))
    for e in errs:
        s, u = asmc_step(p, s, e, -e, np.zeros(n), 0.05)
        assert np.all((s.k_hat >= 0) & (s.k_hat <= 0.5)) and np.all(np.abs(s.b_hat) <= 1.0)
        assert np.all(np.isfinite(u))


def test_asmc_on_the_sliding_surface_is_pure_feedforward():
    p, s0 = _asmc(), AsmcState(0.3 * one, 0.2 * one)
    e = np.array([0.1, -0.2, 0.3])
    de = -5 * e  # s = de + lam e = 0: no feedback, no switching, no adaptation of b
    s, u = asmc_step(p, s0, e, de, np.ones(n), 1e-3)
    assert np.allclose(u, one * (1 + 5 * de) + 0.2)
    assert np.allclose(s.b_hat, 0.2)


def test_nnsmc_learns_a_constant_disturbance_into_the_unit_neuron():
    """The closed loop m x'' = u + d with d constant: the network cancels d (the unit neuron
    ends near -d) and the error goes to zero."""
    rng = np.random.default_rng(0)
    p = NnsmcParams(lam=4 * one, K=4 * one, m=one, eta=0.01 * one, phi_s=0.05 * one, centres=rng.normal(size=(8, n)),
                    width=one, gamma=20.0, sigma=0.0, w_max=10.0)
    s = NnsmcState(np.zeros((9, n)))
    d = np.array([1.0, -2.0, 0.5])
    x, v, dt = np.zeros(n), np.zeros(n), 1e-3
    for _ in range(20000):
        s, u = nnsmc_step(p, s, -x, -v, np.zeros(n), x, dt)
        v = v + (u + d) * dt
        x = x + v * dt
    assert np.all(np.abs(x) < 1e-3), x
    assert np.allclose(s.W[-1] + rbf_features(p, x)[:-1] @ s.W[:-1], -d, atol=0.05)


def test_ctc_is_the_nominal_inverse_dynamics():
    """Zero error: RNEA(q, dq, ddr) + B ddr, checked against M(q) a + nle(q, dq)."""
    c = gen3_chain()
    data = c.pin_model.createData()
    rng = np.random.default_rng(1)
    q, dq, ddr = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    p = CtcParams(kp=100 * np.ones(7), kd=20 * np.ones(7))
    tau = ctc_arm_torque(c.pin_model, data, c.rotor_inertia, p, q, dq, np.zeros(7), np.zeros(7), ddr)
    M = pin.crba(c.pin_model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    assert np.allclose(tau, (M + np.diag(c.rotor_inertia)) @ ddr + pin.nonLinearEffects(c.pin_model, data, q, dq))
    e = rng.normal(size=7) * 1e-2
    tau_e = ctc_arm_torque(c.pin_model, data, c.rotor_inertia, p, q, dq, e, np.zeros(7), ddr)
    assert np.allclose(tau_e - tau, (M + np.diag(c.rotor_inertia)) @ (100 * e))


def test_the_actuator_interface_damps_the_spring_torque_rate():
    """Two ticks at the same state and reference that differ only in the torque sensors: the
    command differs by -d_torque * d(tau_t)/dt, for every baseline (ctc has no law state, so
    the rest of its command repeats exactly; the others' integral / adaptive state moves
    by a tick, which the same pair without a torque change measures)."""
    from vdc_core.baselines.controllers import BaselineArmController
    from vdc_core.robot_params import Q_PAPER0
    from vdc_core.signals import ArmSensors, VelocityElement

    q = np.array(Q_PAPER0, dtype=float)
    vel = VelocityElement(np.zeros(6), np.zeros(6), np.zeros(6), q + 1e-3, np.zeros(7), np.zeros(7))
    step_tau = np.linspace(-2.0, 2.0, 7) * 1e-3  # N m in one tick: 2 N m/s at most

    def two_ticks(kind, dtau):
        c = BaselineArmController(kind)
        tau0 = np.full(7, 5.0)
        # the motor side winds up with the torque, so the link side it estimates stays at q
        a = c.step(ArmSensors(q + tau0 / c.k_f, np.zeros(7), tau0), vel, telemetry=False).tau
        tau1 = tau0 + dtau
        b = c.step(ArmSensors(q + tau1 / c.k_f, np.zeros(7), tau1), vel, telemetry=False).tau
        return b - a, c.gains.d_torque

    for kind in ("pid", "asmc", "nnsmc", "ctc"):
        moved, d = two_ticks(kind, step_tau)
        still, _ = two_ticks(kind, np.zeros(7))
        assert d > 0
        np.testing.assert_allclose(moved - still, -d * step_tau / 1e-3, atol=1e-9)


def test_a_non_finite_torque_reading_does_not_reach_the_command():
    """A NaN from one torque sensor: that joint's damping term is zero for the tick, the
    command stays finite, and the next finite reading differences against the last good one."""
    from vdc_core.baselines.controllers import BaselineArmController
    from vdc_core.robot_params import Q_PAPER0
    from vdc_core.signals import ArmSensors, VelocityElement

    q = np.array(Q_PAPER0, dtype=float)
    vel = VelocityElement(np.zeros(6), np.zeros(6), np.zeros(6), q, np.zeros(7), np.zeros(7))
    c = BaselineArmController("ctc")
    good = np.full(7, 5.0)
    c.step(ArmSensors(q, np.zeros(7), good), vel)
    bad = good.copy()
    bad[2] = np.nan
    out = c.step(ArmSensors(q, np.zeros(7), bad), vel)
    assert np.all(np.isfinite(out.tau)) and out.telemetry["tau_spring_damping"][2] == 0.0
    assert c._spring_torque_rate(ArmSensors(q, np.zeros(7), good))[2] == 0.0  # against the last good 5.0
