"""The bridge check's safe-stop requirements (docs/bridge.md): late commands still applied,
the staleness stop, the latency stop, the e-stop and its announcements, the blend back from the hold, and
pause / resume."""

from __future__ import annotations

import math
import time

import numpy as np

from bridgecheck import bridge_contract
from bridgecheck.params import STALL_MS, STEP_TRIES, WHEEL_PROBE
from bridgecheck.results import Requirements, Result
from bridgecheck.standin import StandIn, phi_of

LATE_TICKS = 200  # real time: states answered a tick late (> the 50-tick staleness limit)
LATE_STEP = 100  # ... the wheel step of the late phase starts this many ticks into it
TIMING = bridge_contract.schema()["timing"]
# the contract's figures, read from its schema (tests/bridgecheck/test_bridge_contract.py holds them to the code)
LATENCY_TICKS, LATENCY_WINDOW_TICKS, LATENCY_LATE_TICKS = (
    TIMING["arm_latency_ticks"], TIMING["arm_latency_window_ticks"], TIMING["arm_latency_late_ticks"])
LAG_TICKS = 20  # real time: the latency probe's arm torques are this much older than their state's answer
LAG_PHASE = LATENCY_TICKS + LATENCY_WINDOW_TICKS + 150  # ... for this many states (the latch due before the last 150)
LAG_TIMELY_EVERY = 300  # ... but every 300th answered on time: a run of late ticks in a row never reaches the count


