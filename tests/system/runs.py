"""Closed-loop runs for the system tests: the four service nodes in lockstep in one process
(services.inprocess.run_lockstep, the default `delayed` schedule, bit-identical to the
zenoh run), scored on the plant's exact state (sim/truth, plant_sim.scoring)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from plant_sim.scoring import rms, tracking_errors


@dataclass
class Run:
    """A finished run: true errors E (ticks, columns of plant_sim.scoring), the errors the
    sensors report E_meas (joint references), the nodes, and sampled arm estimates."""

    E: np.ndarray
    E_meas: np.ndarray | None
    nodes: list
    theta: np.ndarray  # (samples, n_theta), arm estimates every `every` ticks
    saturated: float = 0.0  # fraction of the arm's ticks with a torque at its limit
    states: list = field(repr=False, default_factory=list)
    truth: list = field(repr=False, default_factory=list)

    @property
    def arm(self):
        return self.nodes[2].controller

    @property
    def platform(self):
        return self.nodes[1].controller

    def rms(self, a: int = 0, b: int | None = None) -> np.ndarray:
        return rms(self.E[a:b])


def lockstep(scenario: str, trajectory: str | None = None, duration: float | None = None, every: int = 100,
             **cfg_kw) -> Run:
    """Run `scenario` (a shipped name or a file) in lockstep; sample the arm estimates."""
    from services.inprocess import run_lockstep
    from services.nodes import NODE_NAMES, NodeConfig, make_node
    from vdc_core.robot_params import ROBOT

    cfg = NodeConfig(scenario=scenario, trajectory=trajectory, duration=duration, **cfg_kw)
    lim = np.array([j.tau_limit for j in ROBOT.arm_joints]) - 1e-9
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    arm = nodes[2].controller
    samples: list[np.ndarray] = []
    calls, at_limit = [0], [0]
    step = arm.step

    def sampled(meas, vel, telemetry=True, ticks=1):
        if calls[0] % every == 0:
            samples.append(arm.state.theta.copy())
        calls[0] += 1
        out = step(meas, vel, telemetry, ticks)
        at_limit[0] += bool(np.any(np.abs(out.tau) >= lim))
        return out

    arm.step = sampled
    r = run_lockstep(cfg, nodes=nodes)
    ref = nodes[1].controller.reference
    E = tracking_errors(ref, r["truth_states"])
    E_meas = tracking_errors(ref, r["states"], measured=True) if ref.desired(0.0).mode == "joint" else None
    return Run(E=E, E_meas=E_meas, nodes=nodes, theta=np.array(samples), saturated=at_limit[0] / max(1, calls[0]),
               states=r["states"], truth=r["truth_states"])


@functools.cache
def shared(scenario: str, trajectory: str | None = None, duration: float | None = None, every: int = 100) -> Run:
    """`lockstep` once per argument set and process, for the tests that read the same run.

    A run is the same tick for tick whatever its duration (the reference and the noise
    depend on t only), so a test of the first T seconds reads them off a longer run. Tests
    sharing a run carry one xdist group, so that one worker runs them all and the run once.
    """
    return lockstep(scenario, trajectory, duration, every)
