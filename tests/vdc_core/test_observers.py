"""The law's rate observers (vdc_core.observers) on closed forms: pole placement, exact
tracking of what their model describes, a constant model error removed, and the noise
they pass against the 1 ms difference they replace."""

import numpy as np
import pytest

from vdc_core.controllers import ArmController
from vdc_core.observers import MotorRateObserver, RateTracker, current_estimator_gain

DT = 1e-3


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("omega", [50.0, 150.0, 300.0, 1000.0])
def test_error_dynamics_poles_sit_at_exp_minus_omega_dt(order, omega):
    A = np.eye(order) + np.diag(np.full(order - 1, DT), 1)
    L = current_estimator_gain(A, omega, DT)
    C = np.eye(order)[0]
    poles = np.linalg.eigvals((np.eye(order) - np.outer(L, C)) @ A)
    # a repeated pole is ill-conditioned: its eigenvalues spread as eps^(1/order)
    np.testing.assert_allclose(np.sort_complex(poles).real, np.exp(-omega * DT), atol=1e-4)
    np.testing.assert_allclose(np.poly(poles), np.poly(np.full(order, np.exp(-omega * DT))), atol=1e-12)


@pytest.mark.parametrize("f", [2.0, 10.0])
def test_rate_tracker_follows_a_ramp_exactly_and_a_sine_as_its_second_order_prototype(f):
    omega = 300.0
    tr = RateTracker(1, DT, omega)
    t = np.arange(3000) * DT
    ramp = [tr.step(np.array([0.3 + 0.7 * tk]), np.array([0.0]))[0] for tk in t]
    assert abs(ramp[-1] - 0.7) < 1e-9  # no error on a constant rate
    # on a sine, the rate is the true rate through omega^2 / (s + omega)^2: fit the
    # steady-state output's gain and phase against that continuous prototype (the state
    # of the Euler model is the forward difference: half a tick ahead, exp(j w dt / 2))
    tr = RateTracker(1, DT, omega)
    wf = 2 * np.pi * f
    w = np.array([tr.step(np.array([np.sin(wf * tk)]), np.array([wf]))[0] for tk in t])[1000:]
    tt = t[1000:]
    basis = np.column_stack([np.cos(wf * tt), -np.sin(wf * tt)])  # wf cos(wt + p) = wf (cos cos p - sin sin p)
    c, s = np.linalg.lstsq(wf * basis, w, rcond=None)[0]
    proto = omega**2 / (1j * wf + omega) ** 2 * np.exp(0.5j * wf * DT)
    assert abs(np.hypot(c, s) - abs(proto)) < 0.01
    assert abs(np.degrees(np.arctan2(s, c) - np.angle(proto))) < 0.3


def _motor_plant(B, fv, k, steps, rng, d_extra=0.0):
    """A rotor on a spring to a fixed link (Euler at DT, the observer's own model) with
    viscous friction and an unmodelled constant torque d_extra."""
    phi, w = 0.0, 0.0
    out = []
    for kk in range(steps):
        tau = 2.0 * np.sin(2 * np.pi * 7 * kk * DT) + 0.5 * rng.normal()
        tau_t = k * phi
        out.append((phi, w, tau, tau_t))
        acc = (tau - tau_t - fv * w + d_extra) / B
        phi, w = phi + DT * w, w + DT * acc
    return out


def test_motor_observer_is_exact_on_its_own_model_and_removes_a_constant_model_error():
    rng = np.random.default_rng(3)
    B, fv, k = 0.4, 3.7, 16000.0
    for d_extra, tol in ((0.0, 1e-9), (1.5, 1e-3)):
        obs = MotorRateObserver(1, DT, 300.0)
        run = _motor_plant(B, fv, k, 3000, rng, d_extra)
        err = []
        for kk in range(1, len(run)):
            phi, w, _, _ = run[kk]
            _, _, tau_prev, tau_t_prev = run[kk - 1]
            if kk == 1:
                obs.step(np.array([run[0][0]]), np.array([run[0][1]]), 0, 0, 1, 0, 0)
            est = obs.step(np.array([phi]), np.array([0.0]), np.array([tau_prev]), np.array([tau_t_prev]),
                           np.array([B]), np.array([fv]), np.array([0.0]))
            err.append(est[0] - w)
        # with d_extra the third state converges to d_extra / B and the rate error to 0
        assert np.abs(err[-500:]).max() < tol, d_extra


