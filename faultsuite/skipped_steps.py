"""How many skipped steps the law tolerates: in process, lockstep, deterministic.

At 1x on a loaded host a controller node misses steps: a state it never got (a drop) or
one it passed over to catch up (`skipped` in `wmm status`). Its consumers then hold its
last outputs, and the law's next step comes several ticks after its previous one. This
tool reproduces only that, without transport or timing. On each tick, with probability
`share`, the arm (or the platform, `--node platform`) does not step and re-sends its last
outputs; everything else runs as `services.inprocess.run_lockstep` runs it. The result is
scored against the run without skips, on the plant's exact state.

    python -m faultsuite.skipped_steps --share 0.2 0.45 --seconds 6 --json
    python -m faultsuite.skipped_steps --node platform --share 0.2 0.45

It prints, per share: the steps taken, the largest true deviation of the joints and of
the platform's pose from the run without skips, and the arm's torque command's quality as
the experiments measure it (`experiments.experiments.torque_quality`: its content above
50 Hz, its change per tick, its share of ticks at the torque limit). docs/decisions.md 47.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from experiments.experiments import RATED_TORQUE, TORQUE_LIMIT, torque_quality
from services import keys
from services.inprocess import run_lockstep
from services.messages import Message
from services.nodes import NODE_NAMES, NodeConfig, make_node

DT = 1e-3
SKIPPABLE = ("arm", "platform")  # the nodes whose steps this tool skips


def relabelled(m: Message, tick: int) -> Message:
    """Message `m` again, labelled `tick` (its time with it)."""
    return type(m).make(tick, tick * DT, m.src, **{f: getattr(m, f) for f in m.ARRAYS})


def run(share: float, seconds: float, seed: int = 0, node: str = "arm") -> dict[str, Any]:
    """One run with a `share` of `node`'s steps skipped (arm or platform). Returns the true
    joint angles (n+1, 7) and platform poses (n+1, 3) per tick, the torque the plant applied
    per tick (n, 7), and the steps `node` took."""
    if not 0.0 <= share < 1.0:
        raise ValueError(f"share must be in [0, 1), got {share}")
    if node not in SKIPPABLE:
        raise ValueError(f"node must be one of {', '.join(SKIPPABLE)}, got {node!r}")
    rng = np.random.default_rng(seed)
    cfg = NodeConfig(duration=seconds)
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    plant, skipper = nodes[0], next(n for n in nodes if n.name == node)
    applied: list[np.ndarray] = []
    last: list[tuple[int, dict[str, Message]]] = []  # (tick, newest output per stream) of the last step
    steps = [0]
    plant_step, node_step = plant.step, skipper.step

    def plant_recording(k: int, inputs: dict) -> list:
        if inputs.get(keys.ARM_TORQUE) is not None:
            applied.append(np.array(inputs[keys.ARM_TORQUE].tau))
        return plant_step(k, inputs)

    def skipping(k: int, inputs: dict) -> list:
        if last and rng.random() < share:  # no step: the last outputs again, each as far ahead of k
            k_last, outs = last[0]
            return [(stream, relabelled(m, k + m.tick - k_last)) for stream, m in outs.items()]
        out = node_step(k, inputs)
        steps[0] += 1
        last[:] = [(k, dict(out))]  # a first step's extra answers (tick 0's boundary): the later one kept
        return out

    plant.step, skipper.step = plant_recording, skipping  # type: ignore[method-assign]
    res = run_lockstep(cfg, nodes=nodes)
    truth = res["truth_states"]
    return {"q": np.array([t.q for t in truth]), "pose": np.array([t.pose for t in truth]),
            "tau": np.array(applied), "steps": steps[0], "ticks": res["ticks"]}


def deviation(r: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """Run `r` against `base` (both from `run`-like functions): the largest true deviation of
    the joints and of the platform's pose, and the applied arm torque's quality."""
    n = min(len(r["q"]), len(base["q"]))
    quality = torque_quality(r["tau"], RATED_TORQUE, TORQUE_LIMIT)
    return {
        "max_true_joint_deviation_rad": np.round(np.abs(r["q"][:n] - base["q"][:n]).max(axis=0), 5).tolist(),
        "max_true_pose_deviation": np.round(np.abs(r["pose"][:n] - base["pose"][:n]).max(axis=0), 5).tolist(),
        **{k: np.round(v, 4).tolist() for k, v in quality.items()},
    }


def compare(shares: list[float], seconds: float, seed: int = 0, node: str = "arm") -> dict[str, Any]:
    """Each share's run against the run without skips (share 0, the same seed)."""
    base = run(0.0, seconds, seed, node)
    out: dict[str, Any] = {"node": node, "seconds": seconds, "seed": seed, "ticks": base["ticks"], "shares": {}}
    for share in shares:
        r = run(share, seconds, seed, node)
        out["shares"][f"{share:g}"] = {"steps": r["steps"], **deviation(r, base)}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m faultsuite.skipped_steps", description=__doc__.splitlines()[0])
    p.add_argument("--share", type=float, nargs="+", default=[0.2, 0.45],
                   help="shares of the arm's steps skipped, each in [0, 1) (default 0.2 0.45)")
    p.add_argument("--seconds", type=float, default=6.0, help="simulated seconds per run (default 6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--node", choices=SKIPPABLE, default="arm", help="the node whose steps are skipped (default arm)")
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    a = p.parse_args(argv)
    bad = [s for s in a.share if not 0.0 <= s < 1.0]
    if bad or not a.seconds > 0:
        print(f"skipped_steps: shares must be in [0, 1) and seconds > 0 (got {bad or a.seconds})", file=sys.stderr)
        return 2
    res = compare(a.share, a.seconds, a.seed, a.node)
    runs = {f"skipped {share}: {r['steps']} {res['node']} steps": r for share, r in res["shares"].items()}
    report(res, a.json, f"{res['ticks']} ticks, seed {res['seed']}, {res['node']} steps skipped; per joint 1-7:",
           runs)
    return 0


def report(res: dict[str, Any], as_json: bool, header: str, runs: dict[str, dict[str, Any]]) -> None:
    """Print `res` as one JSON line, or `header` and each run's `deviation` figures, a line
    each, under its title."""
    if as_json:
        print(json.dumps(res))
        return
    print(header)
    for title, r in runs.items():
        print(title)
        print(f"  true deviation [rad]         {r['max_true_joint_deviation_rad']}")
        print(f"  platform pose (x, y, yaw)    {r['max_true_pose_deviation']}")
        print(f"  above 50 Hz, share of rating {r['tau_hf_share']}")
        print(f"  ticks at the torque limit    {r['saturated_share']}")
        print(f"  change per tick, RMS [N m]   {r['dtau_rms']}")


if __name__ == "__main__":
    sys.exit(main())
