"""`wmm bridge check`: the conformance suite a robot bridge (or the MuJoCo plant) must pass.

The check stands in for the controllers: it declares their liveliness tokens
(``node/platform``, ``node/arm``, ``node/admittance``), answers every state k with
``cmd/arm/torque`` and ``cmd/wheels/velocity`` of tick k + 1 (and tick 0 for state 0), with
``src`` "arm" and "admittance", and measures. Its arm command is the hold law of
docs/bridge.md (the bridge's own safe-stop law), so the robot stays where it starts; the
probes are short torque kicks on joint 1 and small wheel-rate steps. Answering k with
k + 1 is valid in every schedule: the plant at tick k applies the command of tick k.

Each requirement is reported pass / FAIL / skip with the measured figure (`Result`). The
requirements and the figures are those of docs/bridge.md; the payload checks use the
machine-readable contract (services/bridge_schema.json, `services.bridge_contract`).

Use only on a robot whose arm and base are free to move a little: the kicks are one tick
long (joint 1, up to 100x its torque limit requested, which the bridge must saturate) and
the wheels turn at 2 rad/s for a few hundred ms.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from services import bridge_contract, keys
from services.messages import ArmTorque, MessageError, NodeStatus, PlantState, RunControl, WheelVelocity, decode, encode
from services.session import SessionConfig, live_nodes, open_session
from vdc_core.robot_params import ARM_JOINTS

DT = bridge_contract.schema()["timing"]["dt_s"]
TAU_LIMIT = np.array(bridge_contract.schema()["limits"]["arm_tau_limit_Nm"])
WHEEL_LIMIT = float(bridge_contract.schema()["limits"]["wheel_rate_limit_rad_s"])
HOLD_KP = np.array(bridge_contract.schema()["hold"]["kp_Nm_per_rad"])
HOLD_KD = np.array(bridge_contract.schema()["hold"]["kd_Nms_per_rad"])
K_F = np.array([j.k_f for j in ARM_JOINTS])
STANDIN_NODES = ("platform", "arm", "admittance")
WHEEL_PROBE = 2.0  # wheel-rate command of the motion probes [rad/s]
STALL_MS = 5.0  # real time: a probe whose states arrived this far apart is repeated
STEP_TRIES = 3  # (a CI host stalled a toy bridge 402 ms inside the three-tick wheel step,
# and inside a joint-1 kick at 100x the limit: ratio 3.63)


@dataclass
class Result:
    """One requirement: ok True (pass), False (fail) or None (skipped), with its figure."""

    name: str
    ok: bool | None
    figure: str = ""
    detail: str = ""

    def line(self) -> str:
        tag = {True: "pass", False: "FAIL", None: "skip"}[self.ok]
        s = f"[{tag}] {self.name}: {self.figure}"
        return s + (f"\n       {self.detail}" if self.detail else "")


@dataclass
class CheckConfig:
    """Options of one check run.

    Attributes:
        robot: key prefix (wmm/<robot>/).
        session: how to reach the bridge (default: connect to tcp/127.0.0.1:7447).
        mode: "auto" (from the bridge's status/plant), "lockstep" or "realtime".
        timeout_s: bound on every wait for the bridge.
        stop: end with run control "stop" and check that the bridge leaves.
        max_jitter_ms: real time: p99 of |state interval - 1 ms| allowed.
    """

    robot: str = "default"
    session: SessionConfig = field(default_factory=lambda: SessionConfig(
        listen=("tcp/127.0.0.1:0",), connect=("tcp/127.0.0.1:7447",), gossip=False))
    mode: str = "auto"
    timeout_s: float = 30.0
    stop: bool = True
    max_jitter_ms: float = 5.0


def phi_of(s: PlantState) -> np.ndarray:
    """Motor side from the sensors, q + tau_t / k_f (docs/bridge.md, the hold law)."""
    return np.asarray(s.q) + np.asarray(s.tau_t) / K_F


class StandIn:
    """The controllers' stand-in: answers states, keeps every state and its arrival time."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.s, self.robot = session, robot
        self.cond = threading.Condition()
        self.states: dict[int, PlantState] = {}
        self.arrivals: list[tuple[int, int]] = []  # (tick, arrival ns), every sample
        self.errors: list[tuple[int, str]] = []  # contract violations (tick, text)
        self.notes: set[str] = set()
        self.received = 0
        self.answer = True  # False: silent (no commands)
        self.hold_delay_until = 0.0  # monotonic time before which state 0 is not answered
        self.silent_ticks: tuple[int, int] = (0, -1)  # ticks [a, b) not answered
        self.kicks: dict[int, tuple[int, float]] = {}  # tick -> (joint, total torque)
        self.wheel = np.zeros(4)
        self.wheel_at: dict[int, np.ndarray] = {}  # tick -> wheel command from that tick on
        self.phi0: np.ndarray | None = None
        self.tau0: np.ndarray | None = None
        self.answered: set[int] = set()
        self.last_answer_ns = 0
        rel = zenoh.CongestionControl.DROP
        self.pub_tau = session.declare_publisher(keys.key(robot, keys.ARM_TORQUE), express=True,
                                                 priority=zenoh.Priority.REAL_TIME, congestion_control=rel)
        self.pub_w = session.declare_publisher(keys.key(robot, keys.WHEEL_VELOCITY), express=True,
                                               priority=zenoh.Priority.REAL_TIME, congestion_control=rel)
        self.pub_run = session.declare_publisher(keys.key(robot, keys.RUN))
        self.sub = session.declare_subscriber(keys.key(robot, keys.STATE), self._on_state)
        self.announced: list[RunControl] = []  # the bridge's safe-stop announcements (src "plant")
        self.sub_run = session.declare_subscriber(keys.key(robot, keys.RUN), self._on_run)
        self.tokens: list = []

    def declare_tokens(self) -> None:
        self.tokens = [self.s.liveliness().declare_token(keys.alive(self.robot, n)) for n in STANDIN_NODES]

    # --- the answer path (zenoh thread) -----------------------------------------------------
    def _on_state(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        raw = sample.payload.to_bytes()
        _, errs = bridge_contract.validate(raw, "plant_state")
        try:
            st = decode(raw, PlantState)
        except MessageError as e:
            errs = errs or [str(e)]
            st = None
        with self.cond:
            self.received += 1
            bad = bridge_contract.violations(errs)
            self.notes.update(e for e in errs if e.startswith("note:"))
            if bad:
                self.errors.append((st.tick if st else -1, "; ".join(bad)))
            if st is None:
                return
            self.arrivals.append((st.tick, now))
            self.states.setdefault(st.tick, st)
            self.cond.notify_all()
        self._answer(st)

    def _on_run(self, sample: zenoh.Sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RunControl)
        except MessageError:
            return
        if m.src == "plant":
            with self.cond:
                self.announced.append(m)
                self.cond.notify_all()

    def announcement(self, command: str, since: int, timeout: float = 1.0) -> RunControl | None:
        """The bridge's first `command` announcement whose tick is >= `since`."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                hit = next((m for m in self.announced if m.command == command and m.tick >= since), None)
                left = deadline - time.monotonic()
                if hit is not None or left <= 0:
                    return hit
                self.cond.wait(min(left, 0.1))

    def _answer(self, st: PlantState) -> None:
        k = st.tick
        if not self.answer or self.silent_ticks[0] <= k < self.silent_ticks[1]:
            return
        if k == 0 and time.monotonic() < self.hold_delay_until:
            return
        if self.phi0 is None:
            self.phi0, self.tau0 = phi_of(st), np.array(st.tau_t)
        tau = self.tau0 + HOLD_KP * (self.phi0 - phi_of(st)) - HOLD_KD * np.asarray(st.dq)
        ticks = [0, 1] if k == 0 else [k + 1]
        for j in ticks:
            t = tau.copy()
            if j in self.kicks:
                joint, total = self.kicks[j]
                t[joint] = total
            w = self.wheel_at.get(j)
            if w is not None:
                self.wheel = w
            self.pub_tau.put(encode(ArmTorque.make(j, j * DT, "arm", tau=t)))
            self.pub_w.put(encode(WheelVelocity.make(j, j * DT, "admittance", omega=self.wheel)))
        with self.cond:
            self.answered.add(k)
            self.last_answer_ns = time.time_ns()

    def answer_missed(self) -> None:
        """Answer, in order, every state received but not answered (after a silence)."""
        with self.cond:
            todo = [self.states[t] for t in sorted(self.states) if t not in self.answered]
        for st in todo:
            self._answer(st)

    # --- helpers for the main thread --------------------------------------------------------
    @property
    def last_tick(self) -> int:
        with self.cond:
            return max(self.states) if self.states else -1

    def wait_tick(self, tick: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not self.states or max(self.states) < tick:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.1))
        return True

    def max_gap_ms(self, a: int, b: int) -> float:
        """The longest wall-clock gap between the arrivals of consecutive states a..b [ms]."""
        with self.cond:
            first = {}
            for t, ns in self.arrivals:
                if a <= t <= b:
                    first.setdefault(t, ns)
        ns = [first[t] for t in sorted(first)]
        if len(ns) < b - a + 1:
            return math.inf  # a state missing: as bad as a stall
        return max(np.diff(ns)) / 1e6 if len(ns) > 1 else 0.0

    def run_control(self, command: str) -> None:
        self.pub_run.put(encode(RunControl(tick=0, t=0.0, src="bridge-check", command=command, arg="")))

    def status(self, timeout: float = 1.0) -> NodeStatus | None:
        for r in self.s.get(keys.status(self.robot, "plant"), timeout=timeout):
            if r.ok is None:
                continue
            try:
                return decode(r.ok.payload.to_bytes(), NodeStatus)
            except MessageError:
                return None
        return None

    def close(self) -> None:
        for t in self.tokens:
            try:
                t.undeclare()
            except Exception:  # zenoh may be closing
                pass
        self.tokens = []


class Check:
    """The sequence of requirements of docs/bridge.md, run against a live bridge."""

    def __init__(self, cfg: CheckConfig, out=print) -> None:
        self.cfg = cfg
        self.out = out
        self.results: list[Result] = []
        self.mode = cfg.mode

    def add(self, r: Result) -> Result:
        self.results.append(r)
        self.out(r.line())
        return r

    def run(self) -> list[Result]:
        session = open_session(self.cfg.session)
        si = StandIn(session, self.cfg.robot)
        try:
            self._run(si)
        finally:
            si.close()
            try:
                session.close()
            except Exception:  # already closed
                pass
        return self.results

    # --- the sequence -------------------------------------------------------------------
    def _run(self, si: StandIn) -> None:
        T = self.cfg.timeout_s
        if not self.liveliness(si, T):
            self.add(Result("start-up", False, "not attempted: no bridge on the mesh"))
            return
        st = si.status(timeout=2.0)
        self.status_result(st)
        if self.mode == "auto":
            self.mode = st.mode if st is not None and st.mode in ("lockstep", "realtime") else "lockstep"
        rt = self.mode == "realtime"
        si.hold_delay_until = time.monotonic() + 1e9 if rt else 0.0  # real time: count the re-sends first
        si.declare_tokens()
        t0 = time.monotonic()
        if not si.wait_tick(0, T):
            self.add(Result("start-up: state 0 once the controllers are live", False,
                            f"no valid state within {T:.0f} s of declaring node/platform, node/arm, node/admittance"))
            self.schema(si)  # payloads that arrived but broke the contract say why
            return
        self.add(Result("start-up: state 0 once the controllers are live", True,
                        f"state 0 after {time.monotonic() - t0:.2f} s"))
        if rt:
            self.startup_resend(si)
        if not si.wait_tick(400, T):
            self.add(Result("run: the bridge steps on the commands", False,
                            f"stuck at tick {si.last_tick} (waited {T:.0f} s for tick 400)"))
            self.finish(si)
            return
        self.initial_state(si)
        self.applied_tick(si, rt)
        self.saturation(si, rt)
        self.stale(si, rt)
        self.estop(si, rt)
        self.pause(si, rt)
        self.rate(si, rt)
        self.finish(si)

    def finish(self, si: StandIn) -> None:
        self.consecutive(si)
        self.schema(si)
        if self.cfg.stop:
            self.stop(si)

    # --- requirements --------------------------------------------------------------------
    def liveliness(self, si: StandIn, timeout: float) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if "plant" in live_nodes(si.s, self.cfg.robot, timeout=0.3):
                self.add(Result(f"liveliness token {keys.alive(self.cfg.robot, 'plant')}", True,
                                f"seen after {time.monotonic() - t0:.2f} s"))
                return True
            time.sleep(0.1)
        self.add(Result(f"liveliness token {keys.alive(self.cfg.robot, 'plant')}", False,
                        f"not seen within {timeout:.0f} s",
                        f"session: connect {list(self.cfg.session.connect)}; is the bridge running, with robot "
                        f"{self.cfg.robot!r}, listening there?"))
        return False

    def status_result(self, st: NodeStatus | None) -> None:
        name = f"status queryable {keys.status(self.cfg.robot, 'plant')}"
        if st is None:
            self.add(Result(name, False, "no valid NodeStatus reply within 2 s",
                            f"mode taken as {self.cfg.mode if self.cfg.mode != 'auto' else 'lockstep'}"))
            return
        miss = [k for k in ("tick", "paused", "estop_latched") if k not in st.counters]
        ok = not miss and st.mode in ("lockstep", "realtime")
        self.add(Result(name, ok, f"mode {st.mode!r}, counters {sorted(st.counters)[:6]}...",
                        f"missing counters {miss}" if miss else ("" if ok else f"unknown mode {st.mode!r}")))

    def startup_resend(self, si: StandIn) -> None:
        """Real time: state 0 is re-published every 20 ms until both command streams answered."""
        time.sleep(0.2)
        with si.cond:
            zs = [ns for tick, ns in si.arrivals if tick == 0]
        si.hold_delay_until = 0.0
        si.answer_missed()
        name = "start-up: state 0 re-sent every 20 ms until answered"
        if len(zs) < 3:
            self.add(Result(name, False, f"{len(zs)} copies of state 0 in 200 ms without an answer",
                            "a bridge must re-publish state 0 every 20 ms until cmd/arm/torque answered it"))
            return
        iv = np.diff(zs) / 1e6
        ok = 10.0 <= float(np.median(iv)) <= 40.0
        self.add(Result(name, ok, f"{len(zs)} copies in 200 ms, median interval {np.median(iv):.1f} ms"))
        if not si.wait_tick(1, 5.0):
            self.add(Result("start-up: the clock starts once answered", False, "no state 1 within 5 s of the answer"))

    def initial_state(self, si: StandIn) -> None:
        ini = bridge_contract.schema()["initial_state"]
        s0 = si.states.get(0)
        if s0 is None:
            return
        dq = float(np.max(np.abs(np.asarray(s0.q) - ini["q"])))
        dp = float(np.max(np.abs(np.asarray(s0.pose) - ini["pose"])))
        self.add(Result("initial state matches the controllers' scenario", dq < 0.05 and dp < 0.05,
                        f"max |q0 - q_initial| {dq:.4f} rad, max |pose0 - pose_initial| {dp:.4f}",
                        "" if dq < 0.05 and dp < 0.05 else f"expected q {ini['q']}, pose {ini['pose']} "
                        f"({ini['scenario']}); run the controllers with a matching --scenario"))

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
        peak = float(np.max(np.abs(r)))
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

    def _noise(self, si: StandIn, a: int, b: int, joint: int = 0) -> float:
        v = np.array([si.states[j].tau_t[joint] for j in range(a, b) if j in si.states])
        return float(np.std(np.diff(v))) if v.size > 3 else 0.05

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
            out[cmd] = float(np.mean(si.states[k + 3].wheel_rate) - np.mean(si.states[k].wheel_rate))
        a, b = out[WHEEL_LIMIT], out[100 * WHEEL_LIMIT]
        ratio = b / a if abs(a) > 1e-9 else math.inf
        ok = 0.5 < ratio < 1.5
        self.add(Result(f"wheel rate command saturated at +-{WHEEL_LIMIT:g} rad/s", ok,
                        f"three-tick step: wheel rate change {a:.3f} rad/s at the limit, {b:.3f} rad/s at 100x "
                        f"(ratio {ratio:.2f})" + (f"; {retried} step(s) repeated after a stall" if retried else ""),
                        "" if ok else f"the bridge must clip wheel rates to +-{WHEEL_LIMIT:g}"))

    def _wheels(self, si: StandIn, a: int, b: int) -> np.ndarray:
        return np.array([float(np.mean(si.states[j].wheel_rate)) for j in range(a, b) if j in si.states])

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

    def stale(self, si: StandIn, rt: bool) -> None:
        """Commands stop: real time: safe stop (wheels 0, arm held), resume without a jump;
        lockstep: the bridge waits (no state without commands)."""
        k = si.last_tick + 20
        si.wheel_at[k] = np.full(4, WHEEL_PROBE)
        si.wait_tick(k + 150, self.cfg.timeout_s)
        if not rt:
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
            si.wheel_at[si.last_tick + 5] = np.zeros(4)
            si.wait_tick(si.last_tick + 200, self.cfg.timeout_s)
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
            si.run_control("reset")
            k0 = si.last_tick
            self._announced(si, "the staleness stop", a, k0)
        self._blend(si, k0, "resume after the safe stop without a jump")
        si.wheel_at[si.last_tick + 5] = np.zeros(4)
        si.wait_tick(si.last_tick + 150, self.cfg.timeout_s)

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
        si.run_control("reset")
        k2 = si.last_tick
        self._announced(si, "the e-stop", k, k2)
        self._blend(si, k2, "reset releases the e-stop with a blend")
        self.add(Result("reset clears estop_latched", self._latched(si) == 0, f"estop_latched={self._latched(si)}"))
        si.wheel_at[si.last_tick + 5] = np.zeros(4)
        si.wait_tick(si.last_tick + 150, self.cfg.timeout_s)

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
                        "" if ok else "on 'pause' a bridge publishes no state (and holds the robot) until 'resume'"))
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

    def rate(self, si: StandIn, rt: bool) -> None:
        with si.cond:
            arr = [(t, ns) for t, ns in si.arrivals if t >= 100]
        first = {}
        for t, ns in arr:
            first.setdefault(t, ns)
        ticks = sorted(first)
        run = [t for t in ticks if t + 1 in first]
        iv = np.array([(first[t + 1] - first[t]) / 1e6 for t in run])
        if iv.size < 10:
            self.add(Result("rate and jitter", False, "too few states"))
            return
        rate = 1e3 / float(np.median(iv))
        jit = np.abs(iv - DT * 1e3)
        fig = (f"{rate:.0f} states/s (median interval {np.median(iv):.3f} ms), jitter |interval - 1 ms| "
               f"p50 {np.percentile(jit, 50):.3f} / p99 {np.percentile(jit, 99):.3f} / max {jit.max():.3f} ms "
               f"over {iv.size} intervals")
        if rt:
            ok = abs(rate - 1000.0) < 50.0 and float(np.percentile(jit, 99)) <= self.cfg.max_jitter_ms
            self.add(Result("real time: 1 kHz with bounded jitter", ok, fig))
        else:
            self.add(Result("lockstep: rate (paced by the answers)", True, fig))

    def consecutive(self, si: StandIn) -> None:
        with si.cond:
            seq = [t for t, _ in si.arrivals]
        # re-sent states (start-up, stall recovery) repeat the last tick: allowed; anything else is not
        gaps, back = 0, 0
        for a, b in zip(seq, seq[1:], strict=False):
            if b > a + 1:
                gaps += 1
            elif b < a:
                back += 1
        repeats = sum(1 for a, b in zip(seq, seq[1:], strict=False) if a == b)
        ok = gaps == 0 and back == 0 and bool(seq) and seq[0] == 0
        self.add(Result("consecutive ticks from 0", ok,
                        f"{len(seq)} states, ticks {seq[0] if seq else '-'}..{seq[-1] if seq else '-'}, {gaps} gaps, "
                        f"{back} backward, {repeats} re-sends",
                        "" if ok else "ticks must go 0, 1, 2, ... (a re-sent state repeats its tick)"))

    def schema(self, si: StandIn) -> None:
        with si.cond:
            n, errs, notes = si.received, list(si.errors), sorted(si.notes)
        ok = not errs and n > 0
        detail = "" if ok else f"first: tick {errs[0][0]}: {errs[0][1]}" if errs else "no state received"
        if notes:
            detail = (detail + "; " if detail else "") + "; ".join(notes)
        self.add(Result("schema and encoding (every state)", ok,
                        f"{n - len(errs)} of {n} states conform to services/bridge_schema.json", detail))

    def stop(self, si: StandIn) -> None:
        si.close()  # our tokens go first: a bridge may wait for the controllers again
        si.run_control("stop")
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0:
            if "plant" not in live_nodes(si.s, self.cfg.robot, timeout=0.3):
                self.add(Result("stop: the bridge leaves (run control 'stop')", True,
                                f"token gone after {time.monotonic() - t0:.2f} s"))
                return
            time.sleep(0.1)
        self.add(Result("stop: the bridge leaves (run control 'stop')", False, "token still live after 5 s"))


def run_check(cfg: CheckConfig, out=print) -> tuple[bool, list[Result]]:
    """Run every requirement; True when none failed."""
    results = Check(cfg, out).run()
    failed = [r for r in results if r.ok is False]
    out(f"bridge check: {sum(r.ok is True for r in results)} passed, {len(failed)} failed, "
        f"{sum(r.ok is None for r in results)} skipped")
    return not failed, results
