"""The bridge check's requirements on the bridge's life: its liveliness token, status
queryable and contract version, the start-up (state 0 re-sent until answered, the initial
state), and the stop at the end."""

from __future__ import annotations

import time

import numpy as np

from bridgecheck import bridge_contract
from bridgecheck.results import Requirements, Result
from bridgecheck.standin import StandIn
from services import keys
from services.messages import SCHEMA_VERSION, NodeStatus
from services.session import live_nodes

# Beyond this the controllers hold where the robot is instead of tracking: vdc_core.controllers'
# START_TOLERANCE (not imported: it loads pinocchio; tests/bridgecheck pins the two equal).
START_TOLERANCE = 0.05  # [rad], [m]

VERSIONS = "docs/bridge.md, 'Contract versions'"  # where the changes between contract versions are listed


class LifecycleChecks(Requirements):
    """Start-up, version, liveliness and status requirements, and the stop."""

    def version(self, si: StandIn, got: bool) -> bool:
        """The contract version of the bridge's first plant_state (raw `v`) against the
        check's; False (the check ends here) when they differ."""
        with si.cond:
            v = si.bridge_version
        self.bridge_version = v
        name = "contract version (v of the first plant_state)"
        if v is None:
            if got:  # a state decoded, so it was this version; a v-less payload never decodes
                self.bridge_version = v = SCHEMA_VERSION
            else:
                return True  # nothing received: start-up says so
        if v == SCHEMA_VERSION:
            self.add(Result(name, True, f"the check speaks {SCHEMA_VERSION}, the bridge speaks {v}"))
            return True
        self.add(Result(name, False, f"the bridge speaks contract version {v!r}, this check speaks "
                        f"{SCHEMA_VERSION}: not checked further (what changed between them: {VERSIONS})"))
        return False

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
        what = "a simulator" if st.simulator else "not a simulator"
        self.add(Result(name, ok, f"mode {st.mode!r}, {what}, counters {sorted(st.counters)[:6]}...",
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
        # theta starts at the link angle (the actuators initialise on their output sensors)
        dq = float(np.max(np.abs(np.asarray(s0.theta) - ini["q"])))
        dp = float(np.max(np.abs(np.asarray(s0.pose) - ini["pose"])))
        ok = dq < START_TOLERANCE and dp < START_TOLERANCE
        self.add(Result("initial state matches the controllers' scenario", ok,
                        f"max |theta0 - q_initial| {dq:.4f} rad, max |pose0 - pose_initial| {dp:.4f}",
                        "" if ok else f"expected theta {ini['q']}, pose {ini['pose']} "
                        f"({ini['scenario']}); run the controllers with a matching --scenario"))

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
