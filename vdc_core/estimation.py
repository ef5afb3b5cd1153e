"""What the controllers estimate from the sensors a real robot has (docs/design.md §1.9).

The Gen3 reports per joint a motor-side position theta and its rate (the rotor encoder in
link-side units, zeroed on the link angle when the actuator initialised; docs/robot.md §5),
the joint torque and the motor current; the Ridgeback, wheel encoder counts; optionally an
external localisation gives a low-rate, delayed platform pose fix. The law needs more:

* Link side: q_hat = theta - tau_t / k_f, eq. (10)'s spring read the other way with the
  table's stiffness k_f (the same estimate for the arm, the platform's task level and the
  baselines: RobotState.q_est), and dq_hat its one-tick difference. theta carries the
  torsion at initialisation, phi_0 - q_0, as a constant offset that no sensor the robot
  reports can remove, so q_hat does too (decision 45).
* Motor side, for the law: phi_hat = q_hat + tau_t / k_f_hat, with the arm's own stiffness
  estimate k_f_hat (decision 27), so that the law's spring phi_hat - q_hat = tau_t / k_f_hat
  as before; its rate comes from vdc_core.observers.
* Platform pose and twist: wheel odometry, twist = Psi omega (eq. 2, nominal wheel
  radius) with omega the differenced encoder angles, pose integrated with the midpoint
  yaw; a localisation fix, when there is one, corrects the pose towards the fix against
  the odometry pose at the fix's own time (latency compensated), spread over the ticks
  until the next fix.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from vdc_core.jit import JIT
from vdc_core.mecanum import forward_matrix
from vdc_core.robot_params import ARM_JOINTS, ROBOT, RobotParams

NOMINAL_K_F = np.array([j.k_f for j in ARM_JOINTS])  # [N m/rad], the table's stiffness
# Share of a localisation innovation applied per fix [D]: 0.5 halves the odometry error
# at every fix and averages the fixes' noise over about three fixes.
LOCALISATION_GAIN = 0.5
HISTORY_S = 1.0  # odometry history kept for latency compensation [s]


def link_side(theta: np.ndarray, tau_t: np.ndarray, k_f: np.ndarray) -> np.ndarray:
    """q_hat = theta - tau_t / k_f [rad], shape (n,): the link angle behind the motor-side reading."""
    return theta - tau_t / k_f


def motor_side(q: np.ndarray, tau_t: np.ndarray, k_f_hat: np.ndarray) -> np.ndarray:
    """phi_hat = q + tau_t / k_f_hat [rad], shape (n,): the law's motor angle (decision 27)."""
    return q + tau_t / k_f_hat


@dataclass
class LinkSideEstimator:
    """q_hat = theta - tau_t / k_f and dq_hat = (q_hat_k - q_hat_k-1) / (ticks dt) (0 at the
    first), over the ticks since the previous step (more than 1 after lost states).

    A joint whose torque reading is not finite uses its last finite one (0 before any), so
    one bad sample does not reach the law (the wire refuses such states; a caller in process
    may not)."""

    dt: float
    _tau_prev: np.ndarray | None = None
    _q_prev: np.ndarray | None = None

    @property
    def tau_prev(self) -> np.ndarray | None:
        """The joint torques of the last step (an array it keeps; None before the first)."""
        return self._tau_prev

    def step(self, theta: np.ndarray, tau_t: np.ndarray, k_f: np.ndarray, ticks: int = 1
             ) -> tuple[np.ndarray, np.ndarray]:
        """Link-side angle and its rate since the previous step [rad], [rad/s], shape (n,) each
        (fresh arrays); ticks: ticks since that step."""
        theta = np.asarray(theta, dtype=float)
        n = theta.size
        q, dq, tau = np.empty(n), np.empty(n), np.empty(n)
        first = self._q_prev is None
        _link_step(theta, np.asarray(tau_t, dtype=float), np.asarray(k_f, dtype=float),
                   self._tau_prev if not first else _ZERO7[:n], self._q_prev if not first else _ZERO7[:n],
                   first, self.dt * ticks, q, dq, tau)
        self._tau_prev, self._q_prev = tau, q
        return q, dq


