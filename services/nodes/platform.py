"""The platform node: chain root and task level (vdc_core.controllers.PlatformController)."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

import scenarios
from services import keys
from services.messages import Message, PlantState, WheelTorque
from services.nodes.base import DEFAULT_CONFIG, Node, NodeConfig, Port
from services.nodes.signals import platform_measurement, rest_state, velocity_msg
from vdc_core.controllers import PlatformController
from vdc_core.run_config import load_run_config

log = logging.getLogger("wmm.platform")


class PlatformNode(Node):
    """Consumes plant/state@k and vcp/Pp/force@k-1; produces vcp/Pp/velocity@k (plus @k-1 at
    its origin, tick 0 or where a whole set joined, when pipelined) and cmd/wheels/torque@k."""

    name = "platform"
    outputs = (keys.VELOCITY, keys.WHEEL_TORQUE)
    bootstrap = keys.FORCE

    def __init__(self, cfg: NodeConfig = DEFAULT_CONFIG, controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.ports = (Port(keys.STATE, 0, 0), Port(keys.FORCE, 1, 0))
        if controller is None:
            run = load_run_config(scenarios.resolve(cfg.scenario))
            controller = PlatformController(
                trajectory=cfg.trajectory or run.trajectory,
                trajectory_params=run.trajectory_params if not cfg.trajectory else None,
                gains_overrides=run.gains_for("platform"),
                q0=np.array(run.initial_q, dtype=float),
                pose0=np.array(run.initial_pose, dtype=float),
            )
        self.controller = controller
        self._zero_force = np.zeros(6)
        # Joining a running master, the first step answers the state before its next step
        # when pipelined: that step's wheel velocity and torque come from the answers to it.
        self.bootstrap_lead = 1 if cfg.pipeline else 0

    def _warmup_step(self, c: Any) -> None:
        meas = platform_measurement(rest_state())
        c.initial_velocity_element(meas)
        c.step(meas, np.zeros(6))

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        s: PlantState = inputs[keys.STATE]  # type: ignore[assignment]
        f = inputs[keys.FORCE]
        meas = platform_measurement(s)
        out: list[tuple[str, Message]] = []
        if k == self.origin and self.cfg.pipeline:  # the arm's input of this tick
            ve0 = self.controller.initial_velocity_element(meas)
            out.append((keys.VELOCITY, velocity_msg(k - 1, s.t, self.name, ve0)))
        res = self.controller.step(meas, f.F_r if f is not None else self._zero_force,  # type: ignore[union-attr]
                                   telemetry=self.telemetry_due(k))
        if self.steps == 0 and getattr(self.controller, "start_refused", None):  # once, at the first step
            log.error(self.controller.start_refused, extra={"fields": {"tick": k}})  # type: ignore[union-attr]
        out.append((keys.VELOCITY, velocity_msg(k, s.t, self.name, res.velocity)))
        out.append((keys.WHEEL_TORQUE, WheelTorque.make(k, s.t, self.name, tau=res.tau_wheels)))
        self.telemetry = res.telemetry
        return out
