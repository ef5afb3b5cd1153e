"""`wmm bench loop`: the closed loop over zenoh, lockstep or real time, one JSON line.

    wmm bench loop --mode lockstep --topology separate --duration 10 --json
    wmm bench loop --mode realtime --topology plant+arm+platform,admittance --duration 30 --json
    wmm bench loop --mode lockstep --topology inprocess --duration 10 --json   # no zenoh, baseline

Lockstep prints {"ticks_per_s", "rt_factor", "hop_latency_us": {"p50", "p99"}, ...}: the
hop latency is publication -> subscriber callback of every control message of the run
(sender and receiver wall clocks on the same host). Real time prints, per command stream
at the plant, {"late_fraction", "missed", "latency_us": {"p50", "p99"}} (latency: state
publication -> command arrival), with the worst stream's values at the top level.
The extra keys ("step_us", "callback_us", "messages_per_tick", ...) say where the time goes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from services import keys
from services.inprocess import run_lockstep
from services.launch import run_set
from services.nodes import SCHEDULES, NodeConfig, parse_topology, schedule_fields


def _pct(v) -> dict:
    a = np.asarray(v, dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None}
    return {"p50": round(float(np.percentile(a, 50)), 1), "p99": round(float(np.percentile(a, 99)), 1)}


def summarize_lockstep(reports: dict, n_groups: int) -> dict:
    plant = next((r for r in reports.values() if "plant" in r), None)
    if plant is None:
        return {"error": "no plant report", "reports": list(reports)}
    tps = plant["plant"]["ticks_per_s"]
    hops: list[float] = []
    per_stream: dict[str, list[float]] = {}
    for r in reports.values():
        for s, v in r["hop_us"].items():
            hops += v
            per_stream.setdefault(s, []).extend(v)
    ticks = max(plant["plant"]["ticks"], 1)
    msgs = sum(sum(r["sent"].values()) for r in reports.values())
    return {
        "ticks_per_s": round(tps, 1),
        "rt_factor": round(tps * 1e-3, 3),
        "hop_latency_us": _pct(hops),
        "ticks": plant["plant"]["ticks"],
        "ticks_per_s_incl_warmup": round(plant["plant"]["ticks_per_s_total"], 1),
        "processes": n_groups,
        "messages_per_tick": round(msgs / ticks, 2),
        "hop_us_per_stream": {s: _pct(v) for s, v in sorted(per_stream.items())},
        "step_us": {n: {"p50": round(v["p50"], 1), "mean": round(v["mean"], 1)}
                    for r in reports.values() for n, v in r["step_us"].items() if v["n"]},
        "callback_us": {g: {"p50": round(r["callback_us"]["p50"], 1)} for g, r in reports.items()
                        if r["callback_us"]["n"]},
        "bad_messages": sum(sum(r["bad_messages"].values()) for r in reports.values()),
    }


def summarize_realtime(reports: dict, n_groups: int) -> dict:
    plant = next((r for r in reports.values() if "realtime" in r), None)
    if plant is None:
        return {"error": "no plant report", "reports": list(reports)}
    streams = {}
    for s, v in plant["realtime"].items():
        streams[s] = {"late_fraction": round(v["late_fraction"], 5), "missed": v["missed"],
                      "latency_us": {"p50": _r(v["latency_us"]["p50"]), "p99": _r(v["latency_us"]["p99"])},
                      "deadline_miss_fraction": round(v["deadline_miss_fraction"], 5), "ticks": v["ticks"],
                      "late": v["late"], "hold_age_ticks": v["hold_age_ticks"], "stale_events": v["stale_events"]}
    worst = max(streams, key=lambda s: streams[s]["deadline_miss_fraction"])
    return {
        "late_fraction": max(v["late_fraction"] for v in streams.values()),
        "missed": sum(v["missed"] for v in streams.values()),
        "latency_us": streams[keys.ARM_TORQUE]["latency_us"],
        "worst_stream": worst,
        "streams": streams,
        "ticks": plant["plant"]["ticks"],
        "processes": n_groups,
        "overruns": plant.get("overruns"),
        "wake_late_us": {k: _r(plant["wake_late_us"].get(k)) for k in ("p50", "p99")},
        "step_us": {n: {"p50": round(v["p50"], 1)}
                    for r in reports.values() for n, v in r["step_us"].items() if v["n"]},
    }


def _r(x):
    return None if x is None else round(float(x), 1)


def bench_inprocess(duration: float, schedule: str) -> dict:
    ticks = int(round(duration / 1e-3))
    r = run_lockstep(NodeConfig(**schedule_fields(schedule)), ticks=ticks, wire=True)
    tps = ticks / r["wall_s"]
    return {"ticks_per_s": round(tps, 1), "rt_factor": round(tps * 1e-3, 3), "hop_latency_us": {"p50": 0, "p99": 0},
            "ticks": ticks, "processes": 1, "topology": "inprocess (no zenoh, wire encode/decode)"}


def bench_loop(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="wmm bench loop")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--topology", default="separate",
                   help="separate | all | inprocess | groups like 'plant+arm+platform,admittance'")
    p.add_argument("--duration", type=float, default=10.0, help="lockstep: sim seconds; realtime: wall seconds")
    p.add_argument("--schedule", choices=tuple(SCHEDULES), default=NodeConfig().schedule,
                   help="lockstep schedule (docs/services.md); default %(default)s")
    p.add_argument("--json", action="store_true", help="print one JSON line (always on)")
    p.add_argument("--nice", type=int, default=0,
                   help="niceness of processes holding neither plant nor arm (off the critical path)")
    args = p.parse_args(argv)
    if args.topology == "inprocess":
        if args.mode != "lockstep":
            print("wmm bench loop: inprocess runs lockstep only", file=sys.stderr)
            return 2
        print(json.dumps(bench_inprocess(args.duration, args.schedule)))
        return 0
    try:
        groups = parse_topology(args.topology)
    except ValueError as e:
        print(f"wmm bench loop: {e}", file=sys.stderr)
        return 2
    extra = ["--schedule", args.schedule]
    res = run_set(groups, args.mode, args.duration, extra, nice=args.nice)
    summ = (summarize_lockstep if args.mode == "lockstep" else summarize_realtime)(res["reports"], len(groups))
    summ["topology"] = args.topology
    summ["mode"] = args.mode
    summ["schedule"] = args.schedule
    if "error" in summ:
        summ["log"] = str(Path(res["dir"]) / "children.log")
    print(json.dumps(summ))
    return 0 if "error" not in summ else 1
