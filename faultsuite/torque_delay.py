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


def run(ticks: int, seconds: float) -> dict[str, Any]:
    """One run with the arm torque applied `ticks` ticks late. Returns the true joint angles
    and platform poses per tick, and the torques the arm sent and the plant applied, per tick."""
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


def compare(delays: list[int], seconds: float) -> dict[str, Any]:
    """Each delay's run against the run without extra delay."""
    base = run(0, seconds)
    out: dict[str, Any] = {"seconds": seconds, "ticks": base["ticks"], "delays": {}}
    for d in delays:
        out["delays"][str(d)] = deviation(run(d, seconds), base)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m faultsuite.torque_delay", description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, nargs="+", default=[1, 2, 3, 5],
                   help="extra delays of the arm torque [ticks of 1 ms], each >= 1 (default 1 2 3 5)")
    p.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per run (default 4)")
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    a = p.parse_args(argv)
    bad = [d for d in a.ticks if d < 1]
    if bad or not a.seconds > 0:
        print(f"torque_delay: delays must be >= 1 tick and seconds > 0 (got {bad or a.seconds})", file=sys.stderr)
        return 2
    res = compare(a.ticks, a.seconds)
    runs = {f"{d} tick{'s' if d != '1' else ''} late:": r for d, r in res["delays"].items()}
    report(res, a.json, f"{res['ticks']} ticks, the arm torque applied late; per joint 1-7:", runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
