"""Single-process closed-loop demo: VDC arm + platform + admittance.

`wmm demo [--scenario realistic] [--trajectory joint|ee|dual1|dual2|hold] [--duration S]`
runs the four service nodes in lockstep on the MuJoCo plant of a scenario (default: the
realistic robot) and prints the tracking errors (RMS and max, as the paper's Tables III
and IV) of the plant's exact state (sim/truth), with the errors of the measured state
beside them (joint references). `--plant reference` runs the pinocchio reference plant
instead (`vdc_core.testing.reference_plant`, exact measurements: its errors are true).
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


def run_mujoco(scenario: str | None = None, trajectory: str | None = None, duration: float | None = None) -> dict:
    """The service nodes in lockstep on MuJoCo; RMS / max of the true (and measured) errors."""
    from plant_sim.scoring import tracking_errors
    from services.inprocess import run_lockstep
    from services.nodes import NodeConfig

    t0 = time.perf_counter()
    r = run_lockstep(NodeConfig(scenario=scenario, trajectory=trajectory, duration=duration),
                     partial_on_interrupt=True)
    wall = time.perf_counter() - t0
    ref = r["nodes"][1].controller.reference
    if not r["truth_states"]:
        raise KeyboardInterrupt  # interrupted before the first state: nothing to report
    E = tracking_errors(ref, r["truth_states"])
    joint = ref.desired(0.0).mode == "joint"
    labels = ([f"q{i + 1}" for i in range(7)] if joint else ["ee_x", "ee_y", "ee_z"]) + ["x", "y", "yaw"]
    out = {"scenario": scenario or "realistic", "trajectory": ref.name, "duration_s": len(E) * 1e-3,
           "rms": {k: float(v) for k, v in zip(labels, np.sqrt((E ** 2).mean(0)), strict=True)},
           "max": {k: float(v) for k, v in zip(labels, np.abs(E).max(0), strict=True)},
           "wall_s": wall, "rt_factor": len(E) * 1e-3 / wall, "interrupted": r["interrupted"]}
    if joint:  # what the sensors say, for comparison (named as such)
        Em = tracking_errors(ref, r["states"], measured=True)
        out["measured_rms"] = {k: float(v) for k, v in zip(labels, np.sqrt((Em ** 2).mean(0)), strict=True)}
    return out


def run(trajectory: str = "joint", duration: float = 20.0, progress: bool = True) -> dict:
    """The pinocchio reference plant (exact measurements): RMS / max errors and the loop cost."""
    plant = ReferencePlant()
    plant.reset()
    platform, arm, adm = PlatformController(trajectory), ArmController(), WheelAdmittance()
    F_r_Pp = np.zeros(6)  # the force element reaches the platform one tick late
    errors, t0, n = [], time.perf_counter(), int(round(duration / plant.dt))
    interrupted, tel = False, {}
    try:
        for k in range(n):
            pm = plant.platform_measurement()
            out_p = platform.step(pm, F_r_Pp)
            out_a = arm.step(plant.arm_measurement(), out_p.velocity)
            F_r_Pp = out_a.F_r_Pp
            wheel_cmd = adm.step(out_p.tau_wheels)
            plant.step(out_a.tau, wheel_cmd)
            tel = out_p.telemetry
            errors.append(np.concatenate([tel.get("e_q", tel.get("e_ee", np.zeros(3))),
                                          tel.get("e_pose", np.zeros(3))]))
            if progress and k % 2000 == 0:
                print(f"  t = {k * plant.dt:5.1f} s  |e| = {np.abs(errors[-1]).max():.2e}", file=sys.stderr)
            if not np.all(np.isfinite(errors[-1])):
                raise RuntimeError(f"closed loop diverged at t = {k * plant.dt:.3f} s")
    except KeyboardInterrupt:  # Ctrl-C: report what ran
        if not errors:
            raise
        interrupted = True
    E = np.array(errors)
    wall = time.perf_counter() - t0
    labels = ([f"q{i + 1}" for i in range(7)] if "e_q" in tel else ["ee_x", "ee_y", "ee_z"]) + ["x", "y", "yaw"]
    ran = len(E) * plant.dt
    return {"trajectory": trajectory, "duration_s": ran,
            "rms": {k: float(v) for k, v in zip(labels, np.sqrt((E ** 2).mean(0)), strict=True)},
            "max": {k: float(v) for k, v in zip(labels, np.abs(E).max(0), strict=True)},
            "wall_s": wall, "rt_factor": ran / wall, "interrupted": interrupted}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="wmm demo", description=__doc__)
    ap.add_argument("--plant", default="mujoco", choices=("mujoco", "reference"))
    ap.add_argument("--scenario", default=None, help="scenario file or shipped name (default: realistic)")
    ap.add_argument("--trajectory", default=None, choices=TRAJECTORIES, help="default: the scenario's")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    if a.plant == "reference":
        res = run(a.trajectory or "joint", a.duration or 20.0)
        where = "the pinocchio reference plant"
    else:
        res = run_mujoco(a.scenario, a.trajectory, a.duration)
        where = f"MuJoCo, scenario {res['scenario']!r}, errors of the plant's exact state"
    rc = 130 if res["interrupted"] else 0  # Ctrl-C: the partial result, then the usual 130
    if res["interrupted"]:
        print(f"wmm demo: interrupted: the result of the first {res['duration_s']:.3f} s", file=sys.stderr)
    if a.json:
        print(json.dumps(res))
        return rc
    print(f"VDC closed loop on {where}, trajectory {res['trajectory']!r}, {res['duration_s']:.1f} s "
          f"({res['rt_factor']:.2f}x real time)")
    meas = res.get("measured_rms")
    print(f"{'signal':>8} {'RMS':>10} {'max':>10}" + (f" {'RMS measured':>13}" if meas else ""))
    for k in res["rms"]:
        unit = "m" if k in ("x", "y") or k.startswith("ee") else "rad"
        extra = f" {meas[k]:13.2e}" if meas else ""
        print(f"{k:>8} {res['rms'][k]:10.2e} {res['max'][k]:10.2e}{extra} {unit}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
