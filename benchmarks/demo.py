"""Single-process closed-loop demo: VDC arm + platform + admittance on the pinocchio plant.

`wmm demo [--trajectory joint|ee|dual1|dual2|hold] [--duration S]` runs the paper's
reference on `vdc_core.testing.reference_plant` (no zenoh, no MuJoCo) and prints the tracking
errors (RMS and max, as the paper's Tables III and IV).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from vdc_core.controllers import ArmController, PlatformController, WheelAdmittance
from vdc_core.task import TRAJECTORIES
from vdc_core.testing.reference_plant import ReferencePlant


def run(trajectory: str = "joint", duration: float = 20.0, progress: bool = True) -> dict:
    """Run the closed loop; returns RMS / max tracking errors and the loop cost."""
    plant = ReferencePlant()
    plant.reset()
    platform, arm, adm = PlatformController(trajectory), ArmController(), WheelAdmittance()
    F_r_Pp = np.zeros(6)  # the force element reaches the platform one tick late
    errors, t0, n = [], time.perf_counter(), int(round(duration / plant.dt))
    for k in range(n):
        pm = plant.platform_measurement()
        out_p = platform.step(pm, F_r_Pp)
        out_a = arm.step(plant.arm_measurement(), out_p.velocity)
        F_r_Pp = out_a.F_r_Pp
        wheel_cmd = adm.step(out_p.tau_wheels)
        plant.step(out_a.tau, wheel_cmd)
        tel = out_p.telemetry
        errors.append(np.concatenate([tel.get("e_q", tel.get("e_ee", np.zeros(3))), tel.get("e_pose", np.zeros(3))]))
        if progress and k % 2000 == 0:
            print(f"  t = {k * plant.dt:5.1f} s  |e| = {np.abs(errors[-1]).max():.2e}", file=sys.stderr)
        if not np.all(np.isfinite(errors[-1])):
            raise RuntimeError(f"closed loop diverged at t = {k * plant.dt:.3f} s")
    E = np.array(errors)
    wall = time.perf_counter() - t0
    labels = ([f"q{i + 1}" for i in range(7)] if "e_q" in tel else ["ee_x", "ee_y", "ee_z"]) + ["x", "y", "yaw"]
    return {"trajectory": trajectory, "duration_s": duration,
            "rms": {k: float(v) for k, v in zip(labels, np.sqrt((E ** 2).mean(0)), strict=True)},
            "max": {k: float(v) for k, v in zip(labels, np.abs(E).max(0), strict=True)},
            "wall_s": wall, "rt_factor": duration / wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="wmm demo", description=__doc__)
    ap.add_argument("--trajectory", default="joint", choices=TRAJECTORIES)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    res = run(a.trajectory, a.duration)
    if a.json:
        print(json.dumps(res))
        return 0
    print(f"VDC closed loop on the pinocchio plant, trajectory {a.trajectory!r}, {a.duration:.1f} s "
          f"({res['rt_factor']:.2f}x real time)")
    print(f"{'signal':>8} {'RMS':>10} {'max':>10}")
    for k in res["rms"]:
        unit = "m" if k in ("x", "y") or k.startswith("ee") else "rad"
        print(f"{k:>8} {res['rms'][k]:10.2e} {res['max'][k]:10.2e} {unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
