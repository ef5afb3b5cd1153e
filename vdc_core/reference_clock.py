"""The reference's own time: it stops while the robot is held and resumes smoothly.

A reference is a function of time (vdc_core.task). While the plant's safe stop holds the
robot (a stale command stream, an e-stop), sim time runs on; a reference evaluated at sim
time would run away from the held robot, and after the reset the controllers would drive
the robot at full speed towards where the reference had got to (measured before this: a
wheel-rate step of 1.1-1.5 rad/s per tick at resume). So the task level evaluates the
reference at its own time s(t):

* running: s = t (after a hold: t minus the time spent held and the ramp's lag);
* held: s stays at s(t_latch), the reference time of the tick the stop latched at;
* released at t_r: the rate sigma = ds/dt ramps from 0 to 1 over RAMP_S with the quintic
  smoothstep sigma(x) = 10 x^3 - 15 x^4 + 6 x^5, x = (t - t_r) / RAMP_S, so the reference
  starts at rest (the robot is) and its velocity and acceleration are continuous;
  s = s_hold + RAMP_S (5/2 x^4 - 3 x^5 + x^6) is sigma's integral.

The reference's derivatives follow by the chain rule: dx/dt = sigma x'(s) and
d2x/dt2 = sigma^2 x''(s) + dsigma/dt x'(s) (`vdc_core.task.time_scaled`).
"""

from __future__ import annotations

RAMP_S = 1.0  # [s] the paper's references move ~0.1 m/s: 1 s to full rate keeps the start gentle


def ramp_from_rest(tau: float, ramp_s: float) -> tuple[float, float, float]:
    """The quintic ramp, tau [s] after it began: (elapsed reference time, sigma, dsigma/dt).

    After the ramp the reference time runs at rate 1, ramp_s / 2 behind tau."""
    if ramp_s <= 0.0:
        return tau, 1.0, 0.0
    x = tau / ramp_s
    if x >= 1.0:
        return tau - 0.5 * ramp_s, 1.0, 0.0
    x = max(x, 0.0)
    sigma = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    return ramp_s * x**4 * (2.5 - 3.0 * x + x * x), sigma, 30.0 * x * x * (1.0 - x) ** 2 / ramp_s


class ReferenceClock:
    """s(t), its rate sigma and dsigma/dt; `hold` / `release` take effect at the next `at`.

    Attributes:
        held: the reference is stopped (or will be at the next `at`).
        ramp_s: the release ramp's length [s].
    """

    def __init__(self, ramp_s: float = RAMP_S) -> None:
        self.ramp_s = float(ramp_s)
        self._held = False
        self.s_hold = 0.0
        self._t_r: float | None = None  # the last release instant (None: s = t)
        self._s_r = 0.0  # s at that instant
        self._hold_at: float | None = None  # a pending hold: the sim time it latched at (-1: now)
        self._release = False  # a pending release

    def hold(self, t_latch: float | None = None) -> None:
        """Stop the reference at s(t_latch) (None: at the next tick). While held, a later
        hold with an exact latch time (the plant's announcement) replaces the estimate."""
        self._hold_at = -1.0 if t_latch is None else float(t_latch)
        self._release = False

    def release(self) -> None:
        """Resume from the held reference time with the smooth ramp (no-op when running)."""
        self._release = self._held or self._hold_at is not None
        self._hold_at = None

    @property
    def held(self) -> bool:
        return self._hold_at is not None or (self._held and not self._release)

    def _s_running(self, t: float) -> float:
        if self._t_r is None:
            return t
        return self._s_r + ramp_from_rest(t - self._t_r, self.ramp_s)[0]

    def at(self, t: float) -> tuple[float, float, float]:
        """(s, sigma, dsigma/dt) at sim time t [s]."""
        if self._hold_at is not None:
            if not self._held or self._hold_at >= 0.0:
                self.s_hold = self._s_running(t if self._hold_at < 0.0 else min(self._hold_at, t))
            self._held, self._hold_at = True, None
        if self._release:
            self._release, self._held = False, False
            self._t_r, self._s_r = t, self.s_hold
        if self._held:
            return self.s_hold, 0.0, 0.0
        if self._t_r is None:
            return t, 1.0, 0.0
        ds, sigma, dsigma = ramp_from_rest(t - self._t_r, self.ramp_s)
        return self._s_r + ds, sigma, dsigma
