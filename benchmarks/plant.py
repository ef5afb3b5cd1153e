"""`wmm bench plant --json`: cost of one plant tick (4 substeps + sensing), both wheel models.

Prints one JSON line
{"ideal": {"step_us": {"p50": .., "p99": ..}, "rt_factor": ..}, "rollers": {...}, ...}
step_us is the wall time of one `Plant.step` call (one 1 ms control tick: one
mj_step(nstep=4), one mj_forward for the sensors, noise); rt_factor = 1 ms / p50 tick
time. Runs under the hold controller with the default sensor noise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from plant_sim.plant import Plant
from vdc_core.hold import HoldController

TICKS = {"ideal": 3000, "rollers": 1500}  # measured ticks per wheel model (after warm-up)
WARMUP = 200


def bench_one(wheels: str, ticks: int) -> dict[str, object]:
    """Time `ticks` plant ticks; returns {"step_us": {"p50", "p99"}, "rt_factor"}."""
    plant = Plant(wheels=wheels, noise=True, seed=0)  # type: ignore[arg-type]
    state = plant.reset()
    ctl = HoldController.at(plant.exact_state())
    for _ in range(WARMUP):
        state = plant.step(ctl(state))
    dt = np.empty(ticks)
    for k in range(ticks):
        cmd = ctl(state)
        t0 = time.perf_counter_ns()
        state = plant.step(cmd)
        dt[k] = time.perf_counter_ns() - t0
    us = dt / 1e3
    p50, p99 = float(np.percentile(us, 50)), float(np.percentile(us, 99))
    return {"step_us": {"p50": round(p50, 2), "p99": round(p99, 2)}, "rt_factor": round(1000.0 / p50, 2),
            "ticks": ticks}


def bench_plant(argv: list[str] | None = None) -> int:
    """Entry point of `wmm bench plant`; returns the exit code."""
    p = argparse.ArgumentParser(prog="wmm bench plant", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON line (the default output anyway)")
    p.add_argument("--scale", type=float, default=1.0, help="scale the number of measured ticks")
    args = p.parse_args(argv)
    out: dict[str, object] = {}
    for wheels, n in TICKS.items():
        out[wheels] = bench_one(wheels, max(10, round(n * args.scale)))
    out["rt_factor_definition"] = "1 ms / p50 wall time of one control tick (4 substeps + sensing)"
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(bench_plant())
