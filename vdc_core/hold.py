"""The hold law: a collocated joint PD that holds the arm where it is, wheels at rest.

It is not the VDC law. The plant's safe stop uses it (a stale or late command stream, an
e-stop), and so do `wmm sim` and the plant tests. PD on the motor side (collocated, so
stable with the elastic joints at any gain) with the spring preload as gravity
feed-forward: tau = tau_0 + K_p (phi_0 - phi) - K_d dphi.

The safe stop takes phi_0 and tau_0 as the means over the newest `HOLD_WINDOW_TICKS` states
(`HoldWindow`), not the latch instant's values: a stop often latches an arm that oscillates
(a latency it does not tolerate), and the spring torque of one instant is then tens of N m
off the posture's gravity, which the hold turns into a steady error of (tau_0 - g) / K_p
(docs/decisions.md 50).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vdc_core.signals import PlantCommand

# The safe stop's set point: the mean over the newest 100 states (0.1 s at 1 kHz) [D]. Longer
# averages an oscillation better but lags an arm that moves along its path by half the
# window (docs/decisions.md 50).
HOLD_WINDOW_TICKS = 100

# Hold gains [D]: about a tenth of the joint stiffness (16000 / 7100 N m/rad,
# docs/robot.md §1.4) keeps the motor loop well below the elastic mode; damping near
# critical on the rotor inertias B = 0.4 / 0.22 kg m^2.
HOLD_KP = (400.0, 400.0, 400.0, 400.0, 150.0, 150.0, 150.0)  # [N m/rad]
HOLD_KD = (20.0, 20.0, 20.0, 20.0, 8.0, 8.0, 8.0)  # [N m s/rad]


@dataclass
class HoldController:
    """Hold the arm at phi0 with feed-forward tau0, and the wheels at rest.

    Attributes:
        phi0: motor-side set point [rad], shape (7,); tau0: feed-forward [N m], (7,).
    """

    phi0: np.ndarray
    tau0: np.ndarray
    kp: np.ndarray = field(default_factory=lambda: np.array(HOLD_KP))
    kd: np.ndarray = field(default_factory=lambda: np.array(HOLD_KD))

    @staticmethod
    def at(state) -> HoldController:
        """Hold the configuration of `state` (anything with phi and tau_t, shape (7,))."""
        return HoldController(phi0=np.array(state.phi, dtype=float), tau0=np.array(state.tau_t, dtype=float))

    def torque(self, phi: np.ndarray, dphi: np.ndarray) -> np.ndarray:
        """Motor torques [N m], shape (7,), for the measured motor side phi, dphi."""
        return self.tau0 + self.kp * (self.phi0 - phi) - self.kd * dphi

    def __call__(self, state) -> PlantCommand:
        return PlantCommand(tau_arm=self.torque(state.phi, state.dphi), wheel_velocity=np.zeros(4))


class HoldWindow:
    """The newest `n` motor angles and spring torques, and the hold whose set point is their
    mean (fewer while fewer were pushed; none: no hold).

    One row write per push (the plant's 1 kHz path); the means only when a stop latches."""

    def __init__(self, n: int = HOLD_WINDOW_TICKS) -> None:
        if n < 1:
            raise ValueError(f"the hold window needs at least 1 tick, got {n}")
        self._n = n
        self._phi = np.zeros((n, 7))
        self._tau = np.zeros((n, 7))
        self._next = 0  # the row the next push writes
        self._full = False  # every row written once

    def clear(self) -> None:
        self._next, self._full = 0, False

    def push(self, phi: np.ndarray, tau_t: np.ndarray) -> None:
        """One tick's motor side phi [rad] and spring torques tau_t [N m], shape (7,) each."""
        i = self._next
        self._phi[i] = phi
        self._tau[i] = tau_t
        i += 1
        if i == self._n:
            i, self._full = 0, True
        self._next = i

    def __len__(self) -> int:
        return self._n if self._full else self._next

    def hold(self) -> HoldController | None:
        """The hold at the window's means; None while nothing was pushed."""
        n = len(self)
        if n == 0:
            return None
        return HoldController(phi0=self._phi[:n].mean(axis=0), tau0=self._tau[:n].mean(axis=0))
