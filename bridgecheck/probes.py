"""The bridge check's motion probes: one-tick torque kicks on the arm and short wheel-rate
steps, each answered into the stream by the stand-in (`StandIn.kicks`, `StandIn.wheel_at`),
for the requirements "commands applied at their tick" and "saturated at the limit". In real
time a probe whose states stalled is repeated (`MotionProbes._steady`)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from bridgecheck import bridge_contract
from bridgecheck.params import STALL_MS, STEP_TRIES, WHEEL_PROBE
from bridgecheck.results import Requirements, Result
from bridgecheck.standin import StandIn

TAU_LIMIT = np.array(bridge_contract.schema()["limits"]["arm_tau_limit_Nm"])
WHEEL_LIMIT = float(bridge_contract.schema()["limits"]["wheel_rate_limit_rad_s"])


class MotionProbes(Requirements):
    """Applied-tick and saturation requirements, and the probes they place."""

    def _tau_response(self, si: StandIn, k: int, joint: int = 0) -> np.ndarray:
        """Joint torque sensor change of `joint` in states k-1 .. k+3, relative to state k-1 [N m]."""
        base = si.states[k - 1].tau_t[joint]
        return np.array([si.states[j].tau_t[joint] - base for j in range(k - 1, k + 4)])

    def _kick(self, si: StandIn, joint: int, total: float, lead: int = 30, settle: int = 120) -> int:
        k = si.last_tick + lead
        si.kicks[k] = (joint, total)
        si.wait_tick(k + settle, self.cfg.timeout_s)
        return k

    @staticmethod
    def _steady(si: StandIn, rt: bool, probe: Callable[[], int]) -> tuple[int, int]:
        """Run `probe` (it places a probe and returns its tick K) again, up to STEP_TRIES in all,
        while in real time the states K-1 .. K+4 arrived more than STALL_MS apart: a late next
        command holds the probe for several ticks (zero-order hold), which reads as no
        saturation or a late tick. Lockstep never repeats. Returns (K, repeats)."""
        repeats = 0
        while True:
            k = probe()
            if not rt or si.max_gap_ms(k - 1, k + 4) < STALL_MS or repeats == STEP_TRIES - 1:
                return k, repeats
            repeats += 1

    def _wheel_step(self, si: StandIn, rate: float, ticks: int, settle: int) -> int:
        """Every wheel at `rate` from tick K = now + 30 for `ticks` ticks, then 0; waits
        `settle` ticks past K and returns K."""
        k = si.last_tick + 30
        si.wheel_at[k] = np.full(4, rate)
        si.wheel_at[k + ticks] = np.zeros(4)
        si.wait_tick(k + settle, self.cfg.timeout_s)
        return k

    @staticmethod
    def _largest_rise(si: StandIn, k: int, window: int = 12) -> float:
        """The largest one-tick rise of the mean wheel rate in states K-1 .. K+window [rad/s].
        Unlike the change over the step's three ticks, it does not depend on how many ticks of
        the step the bridge applied: in real time a stand-in answer a tick or two late starts
        the step late (CI: one tick of three applied, ratio 2.72 against a full step at 100x),
        and a late zero holds it longer; the first tick of the step shows the command's size
        either way."""
        w = [np.mean(si.states[j].wheel_rate) for j in range(k - 1, k + window + 1) if j in si.states]
        return float(np.max(np.diff(w))) if len(w) > 1 else 0.0

    def _stalled_kick(self, si: StandIn, joint: int, total: float, rt: bool) -> tuple[int, int]:
        """A one-tick kick, repeated after a real-time stall (`_steady`): (kick tick, repeats)."""
        return self._steady(si, rt, lambda: self._kick(si, joint, total))

    def _pair(self, si: StandIn, joint: int, total: float, rt: bool = False) -> tuple[np.ndarray | None, int]:
        """Half the difference of the tau_t responses to a +total and a -total one-tick kick
        (states K-1 .. K+3): the drift of the hold loop cancels. Also returns the repeats."""
        kp, rp = self._stalled_kick(si, joint, total, rt)
        km, rm = self._stalled_kick(si, joint, -total, rt)
        if not all(j in si.states for j in [*range(kp - 1, kp + 4), *range(km - 1, km + 4)]):
            return None, rp + rm
        return 0.5 * (self._tau_response(si, kp, joint) - self._tau_response(si, km, joint)), rp + rm

    def applied_tick(self, si: StandIn, rt: bool) -> None:
        """A command of tick K acts on the step of tick K: first visible in state K + 1."""
        L = float(TAU_LIMIT[0])
        got = [self._pair(si, 0, L, rt) for _ in range(2)]
        pairs = [r for r, _ in got if r is not None]
        retried = sum(n for _, n in got)
        name = "commands applied at their tick (cmd@K first visible in state K+1)"
        if not pairs:
            self.add(Result(name, False, "states missing around the kicks"))
            return
        r = np.mean(pairs, axis=0)  # states K-1 .. K+3
        # The scale: the largest response in states K..K+2, not up to K+3. The rotor keeps
        # moving after the kick, and how far by K+3 depends on the hold law's damping: on the
        # toy bridge, with the motor-side rate of contract v2, state K+1 held only 1.035x a
        # quarter of the peak up to K+3, and a real-time run fell below it.
        peak = float(np.max(np.abs(r[1:4])))
        first = next((i - 1 for i in range(1, 5) if abs(r[i]) > 0.25 * peak), None)
        ok = first == 1 and abs(r[2]) > 3 * abs(r[1])
        self.add(Result(name, ok, f"joint-1 kicks of +-{L:g} N m at tick K ({len(pairs)} pairs): first seen in state "
                        f"K+{first}; tau_t response in states K..K+3: {np.array2string(r[1:], precision=3)} N m"
                        + (f"; {retried} kick(s) repeated after a stall" if retried else ""),
                        "" if ok else "the bridge must step tick K with the command labelled K "
                        "(zero-order hold of the newest command of tick <= K)"))
        # wheels: a rate step from tick K shows in the wheel rate of state K + 1 (repeated
        # after a real-time stall, as the kicks are)
        k, retried = self._steady(si, rt, lambda: self._wheel_step(si, WHEEL_PROBE, 80, 200))
        w = np.array([np.mean(si.states[j].wheel_rate) for j in range(k - 1, k + 4) if j in si.states])
        if w.size == 5:
            noise = max(float(np.std([np.mean(si.states[j].wheel_rate) for j in range(k - 40, k - 2)
                                      if j in si.states])), 0.005)
            moved = np.nonzero(np.abs(w - w[0]) > max(6 * noise, 0.05))[0]
            first = int(moved[0]) - 1 if moved.size else None
            ok = first == 1 or (rt and first == 2)
            self.add(Result("wheel command applied at its tick", ok,
                            f"{WHEEL_PROBE} rad/s from tick K: first seen in state K+{first}; mean wheel rate in "
                            f"states K..K+3: {np.array2string(w[1:], precision=3)} rad/s"
                            + (f"; {retried} step(s) repeated after a stall" if retried else "")))

    def saturation(self, si: StandIn, rt: bool = False) -> None:
        """A command beyond the limits acts as the limit (arm torques, wheel rates)."""
        for joint in (0, 6):
            L = float(TAU_LIMIT[joint])
            (ra, na), (rb, nb) = self._pair(si, joint, L, rt), self._pair(si, joint, 100 * L, rt)
            if ra is None or rb is None:
                self.add(Result(f"arm torque saturated at the limit (joint {joint + 1})", False, "states missing"))
                continue
            a, b = float(ra[2]), float(rb[2])  # state K+1: one tick of response, before the hold loop reacts
            ratio = b / a if abs(a) > 1e-9 else math.inf
            ok = 0.33 < ratio < 3.0
            self.add(Result(f"arm torque saturated at the limit (joint {joint + 1}, +-{L:g} N m)", ok,
                            f"one-tick +- kicks: tau_t response {a:.3f} N m at the limit, {b:.3f} N m at 100x "
                            f"(ratio {ratio:.2f}: 1 when saturated, ~100 when not)"
                            + (f"; {na + nb} kick(s) repeated after a stall" if na + nb else ""),
                            "" if ok else f"the bridge must clip each motor torque to +-{L:g} N m"))
        out, retried = {}, 0
        for cmd in (WHEEL_LIMIT, 100 * WHEEL_LIMIT):
            k, n = self._steady(si, rt, lambda cmd=cmd: self._wheel_step(si, cmd, 3, 150))  # three ticks
            retried += n
            out[cmd] = self._largest_rise(si, k)
        a, b = out[WHEEL_LIMIT], out[100 * WHEEL_LIMIT]
        ratio = b / a if abs(a) > 1e-9 else math.inf
        ok = 0.5 < ratio < 1.5
        self.add(Result(f"wheel rate command saturated at +-{WHEEL_LIMIT:g} rad/s", ok,
                        f"three-tick step: largest one-tick rise of the wheel rate {a:.3f} rad/s at the limit, "
                        f"{b:.3f} rad/s at 100x (ratio {ratio:.2f})"
                        + (f"; {retried} step(s) repeated after a stall" if retried else ""),
                        "" if ok else f"the bridge must clip wheel rates to +-{WHEEL_LIMIT:g}"))
