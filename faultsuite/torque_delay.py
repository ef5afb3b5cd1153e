"""How much latency of the arm's torque command the law tolerates: in process, lockstep,
deterministic.

A robot bridge on a network, or a loaded host, delivers the torque a few ticks after the
law computed it. This tool reproduces only that: the plant applies, on each tick, the arm
torque the law sent `ticks` ticks earlier (on top of the schedule's own one-tick delay),
labelled as the current tick, so no safe stop intervenes. Everything else runs as
`services.inprocess.run_lockstep` runs it. The result is scored against the run without
the extra delay, on the plant's exact state, as `faultsuite.skipped_steps` scores it.

    python -m faultsuite.torque_delay --ticks 1 2 3 5 --seconds 4 --json

It prints, per delay: the largest true deviation of the joints and of the platform's pose,
and the applied torque's quality (its content above 50 Hz, its change per tick, its share
of ticks at the torque limit). docs/reliability.md.

`--latch-at K` latches the plant's safe stop at tick K, as the latency stop would, and
measures the hold (vdc_core.hold): the largest true deviation of each joint before the
latch, and held after it from where the undelayed run was at K (the reference the
controllers hold), in all and from 1 s after the latch on (where the hold left the arm).
"""

from __future__ import annotations

import argparse
import sys
from collections import deque
from typing import Any

import numpy as np

from faultsuite.skipped_steps import deviation, relabelled, report
from services import keys
from services.inprocess import run_lockstep
from services.messages import Message
from services.nodes import NODE_NAMES, NodeConfig, make_node


def run(ticks: int, seconds: float, latch_at: int | None = None) -> dict[str, Any]:
    """One run with the arm torque applied `ticks` ticks late, the safe stop latched at tick
    `latch_at` (None: never). Returns the true joint angles and platform poses per tick, and
    the torques the arm sent and the plant applied, per tick."""
    if ticks < 0:
        raise ValueError(f"ticks must be >= 0, got {ticks}")
    cfg = NodeConfig(duration=seconds)
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    plant = nodes[0]
    plant_step = plant.step
    sent: deque[Message] = deque()  # the torques sent, oldest first: at most ticks + 1
    applied: list[np.ndarray] = []
    sent_taus: list[np.ndarray] = []

    def late(k: int, inputs: dict) -> list:
        if k == latch_at:
            plant.latch_estop(True, "torque_delay --latch-at")
        m = inputs.get(keys.ARM_TORQUE)
        if m is not None:
            sent.append(m)
            sent_taus.append(np.array(m.tau))
            if len(sent) > ticks + 1:
                sent.popleft()
            inputs = {**inputs, keys.ARM_TORQUE: relabelled(sent[0], m.tick)}  # before `ticks` sent: the first
            applied.append(np.array(sent[0].tau))
        return plant_step(k, inputs)

    plant.step = late  # type: ignore[method-assign]
    res = run_lockstep(cfg, nodes=nodes)
    truth = res["truth_states"]
    return {"q": np.array([t.q for t in truth]), "pose": np.array([t.pose for t in truth]),
            "tau": np.array(applied), "sent": np.array(sent_taus), "ticks": res["ticks"]}


def held(r: dict[str, Any], base: dict[str, Any], latch_at: int) -> dict[str, Any]:
    """The hold's figures of run `r`, latched at tick `latch_at`, against `base` (module
    docstring): per joint [rad], rounded as `deviation`'s."""
    q, path = r["q"], base["q"][latch_at]  # q[k]: the state after tick k - 1's step

    def worst(e: np.ndarray) -> list[float]:
        return np.round(np.abs(e).max(axis=0), 5).tolist() if len(e) else []

    return {"latched_at": latch_at,
            "max_true_joint_deviation_before_latch_rad": worst(q[:latch_at + 1] - base["q"][:latch_at + 1]),
            "max_true_joint_deviation_held_rad": worst(q[latch_at:] - path),
            "max_true_joint_deviation_held_after_1s_rad": worst(q[latch_at + 1000:] - path)}


def compare(delays: list[int], seconds: float, latch_at: int | None = None) -> dict[str, Any]:
    """Each delay's run against the run without extra delay (and the stop latched at
    `latch_at` in both: None, never)."""
    base = run(0, seconds)
    out: dict[str, Any] = {"seconds": seconds, "ticks": base["ticks"], "latch_at": latch_at, "delays": {}}
    for d in delays:
        r = run(d, seconds, latch_at)
        out["delays"][str(d)] = deviation(r, base) | (held(r, base, latch_at) if latch_at is not None else {})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m faultsuite.torque_delay", description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, nargs="+", default=[1, 2, 3, 5],
                   help="extra delays of the arm torque [ticks of 1 ms], each >= 1 (default 1 2 3 5)")
    p.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per run (default 4)")
    p.add_argument("--latch-at", type=int, default=None, metavar="TICK",
                   help="latch the safe stop at this tick and measure the hold (default: no stop)")
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    a = p.parse_args(argv)
    bad = [d for d in a.ticks if d < 1]
    if bad or not a.seconds > 0:
        print(f"torque_delay: delays must be >= 1 tick and seconds > 0 (got {bad or a.seconds})", file=sys.stderr)
        return 2
    if a.latch_at is not None and not 0 < a.latch_at < a.seconds * 1000:
        print(f"torque_delay: --latch-at must be a tick within the run (1 .. {a.seconds * 1000:g} - 1), "
              f"got {a.latch_at}", file=sys.stderr)
        return 2
    res = compare(a.ticks, a.seconds, a.latch_at)
    runs = {f"{d} tick{'s' if d != '1' else ''} late:": r for d, r in res["delays"].items()}
    report(res, a.json, f"{res['ticks']} ticks, the arm torque applied late; per joint 1-7:", runs)
    if not a.json and a.latch_at is not None:
        for title, r in runs.items():
            print(f"{title} the stop latched at tick {a.latch_at}; true deviation [rad]:")
            print(f"  before the latch             {r['max_true_joint_deviation_before_latch_rad']}")
            print(f"  held, from the path at latch {r['max_true_joint_deviation_held_rad']}")
            print(f"  held, from 1 s after it      {r['max_true_joint_deviation_held_after_1s_rad']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
