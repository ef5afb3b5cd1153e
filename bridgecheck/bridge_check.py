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
machine-readable contract (bridgecheck/bridge_schema.json, `bridgecheck.bridge_contract`). The
contract version the check speaks (`services.messages.SCHEMA_VERSION`) and the one the
bridge speaks (the `v` of its first `plant_state`, read before decoding) are reported
first; if they differ, the check stops there.

Real time also gets commands late on purpose (`Check.late`, in bridgecheck/safestop.py):
for 200 ticks state k is answered with the command of tick k - 1, whose tick has passed
when it arrives; the bridge must still apply it (the newest command replaces the held
one), or it latches the staleness stop, as it would against controllers whose answers run
a tick behind.

The jitter figures leave out the intervals that span the check's own pauses (pause /
resume, lockstep commands withheld: `StandIn.own_pause`, `bridgecheck.stream.intervals`).

Use only on a robot whose arm and base are free to move a little: the kicks are one tick
long (joint 1, up to 100x its torque limit requested, which the bridge must saturate) and
the wheels turn at 2 rad/s for a few hundred ms.

Layout: this module keeps the sequence (`Check.run`, `_run`, `finish`), `summary` and
`run_check`; `Check` composes the requirement groups, one module each: `lifecycle`
(liveliness, status, version, start-up, stop), `probes` (kicks and wheel steps: applied
tick, saturation), `safestop` (late commands, staleness, latency, e-stop, pause) and `stream` (rate
and jitter, consecutive ticks, schema). `standin` is the controllers' stand-in, `results`
holds `Result` and `CheckConfig`, `params` the figures the groups share. Other code imports
each name from its owning module; `__all__` is this module's own front (and `StandIn`,
`Result`, `CheckConfig`, which the front's signatures use).
"""

from __future__ import annotations

import time

import zenoh

from bridgecheck.lifecycle import LifecycleChecks
from bridgecheck.probes import MotionProbes
from bridgecheck.results import CheckConfig, Result
from bridgecheck.safestop import SafeStopChecks
from bridgecheck.standin import StandIn
from bridgecheck.stream import StreamChecks
from services.messages import SCHEMA_VERSION
from services.session import open_session

__all__ = ["Check", "CheckConfig", "Result", "StandIn", "run_check", "summary"]


class Check(LifecycleChecks, MotionProbes, SafeStopChecks, StreamChecks):
    """The sequence of requirements of docs/bridge.md, run against a live bridge."""

    def __init__(self, cfg: CheckConfig, out=print) -> None:
        self.cfg = cfg
        self.out = out
        self.results: list[Result] = []
        self.mode = cfg.mode
        self.bridge_version: object = None  # the contract version the bridge speaks (first plant_state)

    def run(self, session: zenoh.Session | None = None) -> list[Result]:
        """Run the sequence on `session` (default: one opened from cfg.session); the session
        is closed at the end either way."""
        session = open_session(self.cfg.session) if session is None else session
        si = StandIn(session, self.cfg.robot)
        try:
            self._run(si)
        finally:
            si.close()
            si.closed = True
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
        self.out(f"contract version: the check speaks {SCHEMA_VERSION} (services.messages.SCHEMA_VERSION)")
        st = si.status(timeout=2.0)
        other = st is None and si.status_version not in (None, SCHEMA_VERSION)
        if not other:  # a reply in another version: the version requirement below says so
            self.status_result(st)
        if self.cfg.confirm is not None and not (st is not None and st.simulator):
            self.cfg.confirm(st)  # a robot: the check moves it only once confirmed (raises otherwise)
        if self.mode == "auto":
            self.mode = st.mode if st is not None and st.mode in ("lockstep", "realtime") else "lockstep"
        rt = self.mode == "realtime"
        si.hold_delay_until = time.monotonic() + 1e9 if rt else 0.0  # real time: count the re-sends first
        si.declare_tokens()
        t0 = time.monotonic()
        got = si.wait_tick(0, T)
        if not self.version(si, got):
            return
        if other:
            self.status_result(st)
        if not got:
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
        self.late(si, rt)
        self.stale(si, rt)
        self.latency(si, rt)
        self.estop(si, rt)
        self.pause(si, rt)
        self.rate(si, rt)
        self.finish(si)

    def finish(self, si: StandIn) -> None:
        self.consecutive(si)
        self.schema(si)
        if self.cfg.stop:
            self.stop(si)


def summary(chk: Check) -> dict:
    """The run as plain JSON types (`wmm bridge check --json`)."""
    res = chk.results
    return {"ok": not any(r.ok is False for r in res), "passed": sum(r.ok is True for r in res),
            "failed": sum(r.ok is False for r in res), "skipped": sum(r.ok is None for r in res),
            "mode": chk.mode, "contract_version": SCHEMA_VERSION, "bridge_version": chk.bridge_version,
            "results": [r.as_dict() for r in res]}


def run_check(cfg: CheckConfig, out=print, session: zenoh.Session | None = None) -> tuple[bool, list[Result], dict]:
    """Run every requirement: (True when none failed, the results, `summary`). `session`:
    an open one to use (and close), else one is opened from cfg.session."""
    chk = Check(cfg, out)
    results = chk.run(session)
    s = summary(chk)
    out(f"bridge check: {s['passed']} passed, {s['failed']} failed, {s['skipped']} skipped")
    return s["ok"], results, s