def test_a_step_after_missed_ticks_predicts_through_them_instead_of_reading_a_rate_spike():
    """A measurement `ticks` ticks after the last one: the observers predict through the
    ticks they did not see. On what their model describes exactly (a ramp; a rotor whose
    held torque is known) the rate stays exact across the gap; read as one tick, the same
    gap's motion is a spike of the rate."""
    rate = 0.7
    tr, one = RateTracker(1, DT, 300.0), RateTracker(1, DT, 300.0)
    for kk in range(2000):
        for o in (tr, one):
            o.step(np.array([0.3 + rate * kk * DT]), np.array([0.0]))
    for gap in (2, 3, 7):
        kk += gap
        after = tr.step(np.array([0.3 + rate * kk * DT]), np.array([0.0]), ticks=gap)[0]
        assert abs(after - rate) < 1e-9, gap
    spike = one.step(np.array([0.3 + rate * 2000 * DT]), np.array([0.0]))[0]  # one tick: exact too
    assert abs(spike - rate) < 1e-9
    spike = one.step(np.array([0.3 + rate * 2002 * DT]), np.array([0.0]))[0]  # two ticks read as one
    assert abs(spike - rate) > 0.05 * rate  # 6.7 % at the first step, against 1e-9 predicted through

    # the rotor of _motor_plant with its torque held over the gap (as the plant holds it)
    B, fv, k = 0.4, 3.7, 16000.0
    obs = MotorRateObserver(1, DT, 300.0)
    phi, w = 0.0, 0.0
    tau_t = 0.0
    obs.step(np.array([phi]), np.array([w]), 0, 0, 1, 0, 0)
    tau = 0.0
    errs = []
    for kk in range(1, 3000):
        gap = 3 if kk % 10 == 0 else 1
        tau_prev, tau_t_prev = tau, tau_t  # what the observer knows: the last step's torque and spring torque
        for _ in range(gap):  # the plant holds tau; the spring torque the observer saw stays its input
            acc = (tau_prev - tau_t_prev - fv * w) / B
            phi, w = phi + DT * w, w + DT * acc
        est = obs.step(np.array([phi]), np.array([0.0]), np.array([tau_prev]), np.array([tau_t_prev]),
                       np.array([B]), np.array([fv]), np.array([0.0]), ticks=gap)
        errs.append(est[0] - w)
        tau, tau_t = 2.0 * np.sin(2 * np.pi * 7 * kk * DT), k * phi
    assert np.abs(errs[-500:]).max() < 1e-9


def test_observers_pass_far_less_angle_noise_above_50_hz_than_the_1_ms_difference():
    rng = np.random.default_rng(5)
    n = 20000
    noise = 2e-5 * rng.normal(size=n)  # the Gen3-class 20 urad angle noise (plant_sim/noise.py)
    diff = np.diff(noise) / DT
    tr, mo = RateTracker(1, DT, 300.0), MotorRateObserver(1, DT, 300.0)
    z = np.zeros(1)
    one = np.ones(1)
    w_tr = np.array([tr.step(noise[k:k + 1], z)[0] for k in range(n)])
    w_mo = np.array([mo.step(noise[k:k + 1], z, z, z, 0.4 * one, z, z)[0] for k in range(n)])

    def hf(x):
        F = np.fft.rfft(x - x.mean())
        F[np.fft.rfftfreq(len(x), DT) <= 50.0] = 0
        return np.sqrt(np.mean(np.fft.irfft(F, n=len(x)) ** 2))

    assert hf(w_tr) < 0.1 * hf(diff)
    assert hf(w_mo) < 0.25 * hf(diff)


def test_a_live_edit_retunes_the_observers_and_keeps_their_state():
    arm = ArmController()
    arm.link_rate.x = np.ones((2, 7))
    arm.set_gains({"omega_motor": 200.0, "omega_link": 80.0})
    assert arm.motor_rate.omega == 200.0 and arm.link_rate.omega == 80.0
    np.testing.assert_array_equal(arm.link_rate.x, 1.0)
    with pytest.raises(ValueError, match="omega_link"):
        arm.set_gains({"omega_link": 0.0})


def _motor_numpy(x, L, dt, phi_meas, tau_prev, tau_t_prev, rotor, f_v, f_c):
    """MotorRateObserver's step in numpy, as it reads (the compiled step must equal it)."""
    phi, w, d = x
    accel = (tau_prev - tau_t_prev - f_v * w - f_c * np.sign(w)) / rotor + d
    phi_p, w_p = phi + dt * w, w + dt * accel
    r = phi_meas - phi_p
    return np.vstack([phi_p + L[0] * r, w_p + L[1] * r, d + L[2] * r])


def _tracker_numpy(x, L, dt, angle):
    a_p = x[0] + dt * x[1]
    r = angle - a_p
    return np.vstack([a_p + L[0] * r, x[1] + L[1] * r])


def test_compiled_steps_equal_their_numpy_forms_bit_for_bit():
    rng = np.random.default_rng(8)
    n = 7
    mo, tr = MotorRateObserver(n, DT, 300.0), RateTracker(n, DT, 300.0)
    mo.step(rng.normal(size=n), rng.normal(size=n), *(np.zeros(n),) * 2, np.ones(n), *(np.zeros(n),) * 2)
    tr.step(rng.normal(size=n), rng.normal(size=n))
    for _ in range(200):
        args = (rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), rng.uniform(0.2, 0.5, n),
                rng.uniform(0, 5, n), rng.uniform(0, 0.3, n))
        want = _motor_numpy(mo.x.copy(), mo.L, DT, *args)
        mo.step(args[0], np.zeros(n), *args[1:])
        np.testing.assert_array_equal(mo.x, want)
        angle = rng.normal(size=n)
        want = _tracker_numpy(tr.x.copy(), tr.L, DT, angle)
        tr.step(angle, np.zeros(n))
        np.testing.assert_array_equal(tr.x, want)
