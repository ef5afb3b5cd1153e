"""The fault suite's set under test (faultsuite.faults): node processes on free loopback
ports with a unique robot name, multicast off, and an observer session on them that keeps
the states, the exact states (sim/truth: the cases score true errors), telemetry and
commands it sees, counts out-of-limit commands on the wire, and restarts and resets nodes
as `wmm up`'s supervisor and an operator would. Only the processes a `Rig` started are
ever stopped.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import tempfile
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from services import keys
from services.keys import CONTROLLER_NODES
from services.launch import endpoint, free_port_base, respawn, spawn_set, stop_set
from services.messages import MessageError, NodeStatus, PlantTruth, RunControl, Telemetry, decode, encode
from services.safe_stop import STALE_TICKS
from services.session import SessionConfig, live_nodes, open_session
from vdc_core.robot_params import ARM_JOINTS, WHEEL_RATE_LIMIT

TAU_LIMIT = np.array([j.tau_limit for j in ARM_JOINTS])  # [N m], Gen3 (robot_params)
SAFE_STOP_TICKS = STALE_TICKS  # the plant latches after a command stream is this many ticks old
TRUTH_KEPT = 5000  # exact states the observer keeps (sim/truth at 50 Hz: 100 s)
FRESH_TICKS = 10  # a restarted set's commands count as flowing within this many ticks of the newest state ...
FRESH_S = 0.2  # ... for this long in a row (commands_flowing)
# Real time with the plant (and the light admittance) on CPU 0 and the two VDC controllers on
# CPU 1: the commands cross processes (where the faults are injected) and neither CPU is
# saturated (measured: the admittance starved behind the controllers on one CPU).
RT_CPUS = "plant:0,admittance:0,arm:1,platform:1"


def max_step_per_tick(states: list, field: int) -> float:
    """The largest change of states[i][field] between consecutive plant ticks (field: an
    index into the rig's (tick, wall, ee, wheel_rate) records). A tick seen twice counts
    once, arrival order does not matter, and a pair across ticks the subscriber missed is
    skipped rather than read as one jump (NaN: no consecutive pair)."""
    by_tick = {s[0]: np.asarray(s[field], dtype=float) for s in states}
    steps = [float(np.abs(by_tick[k + 1] - by_tick[k]).max()) for k in by_tick if k + 1 in by_tick]
    return max(steps) if steps else math.nan


@dataclass(frozen=True)
class Case:
    """One case's outcome: passed, and the figures that decided it (names and values as
    `wmm faults --json` prints them under the case: docs/reliability.md)."""

    passed: bool
    figures: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"passed": bool(self.passed), **self.figures}


# ---------------------------------------------------------------------------- the set under test


class Rig:
    """A set of node processes and an observer session on it (the suite's view of the robot)."""

    def __init__(self, groups: list[list[str]], mode: str, extra: list[str] = (), env: dict | None = None,
                 log_dir: str | None = None) -> None:
        self.robot = "f" + uuid.uuid4().hex[:10]
        self.base = free_port_base(len(groups))
        self.dir = tempfile.mkdtemp(prefix="wmm-faults-")
        self.log = open(Path(log_dir or self.dir) / f"{self.robot}.log", "wb")
        full_env = dict(os.environ, OPENBLAS_NUM_THREADS="1", **(env or {}))
        args = ["--mode", mode, "--duration", "0", "--log-level", "WARNING", "--telemetry-hz", "50",
                "--state-dir", self.dir] + list(extra)
        self.children = spawn_set(groups, self.base, args, self.robot, env=full_env, stdout=self.log,
                                  stderr=self.log)
        self.endpoints = [c["listen"] for c in self.children]
        await_listening([self.base + i for i in range(len(groups))], timeout=120.0)
        self.session = open_session(SessionConfig(listen=(endpoint(0),), connect=tuple(self.endpoints),
                                                  connect_timeout_ms=2000, gossip=False))
        self.states: deque = deque(maxlen=20000)  # (tick, wall, ee xyz, wheel_rate, finite)
        self.tel: dict[str, deque] = {}
        self.truth: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # tick -> exact (q, pose), sim/truth
        self.bad_cmds = 0  # non-finite or beyond-limit commands seen on the wire
        self.last_cmd: dict[str, float] = {}  # producer -> wall time of its last command seen
        self.last_cmd_tick: dict[str, int] = {}  # producer -> the tick of its last command seen
        self.lost: dict[str, float] = {}  # node -> wall time its liveliness was lost
        self._subs = [
            self.session.declare_subscriber(keys.key(self.robot, keys.STATE), self._on_state),
            self.session.declare_subscriber(keys.telemetry(self.robot, "*"), self._on_tel),
            self.session.declare_subscriber(keys.key(self.robot, keys.TRUTH), self._on_truth),
            self.session.declare_subscriber(keys.key(self.robot, keys.ARM_TORQUE), self._on_cmd),
            self.session.declare_subscriber(keys.key(self.robot, keys.WHEEL_VELOCITY), self._on_cmd),
            self.session.liveliness().declare_subscriber(keys.alive(self.robot, "*"), self._on_live),
        ]

    # observer callbacks
    def _on_state(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes())
        except MessageError:
            return
        self.states.append((m.tick, time.monotonic(), np.array(m.ee_pose[:3]), np.array(m.wheel_rate)))

    def _on_tel(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), Telemetry)
        except MessageError:
            return
        self.tel.setdefault(m.node, deque(maxlen=5000)).append((m.tick, m.t, m.arrays))

    def _on_truth(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), PlantTruth)
        except MessageError:
            return
        if len(self.truth) >= TRUTH_KEPT:  # the oldest out (dicts keep insertion order)
            del self.truth[next(iter(self.truth))]
        self.truth[m.tick] = (np.array(m.q), np.array(m.pose))

    def _on_cmd(self, sample) -> None:
        # The fuzz cases put garbage here too; the plant refuses (and counts) what fails to decode.
        try:
            raw = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            arr = raw.get("tau") or raw.get("omega")
            a = np.frombuffer(arr[1], dtype="<f8") if isinstance(arr, list) else np.array([np.nan])
        except (ValueError, TypeError, AttributeError, IndexError, msgpack.UnpackException):
            return
        if a.shape != (7 if "tau" in raw else 4,):
            return  # a mis-shaped payload: the plant refuses it
        producer = "arm" if "tau" in raw else "admittance"
        self.last_cmd[producer] = time.monotonic()
        if isinstance(raw.get("tick"), int):
            self.last_cmd_tick[producer] = raw["tick"]
        lim = TAU_LIMIT if "tau" in raw else WHEEL_RATE_LIMIT
        if not np.isfinite(a).all() or (raw.get("type") == "arm_torque" and np.any(np.abs(a) > 10 * lim)):
            self.bad_cmds += 1  # the plant saturates anything finite; a 10x excess means a broken law

    def _on_live(self, sample) -> None:
        import zenoh

        node = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.DELETE:
            self.lost[node] = time.monotonic()

    # queries
    def wait_live(self, names: set[str], timeout: float = 180.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if names <= set(live_nodes(self.session, self.robot, timeout=0.3)):
                return True
            time.sleep(0.1)
        return False

    def commands_flowing(self, since: float, timeout: float = 30.0) -> bool:
        """Both command streams seen again after `since` (a restarted node answers) and fresh,
        their newest command within FRESH_TICKS of the newest state, for FRESH_S in a row: a
        reset sent before that would re-latch the stop on a stream still stale, the restarted
        node's first answers catching up (measured: 4 of 12 `kill_admittance` runs at 1x
        re-latched at the reset on the wheel stream, with its first command seen only)."""
        deadline = time.monotonic() + timeout
        fresh_from = None
        while time.monotonic() < deadline:
            k, now = self.tick(), time.monotonic()
            fresh = all(self.last_cmd.get(p, 0.0) > since and self.last_cmd_tick.get(p, -10**9) >= k - FRESH_TICKS
                        for p in ("arm", "admittance"))
            fresh_from = (fresh_from or now) if fresh else None
            if fresh_from is not None and now - fresh_from >= FRESH_S:
                return True
            time.sleep(0.02)
        return False

    def restart_and_reset(self, node: str, resume_ticks: int, drop_env: str | None = None) -> dict:
        """Restart `node` as `wmm up`'s supervisor would (dialling every other node; without
        the env variable `drop_env`), and once its commands flow, check the stop still holds,
        reset it and let `resume_ticks` run. Returns the figures and the reset tick."""
        child = self.child(node)
        if drop_env:
            child["popen"]["env"] = {k: v for k, v in (child["popen"]["env"] or os.environ).items() if k != drop_env}
        t_respawn = time.monotonic()
        respawn(child, self.endpoints)
        back = self.wait_live({node}, timeout=90.0)
        flowing = self.commands_flowing(t_respawn)
        held = bool(self.status("plant").get("estop_latched"))
        k_reset = self.tick()
        self.run_control("reset")
        log_at_reset = self.log_size()
        advanced = self.wait_tick(k_reset + resume_ticks, timeout=30.0)
        after = self.status("plant")
        out = {"restarted": back, "commands_flowing_before_reset": flowing, "held_until_reset": held,
               "runs_after_reset": advanced, "released_by_reset": not after.get("estop_latched", 1),
               "k_reset": k_reset}
        if after.get("estop_latched"):  # why: the plant's log says which stream went stale
            out["relatched_at"] = int(after.get("latched_at", -1))
            out["host_latch"] = "after the reset"  # the restarted set had answered (faults.host_latch)
            out["log_since_reset"] = self.log_since(log_at_reset)
        return out

    def tick(self) -> int:
        return self.states[-1][0] if self.states else -1

    def wait_tick(self, k: int, timeout: float = 180.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.tick() < k:
            time.sleep(0.02)
        return self.tick() >= k

    def node_status(self, node: str, timeout: float = 2.0, tries: int = 1) -> NodeStatus | None:
        """The node's status, asking up to `tries` times (a busy host can leave one query
        unanswered); None when none was answered."""
        for _ in range(tries):
            for r in self.session.get(keys.status(self.robot, node), timeout=timeout):
                if r.ok is not None:
                    try:
                        return decode(r.ok.payload.to_bytes(), NodeStatus)
                    except MessageError:
                        pass
        return None

    def status(self, node: str, timeout: float = 2.0) -> dict:
        st = self.node_status(node, timeout)
        return st.counters if st is not None else {}

    def run_control(self, command: str) -> None:
        self.session.put(keys.key(self.robot, keys.RUN), encode(RunControl(tick=0, t=0.0, src="faults",
                                                                           command=command)))

    def started(self, settle_ticks: int, names: set[str] | None = None) -> str | None:
        """None once every node is live and the plant passed `settle_ticks`; else why not."""
        names = names or {"plant", *CONTROLLER_NODES}
        if not self.wait_live(names):
            live = set(live_nodes(self.session, self.robot, timeout=0.5))
            return f"not live: {sorted(names - live)}; log: {self.log_tail()}"
        if not self.wait_tick(settle_ticks):
            return f"plant at tick {self.tick()} (< {settle_ticks}); plant status {self.status('plant')}; " \
                   f"log: {self.log_tail()}"
        return None

    def log_size(self) -> int:
        self.log.flush()
        return Path(self.log.name).stat().st_size

    def log_since(self, offset: int, n: int = 1200) -> str:
        self.log.flush()
        with open(self.log.name, "rb") as f:
            f.seek(offset)
            return f.read(n).decode(errors="replace")

    def latch_reason(self) -> str:
        """The plant's log line on the first latch: which stream went stale or stayed late, how old."""
        self.log.flush()
        for line in Path(self.log.name).read_text(errors="replace").splitlines():
            if any(f'"{m}' in line for m in ("stale command stream, safe stop", "late command stream, safe stop",
                                               "e-stop latched")):
                return line[-300:]
        return ""

    def log_tail(self, n: int = 600) -> str:
        self.log.flush()
        return Path(self.log.name).read_text(errors="replace")[-n:]

    def child(self, node: str) -> dict:
        return next(c for c in self.children if node in c["nodes"])

    def close(self) -> None:
        try:
            self.session.close()
        except Exception:  # the session may already be gone
            pass
        stop_set(self.children, timeout=4.0)
        self.log.close()
        shutil.rmtree(self.dir, ignore_errors=True)


def await_listening(ports: list[int], timeout: float) -> None:
    """Wait until every node process accepts TCP on its port (they import and compile first)."""
    deadline = time.monotonic() + timeout
    for port in ports:
        while time.monotonic() < deadline:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                sock.settimeout(0.5)
                if sock.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)


def rig_rt(env: dict | None = None, pace: float = 1.0) -> Rig:
    e = {"WMM_CPUS": RT_CPUS, **(env or {})}
    return Rig([["plant"], ["platform"], ["arm"], ["admittance"]], "realtime", extra=["--pace", f"{pace:g}"], env=e)


def tracking(rig: Rig, since: float, until: float = math.inf) -> dict[str, float]:
    """Max joint error [rad] and platform (x, y) error [m] from `since` to `until` [s], true: the
    desired values in the platform's telemetry against the plant's exact state of the same
    tick (sim/truth; both come every 20th tick). The errors the law sees (its estimates, in
    the same telemetry) are given beside them, as `..._measured`; NaN: no tick had both."""
    e_q, e_p, m_q, m_p = [], [], [], []
    truth = dict(rig.truth)
    for tick, t, a in list(rig.tel.get("platform", [])):
        if not since <= t <= until:
            continue
        if "e_q" in a:
            m_q.append(np.abs(a["e_q"]).max())
        if "e_pose" in a:
            m_p.append(np.abs(a["e_pose"][:2]).max())
        if tick in truth:
            q, pose = truth[tick]
            if "q_d" in a:
                e_q.append(np.abs(a["q_d"] - q).max())
            if "pose_d" in a:
                e_p.append(np.abs(a["pose_d"][:2] - pose[:2]).max())

    def worst(e: list) -> float:
        return float(max(e)) if e else math.nan

    return {"max_joint_error_rad": worst(e_q), "max_platform_error_m": worst(e_p),
            "max_joint_error_measured_rad": worst(m_q), "max_platform_error_measured_m": worst(m_p),
            "scored_ticks": len(e_q)}
