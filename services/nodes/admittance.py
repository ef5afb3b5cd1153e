"""The admittance wheel interface node (vdc_core.controllers.WheelAdmittance, Section V-A)."""

from __future__ import annotations

from typing import Any

import numpy as np

import scenarios
from services import keys
from services.messages import Message, WheelTorque, WheelVelocity
from services.nodes.base import DEFAULT_CONFIG, DT, Node, NodeConfig, Port
from vdc_core.controllers import WheelAdmittance
from vdc_core.run_config import load_run_config


class AdmittanceNode(Node):
    """Consumes cmd/wheels/torque@k; produces cmd/wheels/velocity@k+1 (pipelined) or @k."""

    name = "admittance"
    outputs = (keys.WHEEL_VELOCITY,)

    def __init__(self, cfg: NodeConfig = DEFAULT_CONFIG, controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.ports = (Port(keys.WHEEL_TORQUE, 0, 0),)
        self.offset = 1 if cfg.pipeline else 0
        if controller is None:
            controller = WheelAdmittance()
            g = load_run_config(scenarios.resolve(cfg.scenario)).gains_for("admittance")
            if g:
                controller.set_gains(g)
        self.controller = controller

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        m: WheelTorque = inputs[keys.WHEEL_TORQUE]  # type: ignore[assignment]
        omega = self.controller.step(m.tau)
        self.telemetry = {"omega": np.asarray(omega, dtype=float), "tau_wheels": m.tau} if self.telemetry_due(k) else {}
        k_out = k + self.offset
        return [(keys.WHEEL_VELOCITY, WheelVelocity.make(k_out, m.t + self.offset * DT, self.name, omega=omega))]
