"""What the controllers estimate from the sensors a real robot has (docs/design.md §1.9).

The Gen3 measures link-side position, velocity (the position differenced over a tick),
joint torque and motor current; the Ridgeback, wheel encoder counts; optionally an
external localisation gives a low-rate, delayed platform pose fix. The law needs more:

* Motor side (eq. 10's spring, tau_t = k_f (phi - q)): phi_hat = q + tau_t / k_f_hat,
  with the arm's own stiffness estimate k_f_hat, and dphi_hat = dq + d/dt (tau_t / k_f_hat)
  as the same one-tick difference the robot uses for dq (so dphi_hat is the derivative
  of phi_hat at the resolution of the sensors).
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

from vdc_core.mecanum import forward_matrix
from vdc_core.robot_params import ARM_JOINTS, ROBOT, RobotParams

NOMINAL_K_F = np.array([j.k_f for j in ARM_JOINTS])  # [N m/rad], the table's stiffness
# Share of a localisation innovation applied per fix [D]: 0.5 halves the odometry error
# at every fix and averages the fixes' noise over about three fixes.
LOCALISATION_GAIN = 0.5
HISTORY_S = 1.0  # odometry history kept for latency compensation [s]


@dataclass
class MotorSideEstimator:
    """phi_hat = q + tau_t / k_f_hat, dphi_hat = dq + (u_k - u_k-1) / dt, u = tau_t / k_f_hat."""

    dt: float
    _tau_prev: np.ndarray | None = None

    @property
    def tau_prev(self) -> np.ndarray | None:
        """The joint torques of the last step (a copy it keeps; None before the first)."""
        return self._tau_prev

    def step(self, q: np.ndarray, dq: np.ndarray, tau_t: np.ndarray, k_f_hat: np.ndarray) -> tuple[np.ndarray,
                                                                                                     np.ndarray]:
        """Motor-side angle and rate in link-side units [rad], [rad/s], shape (n,) each."""
        tau_t = np.asarray(tau_t, dtype=float)
        prev = tau_t if self._tau_prev is None else self._tau_prev
        return self.angle(q, tau_t, k_f_hat), dq + (tau_t - prev) / (k_f_hat * self.dt)

    def angle(self, q: np.ndarray, tau_t: np.ndarray, k_f_hat: np.ndarray) -> np.ndarray:
        """`step`'s motor-side angle alone, the same value and the same kept torques, for a
        caller that takes its rate elsewhere (vdc_core.observers): its rate is not computed."""
        tau_t = np.asarray(tau_t, dtype=float)
        self._tau_prev = tau_t.copy()
        return q + tau_t / k_f_hat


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
