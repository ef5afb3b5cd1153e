"""The bit-equality pin: a fixed 2 s realistic run must produce these exact plant states.

Speed work on the loop (issue 25: the plant's sensors and noise, the controllers' Python
paths, the messages) must not change a single bit of what the robot does. This test runs
the four service nodes in lockstep in one process (services.inprocess.run_lockstep): the
default scenario "realistic" (its noise on, its seed 0), its default trajectory (eq. 87),
the default `delayed` schedule, 2 s = 2000 ticks, and hashes the plant's exact state of
every tick (sim/truth, PlantTruth: ticks 0..2000) with sha256. The same run over zenoh in
four processes (`separate`) must give the same hash (slow). PINNED_DUAL1 pins the same run
on dual scenario 1's trajectory, which goes through the task level.

The hash (`truth_hash`): for every truth state in tick order, the float64 bytes
(little-endian) of tick, t, then every array field in PlantTruth.ARRAYS order (pose, twist,
wheel_angle, wheel_rate, q, dq, phi, dphi, tau_t, ee_pose), concatenated.

PINNED holds on this kind of machine: x86-64, the locked numpy / mujoco / numba
(deploy/requirements.lock). Another CPU or library build may round differently; that is
no failure of the code, and such a machine needs its own pin (run with WMM_PRINT_HASH=1).

Only a commit that changes the control law or the plant on purpose, and says so in its
message, may re-pin PINNED. A speed cut that changes it is not bit-equal: find out why
(`first_difference` names the first tick and field) instead of re-pinning.
"""

from __future__ import annotations

import hashlib
import os
import platform

import numpy as np
import pytest

from services.messages import PlantTruth
from tests.system.truth_plant import OUT_ENV, truth_arrays

pytestmark = pytest.mark.lockstep  # no wall-clock bound: make test runs it beside another

PINNED = "67830a9529fac0ce7580afd49e53fb0e34e022204010b2360391171a1f93345a"
DURATION = 2.0  # [s] of simulated time: 2000 ticks, 2001 truth states
FACTORY = "tests.system.truth_plant:make_node"
X86 = platform.machine().lower() in ("x86_64", "amd64")


def truth_hash(a: dict[str, np.ndarray]) -> str:
    """sha256 hex of the truth arrays (see the module doc for the byte order)."""
    cols = [a["tick"].astype("<f8")[:, None], a["t"].astype("<f8")[:, None]]
    cols += [np.asarray(a[n], dtype="<f8").reshape(len(a["tick"]), -1) for n in PlantTruth.ARRAYS]
    return hashlib.sha256(np.ascontiguousarray(np.hstack(cols)).tobytes()).hexdigest()


def first_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> str:
    """Where two truth runs first differ: 'tick k, field f (max |diff| d)', or 'none'."""
    if a["tick"].tolist() != b["tick"].tolist():
        return f"ticks differ: {a['tick'][:3]}..{a['tick'][-1]} vs {b['tick'][:3]}..{b['tick'][-1]}"
    for i in range(len(a["tick"])):
        for n in ("t", *PlantTruth.ARRAYS):
            if np.asarray(a[n][i]).tobytes() != np.asarray(b[n][i]).tobytes():
                d = float(np.max(np.abs(np.asarray(a[n][i]) - np.asarray(b[n][i]))))
                return f"tick {int(a['tick'][i])}, field {n} (max |diff| {d:.3g})"
    return "none"


def inprocess_truth(duration: float = DURATION, trajectory: str | None = None) -> dict[str, np.ndarray]:
    from services.inprocess import run_lockstep
    from services.nodes import NodeConfig

    r = run_lockstep(NodeConfig(scenario="realistic", duration=duration, trajectory=trajectory))
    assert len(r["truth_states"]) == int(round(duration * 1e3)) + 1
    return truth_arrays(r["truth_states"])


def _check_pin(h: str, pinned: str = PINNED, what: str = "realistic") -> None:
    if os.environ.get("WMM_PRINT_HASH"):
        print(f"\ntruth hash ({what}): {h}")
    if not X86:
        pytest.skip(f"the pins are for x86-64; this machine ({platform.machine()}) gives {h}")
    assert h == pinned, (f"the 2 s {what} run's truth hash changed: {h} (pinned {pinned}). Only a commit "
                         "that changes the control law or the plant on purpose may re-pin (module doc).")


@pytest.mark.cpu
def test_inprocess_truth_hash_is_pinned():
    """In process: the hash equals PINNED (about 3 s of run time once numba's cache is warm)."""
    _check_pin(truth_hash(inprocess_truth()))


# The task modes: the same run on dual scenario 1's trajectory (Section V-D), whose task
# level (vdc_core/task.py: TaskLevel, the task-priority resolution) the joint run does not
# enter. Same rule as PINNED.
PINNED_DUAL1 = "bdbd4e0d591d251da1f5e6cc8148cdc2e6458a9667fcd101d8d55bc23a79bbf0"


@pytest.mark.cpu
def test_inprocess_dual1_truth_hash_is_pinned():
    _check_pin(truth_hash(inprocess_truth(trajectory="dual1")), PINNED_DUAL1, "realistic dual1")


