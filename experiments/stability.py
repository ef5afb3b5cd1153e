"""`wmm stability [--scenario FILE] [--duration S] [--json]`: run the closed loop (the four
real nodes in lockstep, in this process, MuJoCo plant) and check virtual stability
(vdc_core.stability) at every tick.

Prints per subsystem the min and max checker margin, the violations, the estimates pinned
at a bound, and per cut the VPF cancellation error; with --json the report is one JSON
line, the last on stdout. Progress goes to stderr.

This module is the engine (`run`, `Mutation`, `StabilityRun`); the `wmm stability` front end
is experiments.cli (`stability_main`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from services.commands.common import Progress, progress_due
from vdc_core import controllers as ctl
from vdc_core import stability as vs
from vdc_core.mecanum import N_FREE


@dataclass
class Mutation:
    """A deliberate break of the law, to show the checker fires (tests, the docs/stability.md plot).

    Attributes:
        link_K_sign: index of the body (0-based link) whose K the kernel gets with a flipped sign.
        dV_r_bias: added to every component of the required acceleration at P_p the arm gets.
        contact_free: the contact map also pushes along the free directions (`_contact_free_params`).
    """

    link_K_sign: int | None = None
    dV_r_bias: float = 0.0
    contact_free: float = 0.0


def _contact_free_params(params, a: float):
    """Platform params whose contact map also pushes each wheel along its roller's free
    direction, a [N] per [N] of the wrench's fx (a broken eq. 45: force where chi moves)."""
    cf, cw = params.contact_force.copy(), params.contact_wrench.copy()
    for i in range(4):
        cf[3 * i:3 * i + 3, 0] += a * N_FREE[i]
        cw[6 * i:6 * i + 3, 0] += a * N_FREE[i]
        cw[6 * i + 3:6 * i + 6, 0] += a * np.cross(params.contacts[i], N_FREE[i])
    return replace(params, contact_force=cf, contact_wrench=cw)


@dataclass
class StabilityRun:
    """Hooks the stability terms onto the real controllers of a lockstep run.

    Wraps `arm_step` / `platform_step` as the controllers call them, so the terms see
    exactly the inputs and outputs of the law (estimated motor side included).
    """

    window: int = 50
    mutation: Mutation = field(default_factory=Mutation)
    checker: vs.StabilityChecker | None = None
    arm: vs.ArmStability | None = None
    plat: vs.PlatformStability | None = None
    history: list[dict] = field(default_factory=list)
    record: bool = False
    pinned: dict[str, int] = field(default_factory=dict)
    tau_t: np.ndarray | None = None
    lag: list[float] = field(default_factory=list)
    trace: bool = False
    required: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.checker = vs.StabilityChecker(window=self.window)
        self._tick_a = 0
        self._tick_p = 0
        self._p_Pp_plat = 0.0
        self._mut_params: tuple | None = None
        self._groups: dict[tuple, tuple] = {}

    def _arm_step(self, inner: Callable) -> Callable:
        def step(params, state, meas, vel, data, adapt=True, ticks=1):
            mut = self.mutation
            K_design = params.K.copy()
            if mut.link_K_sign is not None:
                K = params.K.copy()
                K[mut.link_K_sign] *= -1.0
                params = replace(params, K=K)
            if mut.dV_r_bias:
                vel = ctl.VelocityElement(V=vel.V, V_r=vel.V_r, dV_r=vel.dV_r + mut.dV_r_bias, q_r=vel.q_r,
                                          dq_r=vel.dq_r, ddq_r=vel.ddq_r)
            theta_in = state.theta
            new_state, res = inner(params, state, meas, vel, data, adapt, ticks)
            if self.arm is None:
                self.arm = vs.ArmStability(params, K_body=K_design)
            t = self.arm.update(res, meas, vel, theta_in, tau_t=self.tau_t)
            if self.trace:  # the required motion the terms used (finite-difference tests)
                self._keep(V_r=res.V_r, dV_r=res.dV_r, phi_r=res.phi_r, dphi_r=res.dphi_r, ddphi_r=res.ddphi_r,
                           dq_r=vel.dq_r, ddq_r=vel.ddq_r, V_r_Pp=vel.V_r, dV_r_Pp=vel.dV_r)
            self.checker.add(t, params.dt, self._tick_a)
            self._pinned("arm", res.theta, params.lower, params.upper, params.slices)
            if self.record:
                self.history.append({"side": "arm", "tick": self._tick_a, **_flat(t),
                                     **{f"margin/{k}": self.checker.margin.get(k, math.nan) for k in t.residual}})
            self._tick_a += 1
            return new_state, res
        return step

    def _platform_step(self, inner: Callable) -> Callable:
        def step(params, state, inp, adapt=True):
            if self.mutation.contact_free:
                if self._mut_params is None or self._mut_params[0] is not params:
                    self._mut_params = (params, _contact_free_params(params, self.mutation.contact_free))
                params = self._mut_params[1]
            theta_in = state.theta
            new_state, res = inner(params, state, inp, adapt)
            if self.plat is None:
                self.plat = vs.PlatformStability(params)
            F_act = self.arm.F_Pp_act if self.arm is not None else None
            t = self.plat.update(res, inp, theta_in, F_Pp_act=F_act)
            if self.trace:
                self._keep(xi_r=inp.xi_r, dxi_r=inp.dxi_r, omega_r=inp.omega_r, domega_r=inp.domega_r,
                           V_r_plat=res.V_r, dV_r_plat=self.plat.prev["dV_r"])
            self.checker.add(t, params.dt, self._tick_p)
            self.lag.append(t.vpf["Pp"])
            self._pinned("platform", res.theta, params.lower, params.upper, None)
            if self.record:
                self.history.append({"side": "platform", "tick": self._tick_p, **_flat(t),
                                     **{f"margin/{k}": self.checker.margin.get(k, math.nan) for k in t.residual}})
            self._tick_p += 1
            return new_state, res
        return step

    def _keep(self, **arrays) -> None:
        for k, v in arrays.items():
            self.required.setdefault(k, []).append(np.array(v, dtype=float))

    def _pinned(self, side: str, theta, lo, hi, slices) -> None:
        at = (theta <= lo) | (theta >= hi)
        if not at.any():
            return
        key = (side, len(theta), None if slices is None else tuple((s.start, s.stop) for s in slices.values()))
        groups = self._groups.get(key)
        if groups is None:  # the groups' names and bounds, once per layout
            gs = vs.theta_groups(side, len(theta), slices)
            groups = self._groups[key] = (list(gs), np.array([sl.start for sl in gs.values()]),
                                          np.array([sl.stop for sl in gs.values()]))
        names, start, stop = groups
        c = np.concatenate([[0], np.cumsum(at)])
        for k in np.flatnonzero(c[stop] > c[start]):  # a group with an estimate at a bound
            self.pinned[names[k]] = self.pinned.get(names[k], 0) + 1

    @contextmanager
    def hooked(self):
        """Route the controllers' law calls through the stability terms."""
        a, p, s = ctl.arm_step, ctl.platform_step, ctl.ArmController.step
        run = self

        def arm_ctl_step(self_, meas, vel, telemetry=True, ticks=1):
            run.tau_t = getattr(meas, "tau_t", None)
            return s(self_, meas, vel, telemetry, ticks)

        ctl.arm_step, ctl.platform_step = self._arm_step(a), self._platform_step(p)
        ctl.ArmController.step = arm_ctl_step  # type: ignore[method-assign]
        try:
            yield self
        finally:
            ctl.arm_step, ctl.platform_step, ctl.ArmController.step = a, p, s  # type: ignore[method-assign]

    def report(self) -> dict[str, Any]:
        ck = self.checker
        subs = {k: {"violations": int(st["violations"]), "min_margin": float(st["min_margin"]),
                    "max_margin": float(st["max_margin"]), "first_violation_tick": st["first_violation_tick"]}
                for k, st in ck.stats.items()}
        cuts = {k: {"cancel_err": float(c["cancel_err"]), "max_abs_vpf": float(c["max_abs_vpf"])}
                for k, c in ck.cut_stats.items()}
        lag = np.asarray(self.lag)
        return {"subsystems": subs, "cuts": cuts, "flagged": ck.flagged(), "pinned": dict(self.pinned),
                "lagged_cuts": {"Pp": {"max_abs_vpf_platform_side": float(np.abs(lag).max()) if lag.size else 0.0}},
                "ticks": ck.ticks}


