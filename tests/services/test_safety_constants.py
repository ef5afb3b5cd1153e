"""One owner per safety constant: the stop's stale limit, latency limit and resume blend
(services.safe_stop), the wheel-rate limit and the arm's torque limits (vdc_core.robot_params).
Every user reads them from there; no module defines its own copy."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np

import faultsuite.fault_rig
import services.safe_stop as owner
from services import keys
from services.clock import RealtimePlantClock
from services.host import HostConfig
from services.nodes import plant as plant_node
from vdc_core import robot_params

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("services", "plant_sim", "vdc_core", "dashboard", "benchmarks", "experiments", "faultsuite", "bridgecheck",
            "record_replay")
OWNED = {"RESUME_TICKS": "services/safe_stop.py", "STALE_TICKS": "services/safe_stop.py",
         "LATENCY_TICKS": "services/safe_stop.py", "LATENCY_WINDOW_TICKS": "services/safe_stop.py",
         "LATENCY_LATE_TICKS": "services/safe_stop.py",
         "WHEEL_RATE_LIMIT": "vdc_core/robot_params.py"}
# a default here must name the owner's constant
OWNED_PARAMETERS = ("stale_ticks", "resume_ticks", "latency_window_ticks", "latency_late_ticks")


def _numeric(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool)


def test_no_module_but_the_owner_defines_a_safety_constant():
    copies = []
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).as_posix()
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                targets = node.targets if isinstance(node, ast.Assign) else (
                    [node.target] if isinstance(node, ast.AnnAssign) and node.value is not None else [])
                for t in targets:
                    if isinstance(t, ast.Name) and t.id in OWNED and OWNED[t.id] != rel:
                        copies.append(f"{rel}:{node.lineno} defines {t.id}")
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    args = node.args.args + node.args.kwonlyargs
                    defaults = [None] * (len(node.args.args) - len(node.args.defaults)) + node.args.defaults \
                        + node.args.kw_defaults
                    for a, d in zip(args, defaults, strict=True):
                        if a.arg in OWNED_PARAMETERS and d is not None and _numeric(d):
                            copies.append(f"{rel}:{node.lineno} {node.name}({a.arg}={d.value})")
                if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) \
                        and node.target.id in OWNED_PARAMETERS and node.value is not None and _numeric(node.value):
                    copies.append(f"{rel}:{node.lineno} field {node.target.id} = {node.value.value}")
    assert not copies, "safety constants defined outside their owner:\n" + "\n".join(copies)


def test_every_user_holds_the_owners_value():
    sig = inspect.signature(RealtimePlantClock.__init__).parameters
    assert sig["stale_ticks"].default == owner.STALE_TICKS
    assert sig["resume_ticks"].default == owner.RESUME_TICKS
    assert sig["latency_window_ticks"].default == owner.LATENCY_WINDOW_TICKS
    assert sig["latency_late_ticks"].default == owner.LATENCY_LATE_TICKS
    node = type("N", (), {"ports": ()})()
    assert RealtimePlantClock(node, {keys.ARM_TORQUE: 0}).latency_ticks == {keys.ARM_TORQUE: owner.LATENCY_TICKS}
    assert HostConfig().stale_ticks == owner.STALE_TICKS
    assert plant_node.RESUME_TICKS is owner.RESUME_TICKS  # the lockstep plant node's blend
    assert faultsuite.fault_rig.WHEEL_RATE_LIMIT == robot_params.WHEEL_RATE_LIMIT
    np.testing.assert_array_equal(faultsuite.fault_rig.TAU_LIMIT, [j.tau_limit for j in robot_params.ARM_JOINTS])


def test_the_simulator_clips_to_the_owners_limits():
    from plant_sim import plant as sim  # the test may read the simulator; the services may not
    from plant_sim.mjcf import build_model

    assert sim.WHEEL_RATE_LIMIT == robot_params.WHEEL_RATE_LIMIT
    m, _ = build_model()
    arm = [i for i in range(m.nu) if m.actuator(i).name.startswith("tau_")]
    assert len(arm) == 7
    lim = np.array([m.actuator_ctrlrange[i] for i in arm])
    np.testing.assert_array_equal(lim[:, 0], [-j.tau_limit for j in robot_params.ARM_JOINTS])
    lim = lim[:, 1]
    np.testing.assert_array_equal(lim, [j.tau_limit for j in robot_params.ARM_JOINTS])


def test_a_real_time_clock_blends_over_the_owners_resume_ticks():
    from services.nodes import NodeConfig, make_node

    node = make_node("plant", NodeConfig(duration=0))
    node.resume_ticks = 1  # anything else: the clock must set the owner's blend
    RealtimePlantClock(node, answers={})
    assert node.resume_ticks == owner.RESUME_TICKS
