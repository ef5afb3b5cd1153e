"""The side channels of a host: gain edits, the active-gains and status queryables, and
run control (stop, pause, resume, e-stop, reset).

Gain edits are typed and bounded by the node's controller (`set_gains` raises ValueError
naming the broken bound), applied between ticks under the step lock, rate-limited to 10
per second per node, logged, and acknowledged on ``config/<node>/gains/ack``.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import numpy as np
import zenoh

from services import keys
from services.host_api import ClockPlant, ControlLinks, HostSettings, MessageCounters, RunState
from services.messages import GainsAck, GainsUpdate, MessageError, NodeStatus, RunControl, decode, encode
from services.nodes.base import DT, Node
from services.safe_stop import PLANT, SafeStopFollower
from services.scheduler import LockstepScheduler
from services.session import plant_status
from vdc_core.task import TRAJECTORIES

log = logging.getLogger("wmm.control")

GAINS_MIN_INTERVAL_S = 0.1  # at most 10 gain updates per second per node


def plain_gains(g: dict) -> dict:
    """Gains as msgpack-able numbers / lists of numbers."""
    out: dict[str, Any] = {}
    for k, v in (g or {}).items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, list | tuple):
            out[str(k)] = [float(x) for x in v]
        elif isinstance(v, int | float | np.floating | np.integer) and not isinstance(v, bool):
            out[str(k)] = float(v)
    return out


class ControlPlane:
    """Gains, status and run control for the nodes of one host.

    Args:
        nodes: the host's nodes; plant: the clock master among them (None: a controller set).
        consumers: node name -> its scheduler (or the real-time plant clock).
        cfg: the host's settings (robot, mode).
        run: the host's run state (writes the restart request; reads pause, re-sent states).
        counters: the host's message counters (counts bad run control and gains; status).
        links: the host's step lock, stop event, pause, and each node's next tick and rate.
    """

    def __init__(self, nodes: list[Node], plant: ClockPlant | None, consumers: Mapping[str, Any],
                 cfg: HostSettings, run: RunState, counters: MessageCounters, links: ControlLinks) -> None:
        self.nodes, self.plant, self.consumers, self.cfg = nodes, plant, consumers, cfg
        self.robot, self.lockstep = cfg.robot, cfg.mode == "lockstep"
        self.run, self.counters, self.links = run, counters, links
        self._gains_last: dict[str, float] = {}
        self.follower = SafeStopFollower()  # which e-stop / reset the controllers act on
        # work for a node between its ticks that came while a step ran (gain edits, safe stops)
        self._pending: dict[str, deque[Callable[[], Any]]] = {n.name: deque() for n in nodes}
        for n in nodes:
            n.before_step = self._apply_pending

    def declare(self, s: zenoh.Session) -> None:
        r = self.robot
        self.ack_pubs = {n.name: s.declare_publisher(keys.gains_ack(r, n.name)) for n in self.nodes}
        self.subs = [s.declare_subscriber(keys.key(r, keys.RUN), self._on_run)]
        self.queryables = []
        for n in self.nodes:
            self.subs.append(s.declare_subscriber(keys.gains(r, n.name), self._gains_cb(n)))
            self.queryables.append(s.declare_queryable(keys.gains(r, n.name), self._gains_query(n)))
            self.queryables.append(s.declare_queryable(keys.status(r, n.name), self._status_query(n)))

    # --- run control ------------------------------------------------------------------
    def _on_run(self, sample: zenoh.Sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RunControl)
        except MessageError as e:
            self.counters.count_bad(keys.RUN, e)
            return
        if m.command == "stop":
            log.info("run stop received", extra={"fields": {"from": m.src}})
            self.links.stop.set()
        elif m.command == "restart":
            self._restart(m)
        elif m.command in ("estop", "reset"):
            self._safe_stop(m)
        elif self.plant is None:  # the rest acts on the clock master only
            return
        elif m.command in ("pause", "resume"):
            self.links.set_paused(m.command == "pause", m.src)
        else:
            log.warning("run command not supported by this plant", extra={"fields": {"command": m.command}})

    def _safe_stop(self, m: RunControl) -> None:
        """E-stop / reset. The clock master latches or releases its safe stop (and announces
        every change itself: `ServiceHost.announce_safe_stop`, src "plant", t = the latch
        time). Controllers hold their reference and estimates while the robot is held and
        resume from there after the reset (`Node.safe_stop`), applied before their next step;
        once the master announces, they follow its announcements only (services.safe_stop)."""
        if self.plant is not None and m.src != PLANT:  # (its own announcement comes back here)
            self.plant.latch_estop(m.command == "estop", m.src)
        act = self.follower.follow(m.src, m.command, m.t)
        if act is not None:
            self.queue_safe_stop(*act)

    def queue_safe_stop(self, latched: bool, t_latch: float | None) -> None:
        for n in self.nodes:
            if not n.clock_master:
                self._between_ticks(n, lambda n=n: n.safe_stop(latched, t_latch))

    def plant_status(self, session: zenoh.Session, timeout: float = 1.0) -> dict:
        """The clock master's status counters ({} when it does not answer)."""
        try:
            counters = plant_status(session, self.robot, timeout)
        except zenoh.ZError as e:
            log.info("plant status not available", extra={"fields": {"error": str(e)}})
            return {}
        return counters if counters is not None else {}

    def join_running_set(self, session: zenoh.Session) -> None:
        """A node that starts (a supervisor's restart) while the set runs joins it: in
        lockstep it steps first near the plant's tick, not at tick 0; and if the robot is held,
        it holds too, from the latch tick (`queue_safe_stop`)."""
        c = self.plant_status(session)
        tick = int(c.get("tick", 0))
        if tick > 0 and self.lockstep:
            joining = []
            with self.links.lock:
                for sched in self.consumers.values():
                    if isinstance(sched, LockstepScheduler) and sched.node.steps == 0:
                        sched.join(tick)
                        joining.append(sched.node.name)
            if joining:
                log.warning("joining a running set", extra={"fields": {"plant_tick": tick, "nodes": joining}})
        if c.get("estop_latched"):
            k = int(c.get("latched_at", -1))
            log.warning("the robot is held: holding the reference until the reset", extra={"fields": {"latched_at": k}})
            self.queue_safe_stop(True, k * DT if k >= 0 else None)

    def _restart(self, m: RunControl) -> None:
        """Every process ends with RESTART_EXIT and its supervisor (`wmm up`) starts the whole
        set again from the scenario's initial state, with `arg` as the trajectory if given."""
        if m.arg and m.arg not in TRAJECTORIES:
            self.counters.count_bad(keys.RUN, MessageError(f"run_control.arg: unknown trajectory {m.arg!r}; "
                                                       f"valid: {', '.join(TRAJECTORIES)}"))
            return
        log.info("restart requested", extra={"fields": {"from": m.src, "trajectory": m.arg}})
        self.run.restart = m.arg
        self.links.stop.set()

    # --- gains ------------------------------------------------------------------------
    def _gains_cb(self, node: Node):
        def cb(sample: zenoh.Sample) -> None:
            raw = sample.payload.to_bytes()
            try:
                m = decode(raw, GainsUpdate)
            except MessageError as e:
                self.counters.count_bad(f"config/{node.name}/gains", e)
                self._refuse(node, raw, e)
                return
            self.apply_gains(node, m)

        return cb

    def apply_gains(self, node: Node, m: GainsUpdate) -> GainsAck | None:
        """Apply between ticks, rate-limited, logged, acknowledged. If the process is inside
        a step (a whole lockstep chain runs in one call when every node is local), the
        update waits for the node's next tick (`_apply_pending`, in the stepping thread)."""
        return self._between_ticks(node, lambda: self._apply(node, m))

    def _between_ticks(self, node: Node, work: Callable[[], Any]) -> Any:
        """Run `work` now if no step runs (its result), else queue it for just before the
        node's next step (None). Queued work runs first, in arrival order."""
        lock = self.links.lock
        if not lock.acquire(blocking=False):
            self._pending[node.name].append(work)
            return None
        try:
            self._apply_pending(node)
            return work()
        finally:
            lock.release()

    def _apply_pending(self, node: Node) -> None:
        """The node's queued work, in the stepping thread (`Node.before_step`)."""
        q = self._pending.get(node.name)
        while q:
            try:
                work = q.popleft()
            except IndexError:  # another thread took it
                return
            work()

    def _apply(self, node: Node, m: GainsUpdate) -> GainsAck:
        """Between ticks (the caller holds the step lock or is the stepping thread)."""
        now = time.monotonic()
        ok, err, active = True, "", {}
        c = node.controller
        if c is None or not hasattr(c, "set_gains"):
            ok, err = False, f"node {node.name!r} has no gains"
        elif now - self._gains_last.get(node.name, -1e9) < GAINS_MIN_INTERVAL_S:
            ok, err = False, f"rate limited: at most {1 / GAINS_MIN_INTERVAL_S:.0f} updates/s"
        else:
            try:
                active = c.set_gains(dict(m.gains))
                self._gains_last[node.name] = now
            except (ValueError, TypeError) as e:
                ok, err = False, str(e)
        if not active and c is not None and hasattr(c, "get_gains"):
            active = c.get_gains()
        log.info("gains update", extra={"fields": {"node": node.name, "ok": ok, "error": err, "gains": dict(m.gains),
                                                   "from": m.src}})
        ack = GainsAck(tick=0, t=0.0, src=node.name, node=node.name, request_id=m.request_id, ok=ok, error=err,
                       gains=plain_gains(active))
        self.ack_pubs[node.name].put(encode(ack))
        return ack

    def _refuse(self, node: Node, raw: bytes, err: MessageError) -> None:
        """A malformed update that still names its request id gets a refusing ack (the
        sender never waits forever); the active set is unchanged."""
        try:
            d = msgpack.unpackb(raw, raw=False, strict_map_key=False)
        except Exception:  # not msgpack at all: nothing to answer
            return
        rid = d.get("request_id") if isinstance(d, dict) else None
        if not isinstance(rid, str):
            return
        c = node.controller
        active = c.get_gains() if c is not None and hasattr(c, "get_gains") else {}
        ack = GainsAck(tick=0, t=0.0, src=node.name, node=node.name, request_id=rid, ok=False,
                       error=f"malformed gain update: {err}", gains=plain_gains(active))
        self.ack_pubs[node.name].put(encode(ack))

    def _gains_query(self, node: Node):
        def q(query: zenoh.Query) -> None:
            c = node.controller
            g = c.get_gains() if c is not None and hasattr(c, "get_gains") else {}
            ack = GainsAck(tick=0, t=0.0, src=node.name, node=node.name, gains=plain_gains(g))
            query.reply(keys.gains(self.robot, node.name), encode(ack))

        return q

    # --- status -----------------------------------------------------------------------
    def _status_query(self, node: Node):
        def q(query: zenoh.Query) -> None:
            query.reply(keys.status(self.robot, node.name), encode(self.status(node)))

        return q

    def status(self, node: Node) -> NodeStatus:
        mc, links = self.counters, self.links
        tick = links.next_tick(node)
        counters = {
            "steps": int(node.steps),
            "bad_messages": int(sum(mc.bad.values())),
            "received": int(sum(mc.received.values())),
            "sent": int(sum(mc.sent.values())),
            "tick": int(tick),
            # paused once no step is under way: from then on the tick stays put
            "paused": int(self.run.paused and node is self.plant
                          and not getattr(self.consumers[node.name], "stepping", False)),
            "wrong_source": int(mc.wrong_source),
            "peers_lost": int(mc.peers_lost),
            "overflow": int(mc.overflow),
        }
        dropped = getattr(self.consumers[node.name], "dropped", None)
        if dropped is not None:
            counters.update({k: int(v) for k, v in dropped().items()})
        held = getattr(node.controller, "held", None)
        if held is not None:  # a controller holding its reference while the robot is held
            counters["held"] = int(bool(held))
        if node is self.plant:
            counters["estop_latched"] = int(node.estop_latched)  # type: ignore[attr-defined]
            counters["latched_at"] = int(node.latched_at)  # type: ignore[attr-defined]
            counters["resent"] = int(self.run.resent_states)
        return NodeStatus(tick=tick, t=tick * DT, src=node.name, node=node.name, mode=self.cfg.mode,
                          rate_hz=float(links.rate_hz(node)), pid=os.getpid(), host=socket.gethostname(),
                          counters=counters, simulator=bool(getattr(node, "simulator", False)))