def _flat(t: vs.Terms) -> dict[str, float]:
    out = {f"vpf/{k}": v for k, v in t.vpf.items()}
    for name in t.nu:
        out[f"nu/{name}"], out[f"diss/{name}"], out[f"r/{name}"] = t.nu[name], t.diss[name], t.residual[name]
        out[f"excess/{name}"] = t.excess[name]
    return out


def run(scenario: str | None = None, duration: float = 10.0, mutation: Mutation | None = None,
        record: bool = False, window: int = 50, trace: bool = False,
        noise: bool | None = None, progress: bool = False) -> tuple[dict, StabilityRun]:
    """Run the closed loop for `duration` s and return (report, the run with its history;
    with `trace`, `run.required` holds per tick the required velocities and accelerations
    the stability terms used; `noise`: plant sensor noise, None: the scenario's;
    `progress`: a bar on stderr, services.commands.common.Progress, with the checker's margin)."""
    from services.inprocess import run_lockstep
    from services.nodes import NODE_NAMES, NodeConfig, make_node

    sr = StabilityRun(window=window, mutation=mutation or Mutation(), record=record, trace=trace)
    ticks = int(round(duration * 1000))
    cfg = NodeConfig(scenario=scenario, duration=duration, noise=noise)
    with sr.hooked():
        nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
        bar = _bar(sr, nodes[0], duration) if progress else None
        try:
            run_lockstep(cfg, ticks=ticks, nodes=nodes)
        finally:
            if bar is not None:
                bar.update(nodes[0].tick * 1e-3, None, force=True)
                bar.close()
    return sr.report(), sr


def _bar(sr: StabilityRun, plant, duration: float):
    """A progress bar drawn from the plant's ticks (the error column: none; violations so far
    in the label once there are any)."""
    bar = Progress("wmm stability", duration)

    def tick(node, k) -> None:
        if progress_due(bar, node.tick * 1e-3):
            bad = sum(int(st["violations"]) for st in sr.checker.stats.values())
            bar.label = f"wmm stability ({bad} violations)" if bad else "wmm stability"
            bar.update(node.tick * 1e-3, None)
    plant.after_step = tick
    return bar