class SafeStopChecks(Requirements):
    """Late, staleness, e-stop and pause requirements."""

    def _wheels(self, si: StandIn, a: int, b: int) -> np.ndarray:
        return np.array([float(np.mean(si.states[j].wheel_rate)) for j in range(a, b) if j in si.states])

    def _wheels_to_rest(self, si: StandIn, ticks: int) -> None:
        """After a requirement: the wheel command back to 0 from 5 ticks on, then `ticks`
        states for the robot to settle before the next one."""
        si.wheel_at[si.last_tick + 5] = np.zeros(4)
        si.wait_tick(si.last_tick + ticks, self.cfg.timeout_s)

    def _latched(self, si: StandIn) -> int | None:
        st = si.status(timeout=1.0)
        return None if st is None else int(st.counters.get("estop_latched", -1))

    def _blend(self, si: StandIn, k0: int, name: str) -> None:
        """Wheels back to WHEEL_PROBE after a safe stop: ticks to reach half of it (a jump: a few)."""
        si.wait_tick(k0 + 250, self.cfg.timeout_s)
        w = self._wheels(si, k0, k0 + 250)
        half = np.nonzero(w > 0.5 * WHEEL_PROBE)[0]
        n = int(half[0]) if half.size else None
        ok = n is not None and n >= 15
        self.add(Result(name, ok, f"wheel rate reached half of {WHEEL_PROBE} rad/s {n} ticks after the command "
                        f"resumed (a 50-tick blend gives ~30, a jump ~5)",
                        "" if ok else "fresh commands must blend in from the hold over 50 ticks"))

    def late(self, si: StandIn, rt: bool) -> None:
        """Real time: a command that arrives after its tick is still applied, from the next
        step on (it replaces the held command: zero-order hold of the newest). For LATE_TICKS
        ticks every state k is answered with the command of tick k - 1 (stepped before state
        k was published, so late by construction), with a wheel step of WHEEL_PROBE from the
        tick LATE_STEP in. A bridge that drops late commands holds the last timely one and
        latches the staleness stop 50 ticks on, as it would with controllers a tick behind.
        A failed phase whose states arrived STALL_MS apart is repeated (up to STEP_TRIES in
        all): a stall of the check's host near the limit latches a conforming bridge too.
        Lockstep: skipped (a lockstep bridge waits for the command of tick k; one for a tick
        already stepped is a repeat and is dropped)."""
        name = "real time: a command that arrives after its tick is still applied (newest replaces the held one)"
        if not rt:
            self.add(Result("lockstep: commands after their tick", None, "not applicable: a lockstep bridge steps "
                            "tick k only with the command of tick k (one for a tick already stepped is dropped)"))
            return
        before = ""
        if self._latched(si) == 1:  # latched already (answers a few ms late dropped?): reset, then measure
            first = si.announcement("estop", 0, timeout=0.0)
            at = f" (safe stop announced at tick {first.tick}: {first.arg or 'no reason'})" if first else ""
            before = f"; latched before the phase{at}, reset first"
            si.run_control("reset")
            si.wait_tick(si.last_tick + 100, self.cfg.timeout_s)
        repeats = 0
        while True:
            a = si.last_tick + 20
            k, b = a + LATE_STEP, a + LATE_TICKS
            si.wheel_at[k] = np.full(4, WHEEL_PROBE)
            si.wheel_at[b + 10] = np.zeros(4)
            si.late_ticks = (a, b)
            si.wait_tick(b + 20, self.cfg.timeout_s)
            latched = self._latched(si)
            on = si.announcement("estop", a, timeout=0.0)
            gap = si.max_gap_ms(a, b)
            w = self._wheels(si, k, k + 60)
            half = np.nonzero(w > 0.5 * WHEEL_PROBE)[0]
            n = int(half[0]) if half.size else None
            ok = latched == 0 and on is None and n is not None and n <= 20
            if latched == 1:
                si.run_control("reset")
                si.wait_tick(si.last_tick + 100, self.cfg.timeout_s)
            si.wait_tick(b + 150, self.cfg.timeout_s)  # wheels back at 0 (from b + 10)
            if ok or gap < STALL_MS or repeats == STEP_TRIES - 1:
                break
            repeats += 1
        fig = (f"states {a}..{b - 1} answered with the command of tick k - 1 (after its tick): "
               + (f"wheels at half of {WHEEL_PROBE} rad/s {n} ticks after the late step" if n is not None else
                  f"the late wheel step of {WHEEL_PROBE} rad/s never showed")
               + f"; status estop_latched={latched}"
               + (f", safe stop announced at tick {on.tick} ({on.arg or 'no reason'})" if on else "")
               + (f"; {repeats} phase(s) repeated after a stall" if repeats else "") + before)
        self.add(Result(name, ok, fig, "" if ok else "in real time a bridge must apply a command that arrives after "
                        "its tick from its next step on (zero-order hold of the newest command of tick <= k), not "
                        "drop it: dropped, a stream answered a tick late goes stale and latches the safe stop"))

    def stale(self, si: StandIn, rt: bool) -> None:
        """Commands stop: real time: safe stop (wheels 0, arm held), resume without a jump;
        lockstep: the bridge waits (no state without commands)."""
        k = si.last_tick + 20
        si.wheel_at[k] = np.full(4, WHEEL_PROBE)
        si.wait_tick(k + 150, self.cfg.timeout_s)
        if not rt:
            with si.own_pause():
                si.answer = False
                time.sleep(0.05)
                k1 = si.last_tick
                time.sleep(0.3)
                k2 = si.last_tick
                si.answer = True
                si.answer_missed()
            ok = k2 == k1
            self.add(Result("lockstep: no step without commands", ok,
                            f"{k2 - k1} states in 300 ms with the commands withheld",
                            "" if ok else "a lockstep bridge steps tick k only once both commands of tick k arrived"))
            self._wheels_to_rest(si, 200)
            return
        a = si.last_tick + 10
        si.silent_ticks = (a, a + 300)
        si.wait_tick(a + 290, self.cfg.timeout_s)
        with si.cond:
            n = sum(1 for t, _ in si.arrivals if a <= t < a + 290)
        self.add(Result("real time: the clock runs on without commands", n >= 250,
                        f"{n} states in the 290 ticks of silence"))
        w = self._wheels(si, a, a + 290)
        stop_at = np.nonzero(np.abs(w) < 0.5 * WHEEL_PROBE)[0]
        tail = float(np.max(np.abs(w[-100:]))) if w.size >= 100 else math.inf
        phi_a = phi_of(si.states[a])
        drift = max(float(np.max(np.abs(phi_of(si.states[j]) - phi_a))) for j in range(a, a + 290) if j in si.states)
        first = int(stop_at[0]) if stop_at.size else None
        ok = tail < 0.2 and drift < 0.05 and first is not None and 30 <= first <= 200
        self.add(Result("staleness safe stop (> 50 ticks without commands)", ok,
                        f"wheels below half speed {first} ticks after the last command, |wheel rate| <= {tail:.3f} "
                        f"rad/s over the last 100 ms; arm moved {drift * 1e3:.2f} mrad",
                        "" if ok else "after 50 ticks without a command the bridge must stop the wheels and hold "
                        "the arm (docs/bridge.md, hold law)"))
        si.wait_tick(a + 360, self.cfg.timeout_s)
        latched = self._latched(si)
        w_after = self._wheels(si, a + 300, a + 360)
        k0 = a + 300
        if latched == 1 or (w_after.size and float(np.max(w_after)) < 0.5 * WHEEL_PROBE):
            self.add(Result("safe stop latched until reset", latched == 1,
                            f"status estop_latched={latched}, wheel rate <= {float(np.max(w_after)):.3f} rad/s with "
                            f"fresh commands"))
            k0 = self._reset(si, "the staleness stop", a)
        self._blend(si, k0, "resume after the safe stop without a jump")
        self._wheels_to_rest(si, 150)

    def latency(self, si: StandIn, rt: bool) -> None:
        """Real time: for LAG_PHASE states the arm torque is LAG_TICKS older than the answer
        (the wheels on time), but for every LAG_TIMELY_EVERY-th state: never stale, later
        than the arm law tolerates on nearly every tick, and never late for LATENCY_LATE_TICKS
        ticks in a row. The bridge must latch the stop once the torque it holds was older than
        LATENCY_TICKS on LATENCY_LATE_TICKS of its newest LATENCY_WINDOW_TICKS ticks, announce
        it, and release it on a reset with the blend. A phase whose states arrived STALL_MS
        apart is repeated (up to STEP_TRIES in all). Lockstep: skipped (a lockstep bridge
        waits for each command)."""
        name = (f"real time: an arm torque more than {LATENCY_TICKS} ticks late on {LATENCY_LATE_TICKS} of "
                f"{LATENCY_WINDOW_TICKS} ticks latches the safe stop")
        if not rt:
            self.add(Result("lockstep: the latency stop", None, "not applicable: a lockstep bridge waits for the "
                            "command of tick k"))
            return
        repeats = 0
        while True:
            if self._latched(si) == 1:  # a stop left by the requirement before: released first
                si.run_control("reset")
                si.wait_tick(si.last_tick + 100, self.cfg.timeout_s)
            a = si.last_tick + 20
            si.lag_ticks = (a, a + LAG_PHASE, LAG_TICKS, LAG_TIMELY_EVERY)
            si.wheel_at[a + LAG_PHASE - 20] = np.full(4, WHEEL_PROBE)  # for the blend after the reset
            si.wait_tick(a + LAG_PHASE + 20, self.cfg.timeout_s)
            on = si.announcement("estop", a, timeout=0.5)
            latched = self._latched(si)
            # the torque held goes over the limit at ~a + LATENCY_TICKS + 1 (the last timely one ageing);
            # each timely answer is the newest for up to LATENCY_TICKS + 2 ticks (not late)
            timely = (LATENCY_LATE_TICKS + LATENCY_TICKS) // LAG_TIMELY_EVERY + 1
            due = a + LATENCY_TICKS + LATENCY_LATE_TICKS + timely * (LATENCY_TICKS + 2)
            ok = latched == 1 and on is not None and on.tick <= due + 30
            # a stall of this host makes every stream late, and past 50 ticks stale: such a
            # phase proves nothing either way
            if si.max_gap_ms(a, a + LAG_PHASE) < STALL_MS or repeats == STEP_TRIES - 1:
                break
            repeats += 1
        fig = (f"arm torque {LAG_TICKS} ticks late from tick {a} on: "
               + (f"safe stop announced at tick {on.tick} ({on.arg or 'no reason'}), due by {due}" if on else
                  "no safe stop announced")
               + f"; status estop_latched={latched}"
               + (f"; {repeats} phase(s) repeated after a stall" if repeats else ""))
        self.add(Result(name, ok, fig, "" if ok else f"in real time a bridge must latch its safe stop when the arm "
                        f"torque it holds is more than {LATENCY_TICKS} ticks old on {LATENCY_LATE_TICKS} of its newest "
                        f"{LATENCY_WINDOW_TICKS} ticks "
                        f"(docs/bridge.md, \"Latency\"): the arm law does not hold that latency, and the staleness "
                        f"limit does not see it"))
        if latched == 1:
            k0 = self._reset(si, "the latency stop", a)
            self._blend(si, k0, "resume after the latency stop without a jump")
        self._wheels_to_rest(si, 150)

    def estop(self, si: StandIn, rt: bool) -> None:
        k = si.last_tick + 10
        si.wheel_at[k] = np.full(4, WHEEL_PROBE)
        si.wait_tick(k + 150, self.cfg.timeout_s)
        si.run_control("estop")
        t0 = time.monotonic()
        latched = None
        while time.monotonic() - t0 < 2.0:
            latched = self._latched(si)
            if latched == 1:
                break
            time.sleep(0.05)
        k1 = si.last_tick
        si.wait_tick(k1 + 150, self.cfg.timeout_s)
        w = self._wheels(si, k1 + 100, k1 + 150)
        tail = float(np.max(np.abs(w))) if w.size else math.inf
        ok = latched == 1 and tail < 0.2
        self.add(Result("e-stop latches the hold (run control 'estop')", ok,
                        f"status estop_latched={latched} after {time.monotonic() - t0:.2f} s; |wheel rate| <= "
                        f"{tail:.3f} rad/s 100 ticks later, commands still at {WHEEL_PROBE} rad/s"))
        k2 = self._reset(si, "the e-stop", k)
        self._blend(si, k2, "reset releases the e-stop with a blend")
        self.add(Result("reset clears estop_latched", self._latched(si) == 0, f"estop_latched={self._latched(si)}"))
        self._wheels_to_rest(si, 150)

    def _reset(self, si: StandIn, what: str, since: int) -> int:
        """Release `what` (run control reset); checks the bridge announced the latch after
        `since` and the release. Returns the tick of the reset."""
        si.run_control("reset")
        k = si.last_tick
        self._announced(si, what, since, k)
        return k

    def _announced(self, si: StandIn, what: str, since: int, k_reset: int) -> None:
        """The bridge announced the latch (estop, tick = the latch tick, after `since`) and the
        release (reset) on ctl/run with src "plant" (docs/bridge.md, run_control)."""
        on = si.announcement("estop", since)
        off = si.announcement("reset", max(k_reset - 50, on.tick if on else since))
        ok = on is not None and off is not None and on.tick <= k_reset
        fig = (f"estop at tick {on.tick} ({on.arg or 'no reason'})" if on else "no estop announcement") + ", " + \
              (f"reset at tick {off.tick}" if off else "no reset announcement within 1 s of the reset")
        self.add(Result(f"announces {what} and its release (ctl/run, src plant)", ok, fig,
                        "" if ok else "the bridge must announce every latch and release of its safe stop on ctl/run "
                        "(docs/bridge.md, run_control): the controllers hold their reference at the latch tick "
                        "only when told, else they resume from a reference that ran on"))

    def pause(self, si: StandIn, rt: bool) -> None:
        with si.own_pause():  # the interval across the pause is not jitter
            si.run_control("pause")
            time.sleep(0.1)
            k1 = si.last_tick
            st = si.status(timeout=1.0)
            time.sleep(0.3)
            k2 = si.last_tick
            paused = None if st is None else st.counters.get("paused")
            ok = k2 == k1 and paused == 1
            self.add(Result("pause freezes the clock between ticks", ok,
                            f"{k2 - k1} new ticks in 300 ms paused; status paused={paused}",
                            "" if ok else "on 'pause' a bridge publishes no state (and holds the robot) until "
                            "'resume'"))
            si.run_control("resume")
        t0 = time.monotonic()
        got = si.wait_tick(k2 + 100, 5.0)
        dt = time.monotonic() - t0
        with si.cond:
            after = sorted(t for t, _ in si.arrivals if t > k2)
        gap = (after[0] - k2) if after else None
        ok = got and gap == 1 and (not rt or dt > 0.07)
        self.add(Result("resume continues at the next tick (no catch-up)", ok,
                        f"first tick after resume = paused tick + {gap}; 100 ticks took {dt * 1e3:.0f} ms"
                        + (" (real time: >= 100 ms)" if rt else "")))
