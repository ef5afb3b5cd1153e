"""Velocity observers for the arm law: rates whose content above the loops is bounded.

The Gen3 reports a joint rate that is its (motor-side) position differenced over the 1 ms
tick: white noise of 3e-2 rad/s over the whole 0-500 Hz band, which the law would multiply
by k_vphi and k_vq (docs/decisions.md 26, 27, 29). Two observers replace the one-tick
differences in the law:

* `MotorRateObserver`: the motor side of eq. (10), B ddphi = tau - tau_t - f_phi(dphi),
  driven by the command the law sent and the measured spring torque, corrected by the
  motor angle phi_hat = q_hat + tau_t / k_f_hat (vdc_core.estimation), with a third state that absorbs what the
  model misses (a constant acceleration: friction, rotor inertia and stiffness errors).
  What the model predicts passes without delay; only the model's error and the angle's
  noise go through the observer's band (decision 35).
* `RateTracker`: a second-order tracking differentiator of the link angle q_hat (no model),
  for the link-side rate (decision 36).

Both are "current" estimators (the correction uses this tick's measurement), with every
pole of the error dynamics at z = exp(-omega dt), gains by Ackermann's formula.

A step may come `ticks` ticks after the previous one: on a real-time host the law misses
a state that was lost or that it passed over to catch up. The observer then predicts
through the ticks it did not see, with no correction (the same kernel with a zero gain),
before this tick's predict-correct step. Correcting a one-tick prediction with a
multi-tick measurement instead read the gap's motion as a rate spike: with 45 % of the
arm's steps skipped, the command sat at joint 2's torque limit in 85 % of ticks
(`python -m faultsuite.skipped_steps`; docs/decisions.md 47).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vdc_core.jit import JIT


def current_estimator_gain(A: np.ndarray, omega: float, dt: float) -> np.ndarray:
    """Gain L of x = x_pred + L (y - C x_pred), C = [1, 0, ...], whose error dynamics
    (I - L C) A have every pole at exp(-omega dt) (Ackermann: L = phi(A) O^-1 e_n, with
    O the rows C A, C A^2, ..., C A^n)."""
    n = A.shape[0]
    p = math.exp(-omega * dt)
    coeffs = np.poly(np.full(n, p))  # (z - p)^n
    phi = sum(c * np.linalg.matrix_power(A, n - k) for k, c in enumerate(coeffs))
    C = np.eye(n)[0]
    O = np.array([C @ np.linalg.matrix_power(A, k + 1) for k in range(n)])
    e_n = np.eye(n)[-1]
    return phi @ np.linalg.solve(O, e_n)


class MotorRateObserver:
    """Motor angle, rate and a model-error acceleration per joint, link-side units.

    Args:
        n: joints. dt: tick [s]. omega: the error dynamics' bandwidth [rad/s].
    """

    def __init__(self, n: int, dt: float, omega: float) -> None:
        self.dt, self.omega = dt, omega
        self.A = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        self.L = current_estimator_gain(self.A, omega, dt)
        self._predict_only = np.zeros(3)  # the gain of a tick without a measurement
        self.x: np.ndarray | None = None  # (3, n): phi, dphi, model error [rad/s^2]

    def retune(self, omega: float) -> None:
        """A new bandwidth [rad/s]; the state carries over."""
        self.omega, self.L = omega, current_estimator_gain(self.A, omega, self.dt)

    def step(self, phi_meas: np.ndarray, dphi_start: np.ndarray, tau_prev: np.ndarray, tau_t_prev: np.ndarray,
             rotor: np.ndarray, f_v: np.ndarray, f_c: np.ndarray, ticks: int = 1) -> np.ndarray:
        """The motor rate [rad/s] (n,) after this tick's angle phi_meas = q_hat + tau_t / k_f_hat.

        tau_prev: the motor torque commanded last step (the plant has held it since);
        tau_t_prev: the last measured spring torque; rotor, f_v, f_c: the law's
        estimates of B, f_vphi and f_cphi. dphi_start: the rate used on the first tick.
        ticks: ticks since the previous step (module docstring).
        """
        if self.x is None:  # at the first measurement: its angle, the given rate, no model error
            self.x = np.vstack([phi_meas, dphi_start, np.zeros_like(phi_meas)]).astype(float)
            return self.x[1].copy()
        args = (np.asarray(phi_meas, float), np.asarray(tau_prev, float), np.asarray(tau_t_prev, float),
                np.asarray(rotor, float), np.asarray(f_v, float), np.asarray(f_c, float))
        for _ in range(ticks - 1):  # the ticks not seen: predicted only
            _motor_step(self.x, self._predict_only, self.dt, *args)
        _motor_step(self.x, self.L, self.dt, *args)
        return self.x[1].copy()


@njit(**JIT)
def _motor_step(x, L, dt, phi_meas, tau_prev, tau_t_prev, rotor, f_v, f_c):
    """One predict-correct step of MotorRateObserver in place (x: (3, n))."""
    for i in range(x.shape[1]):
        phi, w, d = x[0, i], x[1, i], x[2, i]
        accel = (tau_prev[i] - tau_t_prev[i] - f_v[i] * w - f_c[i] * np.sign(w)) / rotor[i] + d
        phi_p, w_p = phi + dt * w, w + dt * accel
        r = phi_meas[i] - phi_p
        x[0, i], x[1, i], x[2, i] = phi_p + L[0] * r, w_p + L[1] * r, d + L[2] * r


class RateTracker:
    """Second-order tracking differentiator of an angle: its rate [rad/s], per channel.

    Args:
        n: channels. dt: tick [s]. omega: bandwidth of the error dynamics [rad/s].
    """

    def __init__(self, n: int, dt: float, omega: float) -> None:
        self.dt, self.omega = dt, omega
        self.A = np.array([[1.0, dt], [0.0, 1.0]])
        self.L = current_estimator_gain(self.A, omega, dt)
        self._predict_only = np.zeros(2)
        self.x: np.ndarray | None = None

    def retune(self, omega: float) -> None:
        """A new bandwidth [rad/s]; the state carries over."""
        self.omega, self.L = omega, current_estimator_gain(self.A, omega, self.dt)

    def step(self, angle: np.ndarray, rate_start: np.ndarray, ticks: int = 1) -> np.ndarray:
        """The rate [rad/s] after this tick's angle; rate_start is used on the first tick.
        ticks: ticks since the previous step (module docstring)."""
        if self.x is None:
            self.x = np.vstack([angle, rate_start]).astype(float)
            return self.x[1].copy()
        angle = np.asarray(angle, float)
        for _ in range(ticks - 1):  # the ticks not seen: predicted only
            _tracker_step(self.x, self._predict_only, self.dt, angle)
        _tracker_step(self.x, self.L, self.dt, angle)
        return self.x[1].copy()


@njit(**JIT)
def _tracker_step(x, L, dt, angle):
    """One predict-correct step of RateTracker in place (x: (2, n))."""
    for i in range(x.shape[1]):
        a_p = x[0, i] + dt * x[1, i]
        r = angle[i] - a_p
        x[0, i], x[1, i] = a_p + L[0] * r, x[1, i] + L[1] * r
