"""The figures of docs/results.md's "Measured by the tests" table, computed as each test of
tests/system/test_tracking_mujoco.py computes them (the same runs, windows and frozen
references), printed one line per row:

    .venv/bin/python -m tests.system.results_figures      # about 5 minutes on 2 cores

`wmm report --page` regenerates the page's other tables; these runs are longer than, or
different from, the report's, so this prints them for the page's hand-kept table.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from tests.system.runs import lockstep
from tests.system.test_tracking_mujoco import MOVING, _frozen


def _mm(v) -> str:
    return " / ".join(f"{x * 1e3:.3g}" for x in np.atleast_1d(v))


def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    # test_joint_trajectory_on_the_realistic_robot_is_within_table_iii
    r = lockstep("realistic")
    meas = np.sqrt((r.E_meas[:, MOVING] ** 2).mean(0))
    print(f"eq. (87) RMS joints 2/4/6 [mrad]: measured state {_mm(meas)}, true {_mm(r.rms()[MOVING])}", flush=True)
    # test_unknown_payload_is_learned
    r = lockstep("payload")
    late = np.abs(r.E[3000:]).max(axis=0)
    mass = r.arm.state.theta[r.arm.params.slices["body"]].reshape(-1, 10)[-1, 0]
    print(f"payload: max EE y/z after 3 s [mm] {_mm(late[1:3])}; EE mass estimate {mass:.3f} kg", flush=True)
    # test_adaptation_beats_the_frozen_table_on_a_persistently_exciting_run
    run, ref = lockstep("adaptation"), lockstep(_frozen(tmp, "adaptation"), duration=20.0)
    n = len(run.E)
    q = n // 4
    quarters = [run.rms(0, q)[MOVING], run.rms(q, 2 * q)[MOVING], run.rms(n - q)[MOVING]]
    frozen = ref.rms(len(ref.E) - q)[MOVING]
    print(f"adaptation RMS joints 2/4/6 [mrad], first -> second -> last quarter: "
          f"{' -> '.join(_mm(x) for x in quarters)}; as a vector {_mm(np.linalg.norm(quarters[0]))} -> "
          f"{_mm(np.linalg.norm(quarters[2]))} ({np.linalg.norm(quarters[2]) / np.linalg.norm(quarters[0]):.2f}x); "
          f"frozen {_mm(frozen)} ({', '.join(f'{x:.1f}' for x in frozen / quarters[2])}x the learnt)", flush=True)
    # test_adaptation_beats_the_nominal_model_on_a_long_run
    run, ref = lockstep("realistic", "dual1", 60.0), lockstep(_frozen(tmp), "dual1", 20.0)
    q = len(run.E) // 4
    print(f"dual1 60 s RMS EE x/y/z [mm], first -> last quarter: {_mm(run.rms(0, q)[:3])} -> "
          f"{_mm(run.rms(len(run.E) - q)[:3])}; frozen: first 15 s {_mm(ref.rms(0, q)[:3])}, "
          f"the last quarter's phase {_mm(ref.rms(len(ref.E) - q)[:3])}", flush=True)


if __name__ == "__main__":
    main()