_ZERO7 = np.zeros(7)


@njit(**JIT)
def _link_step(theta, tau_t, k_f, tau_last, q_last, first, dt, q, dq, tau):
    """LinkSideEstimator.step's arithmetic, element by element as numpy's theta - tau / k_f and
    (q - q_last) / dt: tau = tau_t where finite, else tau_last."""
    for j in range(theta.size):
        t = tau_t[j]
        if not math.isfinite(t):
            t = tau_last[j]
        tau[j] = t
        q[j] = theta[j] - t / k_f[j]
        dq[j] = 0.0 if first else (q[j] - q_last[j]) / dt


class Odometry:
    """Platform pose (world) and twist (Pc axes) from the wheel encoders, plus localisation.

    Args:
        pose0: the known start pose (x, y, yaw) [m, m, rad].
        dt: control period [s].
        robot: the nominal table (wheel radius, l1 + l2).
    """

    def __init__(self, pose0: np.ndarray, dt: float, robot: RobotParams = ROBOT,
                 gain: float = LOCALISATION_GAIN) -> None:
        self.F = forward_matrix(robot.platform)  # body twist = F omega (eq. 2)
        self.dt, self.gain = dt, gain
        self.pose = np.array(pose0, dtype=float)
        self.twist = np.zeros(3)
        self._angle_prev: np.ndarray | None = None
        self._stamp = -1.0
        self._pending_n = 0  # ticks over which the pending correction is still applied
        self._per_tick = np.zeros(3)  # its share per tick [m, m, rad]
        self._applied = np.zeros(3)  # every correction scheduled so far (cumulative)
        self._hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=int(HISTORY_S / dt) + 1)
        self._t = 0.0

    def step(self, t: float, wheel_angle: np.ndarray, fix: np.ndarray | None = None,
             fix_stamp: float = -1.0) -> tuple[np.ndarray, np.ndarray]:
        """Advance to time t with the encoder angles (4,) and the latest fix; returns (pose, twist)."""
        angle = np.asarray(wheel_angle, dtype=float)
        prev = self._angle_prev
        self._angle_prev = angle.copy()
        if prev is None:
            self.twist = np.zeros(3)
        else:
            self.twist = self.F @ ((angle - prev) / self.dt)  # eq. (2)
        dt = self.dt
        vx, vy, wz = self.twist.tolist()  # Python floats: the same double arithmetic, cheaper
        dx, dy, dth = vx * dt, vy * dt, wz * dt
        x, y, yaw = self.pose.tolist()
        yaw_mid = yaw + 0.5 * dth
        c, s = math.cos(yaw_mid), math.sin(yaw_mid)
        self.pose = np.array((x + c * dx - s * dy, y + s * dx + c * dy, yaw + dth))
        if fix is not None and fix_stamp > self._stamp and self._hist:
            self._correct(np.asarray(fix, dtype=float), fix_stamp, t)
        if self._pending_n > 0:
            self.pose += self._per_tick
            self._pending_n -= 1
        self._t = t
        self._hist.append((t, self.pose, self._applied))
        return self.pose.copy(), self.twist

    def _correct(self, fix: np.ndarray, stamp: float, t: float) -> None:
        # The estimate at the fix's time, plus every correction scheduled since then.
        back = min(len(self._hist) - 1, max(0, round((self._hist[-1][0] - stamp) / self.dt)))
        then = self._hist[-1 - back]  # one entry per tick
        est = then[1] + (self._applied - then[2])
        innov = fix - est
        innov[2] = (innov[2] + math.pi) % (2 * math.pi) - math.pi
        corr = self.gain * innov
        gap = max(1, round((stamp - self._stamp) / self.dt)) if self._stamp >= 0 else 1
        self._stamp = stamp
        pending = self._per_tick * self._pending_n + corr  # what is still to apply, plus the new share
        self._pending_n = gap
        self._per_tick = pending / gap
        self._applied = self._applied + corr