# The plant alone, every shipped scenario (ideal and roller wheels, payloads, noise), 300
# ticks of a hold law plus seeded random torques and wheel rates: sha256 of every tick's
# exact state and sensor reading (TrueState then RobotState fields, float64). Covers the
# plant paths the closed-loop run does not (rollers, payload); the same re-pin rule.
PLANT_PINNED = {
    "adaptation": "2ee3fd726c616d304cbdd5797a6b752c8d2c68cc579a4dac6f517a27d38710fc",
    # realistic's plant, its force from t = 1 s: the 300 ticks end before it (test_sea covers the wrench)
    "ee_force": "2ee3fd726c616d304cbdd5797a6b752c8d2c68cc579a4dac6f517a27d38710fc",
    "nominal": "1b260068b3fc50690bf053ff5903f99ba9403595c4a3a169e5f79d168f2cb974",
    "payload": "b010735526c819c55ea1e60840f45ec9484446157c4bd0dbbf0e8ad6741e6dff",
    "realistic": "2ee3fd726c616d304cbdd5797a6b752c8d2c68cc579a4dac6f517a27d38710fc",
    "roller_friction": "8934919f179045c470e6ff191a35d35a9e2bc0e7843bd77e92f1f026956dcfe4",
    "rollers": "7bffb75098aebc1076c21334aa037cb4d2ace298e92d62cc1acb45a1d6ad3a6b",
    "soft_springs": "a19c38dae620ceb0df4ce06595233d5267deefe61bb79e5f35c3fbe3a65aacc8",
    "tuning": "f540cc73449f99bc07cd361ec75cf2bc89e6fd9ce50f80b0d50d33af26b8deab",
}


def plant_rollout_hash(name: str, ticks: int = 300) -> str:
    import scenarios
    from plant_sim.plant import Plant, PlantCommand
    from plant_sim.scenario import load_scenario
    from vdc_core.hold import HoldController
    from vdc_core.signals import ROBOT_STATE_ARRAYS, TRUE_STATE_ARRAYS

    sc = load_scenario(scenarios.resolve(name))
    p = Plant(wheels=sc.wheels, noise=sc.noise, seed=sc.seed)
    s = p.reset(sc)
    hold = HoldController.at(p.exact_state())
    rng = np.random.default_rng(11)
    h = hashlib.sha256()
    for _ in range(ticks):
        for f in TRUE_STATE_ARRAYS:
            h.update(np.asarray(getattr(p.truth, f), "<f8").tobytes())
        for f in ROBOT_STATE_ARRAYS:
            h.update(np.asarray(getattr(s, f), "<f8").tobytes())
        cmd = hold(p.truth)
        s = p.step(PlantCommand(tau_arm=cmd.tau_arm + rng.uniform(-3, 3, 7), wheel_velocity=rng.uniform(-4, 4, 4)))
    return h.hexdigest()


@pytest.mark.cpu
def test_plant_rollouts_are_pinned():
    import scenarios

    assert sorted(PLANT_PINNED) == scenarios.names(), "a scenario was added or removed: pin it (module doc)"
    got = {name: plant_rollout_hash(name) for name in scenarios.names()}
    if os.environ.get("WMM_PRINT_HASH"):
        print(f"\nplant rollout hashes: {got}")
    if not X86:
        pytest.skip(f"PLANT_PINNED is for x86-64; this machine ({platform.machine()}) gives {got}")
    assert got == PLANT_PINNED, {k: v for k, v in got.items() if v != PLANT_PINNED[k]}


def test_truth_hash_reads_every_field_of_every_tick():
    """The hash changes with one bit of any field of any state, and with the tick order."""
    rng = np.random.default_rng(0)
    n = 5
    a = {"tick": np.arange(n), "t": np.arange(n) * 1e-3}
    a |= {f: rng.standard_normal((n, *shape)) for f, shape in PlantTruth.ARRAYS.items()}
    h = truth_hash(a)
    for f in ("tick", "t", *PlantTruth.ARRAYS):
        b = {k: v.copy() for k, v in a.items()}
        if f == "tick":
            b[f] = b[f][::-1].copy()
        else:
            flat = b[f].reshape(-1).view(np.uint64)
            flat[-1] ^= np.uint64(1)  # the last bit of the last value of the last tick
        assert truth_hash(b) != h, f
        assert first_difference(a, b) != "none", f
    assert first_difference(a, a) == "none"


@pytest.mark.slow
def test_separate_processes_truth_hash_equals_inprocess(tmp_path, monkeypatch):
    """Four processes (`separate`), lockstep over zenoh: the same exact states, so the same hash."""
    from services.launch import run_set
    from services.nodes import parse_topology
    from tests.services.conftest import unique_robot

    out = tmp_path / "truth.npz"
    monkeypatch.setenv(OUT_ENV, str(out))
    res = run_set(parse_topology("separate"), "lockstep", DURATION,
                  ["--scenario", "realistic", "--node-factory", FACTORY], timeout=240,
                  robot=unique_robot(), log_dir=str(tmp_path))
    assert all(c == 0 for c in res["codes"]), (res["codes"], (tmp_path / "children.log").read_text()[-3000:])
    assert out.exists(), (tmp_path / "children.log").read_text()[-3000:]
    got = dict(np.load(out))
    ref = inprocess_truth()
    assert truth_hash(got) == truth_hash(ref), first_difference(ref, got)
    _check_pin(truth_hash(got))
