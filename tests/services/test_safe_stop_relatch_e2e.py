"""End to end: a bridge that latches again at the tick of its first reset cannot make the
controllers lunge.

The toy bridge (written from docs/bridge.md alone) runs in lockstep with `wmm up --without
plant`: an operator's e-stop, a reset that the bridge answers by announcing the reset and a
new latch at that same tick (a stream still stale at the reset), then a second reset. While
the bridge holds the robot, every controller stays held and its tracking error does not
grow; after the second reset the wheel command rises smoothly and no joint moves faster
than in the tracking before the stop. Before the fix the held reference jumped by the time
held (the bug report: error 0.037 rad -> 0.257 rad, wheel command 14 rad/s within 500 ticks).
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from services import keys
from services.keys import CONTROLLER_NODES
from services.launch import endpoint, free_port_base
from services.messages import MessageError, NodeStatus, PlantState, RunControl, Telemetry, WheelVelocity, decode, encode
from services.session import SessionConfig, live_nodes, open_session
from tests.services.conftest import toy_bridge_cmd, unique_robot, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.lockstep]



class Observer:
    """A zenoh session on the bridge and the set: states, wheel commands, telemetry, status."""

    def __init__(self, robot: str, connect: list[str]) -> None:
        self.robot = robot
        self.s = open_session(SessionConfig(listen=(endpoint(0),), connect=tuple(connect), connect_timeout_ms=2000,
                                            gossip=False))
        self.q: dict[int, np.ndarray] = {}
        self.omega: dict[int, np.ndarray] = {}
        self.e: list[tuple[float, float]] = []  # (t, max |error|) the platform sees: EE [m], pose (x, y) [m]
        self.runs: list[tuple[str, str, int]] = []
        self.subs = [
            self.s.declare_subscriber(keys.key(robot, keys.STATE), self._state),
            self.s.declare_subscriber(keys.key(robot, keys.WHEEL_VELOCITY), self._wheels),
            self.s.declare_subscriber(keys.telemetry(robot, "platform"), self._tel),
            self.s.declare_subscriber(keys.key(robot, keys.RUN), self._run),
        ]

    def _state(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), PlantState)
        except MessageError:
            return
        self.q[m.tick] = np.array(m.theta)

    def _wheels(self, sample) -> None:
        m = decode(sample.payload.to_bytes(), WheelVelocity)
        self.omega[m.tick] = np.array(m.omega)

    def _tel(self, sample) -> None:
        m = decode(sample.payload.to_bytes(), Telemetry)
        e = [np.abs(m.arrays[k][:3]).max() for k in ("e_q", "e_ee", "e_pose") if k in m.arrays]
        if e:
            self.e.append((m.t, float(max(e))))

    def _run(self, sample) -> None:
        m = decode(sample.payload.to_bytes(), RunControl)
        self.runs.append((m.src, m.command, m.tick))

    @property
    def tick(self) -> int:
        return max(self.q, default=-1)

    def wait_tick(self, k: int, timeout: float = 60.0) -> bool:
        return wait_until(lambda: self.tick >= k, timeout)

    def held(self, node: str) -> int | None:
        for r in self.s.get(keys.status(self.robot, node), timeout=2.0):
            if r.ok is not None:
                return decode(r.ok.payload.to_bytes(), NodeStatus).counters.get("held")
        return None

    def send(self, command: str) -> None:
        self.s.put(keys.key(self.robot, keys.RUN), encode(RunControl(tick=0, t=0.0, src="cli", command=command)))

    def error_since(self, t0: float) -> float:
        return max((e for t, e in self.e if t >= t0), default=float("nan"))


def test_a_bridge_relatching_at_its_first_reset_leaves_the_reference_held_and_resumes_smoothly(procs, tmp_path):
    robot, port = unique_robot(), free_port_base(1)
    base = free_port_base(3)
    procs.start(toy_bridge_cmd(robot, endpoint(port), "--relatch-resets", "1"))
    pid_file = tmp_path / "up.json"
    procs.start([sys.executable, "-m", "services.cli", "up", "--without", "plant", "--no-dashboard", "--robot", robot,
                 "--bridge", endpoint(port), "--port-base", str(base), "--pid-file", str(pid_file),
                 "--trajectory", "dual1", "--quiet"])
    assert wait_until(pid_file.exists, 60.0)
    ctrl_eps = [c["listen"] for c in json.loads(pid_file.read_text())["children"]]
    obs = Observer(robot, [endpoint(port), *ctrl_eps])
    try:
        assert wait_until(lambda: {"plant", *CONTROLLER_NODES} <= set(live_nodes(obs.s, robot, timeout=0.3)), 120.0)
        assert obs.wait_tick(1500, 120.0), obs.tick
        before = [obs.q[k] for k in sorted(obs.q) if obs.tick - 1000 <= k]
        typical_dq = float(np.abs(np.diff(before, axis=0)).max())
        w_tracking = max(float(np.abs(w).max()) for w in list(obs.omega.values()))

        obs.send("estop")
        assert wait_until(lambda: all(obs.held(n) == 1 for n in CONTROLLER_NODES), 20.0)
        k = obs.tick
        assert obs.wait_tick(k + 300)
        t_hold = obs.tick * 1e-3
        e_held = obs.error_since(t_hold - 0.2)

        obs.send("reset")  # answered: reset and a new latch at the same tick
        assert wait_until(lambda: [c for s, c, _ in obs.runs if s == "plant"][-2:] == ["reset", "estop"], 20.0), \
            obs.runs
        k = obs.tick
        assert obs.wait_tick(k + 500)
        assert all(obs.held(n) == 1 for n in CONTROLLER_NODES), {n: obs.held(n) for n in CONTROLLER_NODES}
        e_relatched = obs.error_since(k * 1e-3 + 0.05)
        # the robot stands still: the controllers' error must not grow (the bug: 0.027 -> 93 mm)
        assert e_relatched <= 1.5 * e_held + 1e-3, (e_held, e_relatched)

        obs.send("reset")
        assert wait_until(lambda: all(obs.held(n) == 0 for n in CONTROLLER_NODES), 20.0)
        k_reset = obs.tick
        assert obs.wait_tick(k_reset + 1200, 60.0)
        w = np.array([obs.omega[j] for j in sorted(obs.omega) if k_reset - 5 <= j <= k_reset + 1000])
        steps = np.abs(np.diff(w, axis=0)).max()
        # within 1 rad/s, or what the reference asked of the wheels before the stop (dual1: 1.1 rad/s);
        # the bug: 0.3 rad/s per tick, up to 14 rad/s
        assert steps <= 0.05 and np.abs(w).max() <= max(1.0, 1.2 * w_tracking), (steps, np.abs(w).max(), w_tracking)
        after = [obs.q[j] for j in sorted(obs.q) if k_reset <= j <= k_reset + 1000]
        dq_after = float(np.abs(np.diff(after, axis=0)).max())
        assert dq_after <= max(2 * typical_dq, 2e-4), (dq_after, typical_dq)  # the bug: 0.14 rad in 250 ticks
    finally:
        obs.s.close()
