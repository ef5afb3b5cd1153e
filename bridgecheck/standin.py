"""The controllers' stand-in of the bridge check (`StandIn`): on zenoh it declares their
liveliness tokens, answers every state with the hold law of docs/bridge.md (and the probes
the check places), and keeps every state and its arrival time for the requirements."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import msgpack
import numpy as np
import zenoh

from bridgecheck import bridge_contract
from bridgecheck.params import DT
from services import keys
from services.messages import (
    SCHEMA_VERSION,
    ArmTorque,
    MessageError,
    NodeStatus,
    PlantState,
    RunControl,
    WheelVelocity,
    decode,
    encode,
)
from vdc_core.robot_params import ARM_JOINTS

HOLD_KP = np.array(bridge_contract.schema()["hold"]["kp_Nm_per_rad"])
HOLD_KD = np.array(bridge_contract.schema()["hold"]["kd_Nms_per_rad"])
K_F = np.array([j.k_f for j in ARM_JOINTS])
STANDIN_NODES = keys.CONTROLLER_NODES


def raw_version(raw: bytes) -> object:
    """The `v` field of a raw msgpack map (None if there is none), before any decoding."""
    try:
        d = msgpack.unpackb(raw, raw=False, strict_map_key=False)
    except Exception:  # msgpack raises several types
        return None
    v = d.get("v") if isinstance(d, dict) else None
    return v if isinstance(v, (int, float, str)) and not isinstance(v, bool) else None


def phi_of(s: PlantState) -> np.ndarray:
    """Motor side from the sensors: the joint position theta the robot reports (docs/bridge.md,
    the hold law)."""
    return np.asarray(s.theta)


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
        self.late_ticks: tuple[int, int] = (0, -1)  # states [a, b) answered with tick k - 1 (late)
        # states [a, b): the arm torque `lag` ticks older, but on time for every `every`-th state from a
        self.lag_ticks: tuple[int, int, int, int] = (0, -1, 0, 0)
        self.own: list[tuple[int, int]] = []  # the check's own pauses: wall ns (start, end), `own_pause`
        self.bridge_version: object = None  # `v` of the first plant_state received (raw msgpack)
        self.kicks: dict[int, tuple[int, float]] = {}  # tick -> (joint, total torque)
        self.wheel = np.zeros(4)
        self.wheel_at: dict[int, np.ndarray] = {}  # tick -> wheel command from that tick on
        self.phi0: np.ndarray | None = None
        self.tau0: np.ndarray | None = None
        self.answered: set[int] = set()
        self.last_answer_ns = 0
        self.closed = False  # the session is closing: states still arriving are ignored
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
        self.status_version: object = None

    def declare_tokens(self) -> None:
        self.tokens = [self.s.liveliness().declare_token(keys.alive(self.robot, n)) for n in STANDIN_NODES]

    # --- the answer path (zenoh thread) -----------------------------------------------------
    def _on_state(self, sample: zenoh.Sample) -> None:
        if self.closed:
            return
        now = time.time_ns()
        raw = sample.payload.to_bytes()
        if self.bridge_version is None:
            v = raw_version(raw)
            with self.cond:
                if self.bridge_version is None and v is not None:
                    self.bridge_version = v
                    self.cond.notify_all()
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
        tau = self.tau0 + HOLD_KP * (self.phi0 - phi_of(st)) - HOLD_KD * np.asarray(st.dtheta)
        ticks = [0, 1] if k == 0 else [k - 1] if self.late_ticks[0] <= k < self.late_ticks[1] else [k + 1]
        a, b, lag, every = self.lag_ticks
        if not a <= k < b or (every and (k - a) % every == 0):
            lag = 0
        for j in ticks:
            t = tau.copy()
            if j in self.kicks:
                joint, total = self.kicks[j]
                t[joint] = total
            w = self.wheel_at.get(j)
            if w is not None:
                self.wheel = w
            try:
                self.pub_tau.put(encode(ArmTorque.make(j - lag, (j - lag) * DT, "arm", tau=t)))
                self.pub_w.put(encode(WheelVelocity.make(j, j * DT, "admittance", omega=self.wheel)))
            except zenoh.ZError:  # the session closed under a late state (a bridge that did not stop)
                return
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

    @property
    def version_differs(self) -> bool:
        return self.bridge_version is not None and self.bridge_version != SCHEMA_VERSION

    def wait_tick(self, tick: int, timeout: float) -> bool:
        """Wait for state `tick`; False after `timeout`, or at once if the bridge speaks
        another contract version (no state of it can be decoded)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not self.states or max(self.states) < tick:
                left = deadline - time.monotonic()
                if left <= 0 or self.version_differs:
                    return False
                self.cond.wait(min(left, 0.1))
        return True

    @contextmanager
    def own_pause(self) -> Iterator[None]:
        """A stretch in which the check itself stops the bridge's states (pause, commands
        withheld): the intervals that overlap it are left out of the jitter (`intervals`)."""
        start = time.time_ns()
        try:
            yield
        finally:
            with self.cond:
                self.own.append((start, time.time_ns()))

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
        self.status_version = None  # `v` of the reply (raw msgpack), when it could not be decoded
        for r in self.s.get(keys.status(self.robot, "plant"), timeout=timeout):
            if r.ok is None:
                continue
            raw = r.ok.payload.to_bytes()
            try:
                return decode(raw, NodeStatus)
            except MessageError:
                self.status_version = raw_version(raw)
                return None
        return None

    def close(self) -> None:
        for t in self.tokens:
            try:
                t.undeclare()
            except Exception:  # zenoh may be closing
                pass
        self.tokens = []
