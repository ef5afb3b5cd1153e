"""The arm node: the VDC arm (vdc_core.controllers.ArmController)."""

from __future__ import annotations

from typing import Any

import numpy as np

import scenarios
from services import keys
from services.messages import ArmTorque, ForceElementMsg, Message, PlantState, VelocityElementMsg
from services.nodes.base import DEFAULT_CONFIG, DT, Node, NodeConfig, Port
from services.nodes.signals import arm_measurement, rest_state, velocity_element
from services.safe_stop import STALE_TICKS
from vdc_core.controllers import ArmController
from vdc_core.run_config import load_run_config


class ArmNode(Node):
    """Consumes plant/state@k and vcp/Pp/velocity@k-1 (pipelined) or @k (serial); produces
    cmd/arm/torque@k+1 (delayed) or @k, and vcp/Pp/force@k."""

    name = "arm"
    outputs = (keys.ARM_TORQUE, keys.FORCE)

    def __init__(self, cfg: NodeConfig = DEFAULT_CONFIG, controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        if cfg.torque_delay and not cfg.pipeline:
            raise ValueError("torque_delay needs the pipelined schedule (pipeline=True)")
        vel = Port(keys.VELOCITY, 1, -1) if cfg.pipeline else Port(keys.VELOCITY, 0, 0)
        self.delay = 1 if cfg.torque_delay else 0  # torque of state k is labelled with the tick it drives
        self.ports = (Port(keys.STATE, 0, 0), vel)
        if controller is None:
            run = load_run_config(scenarios.resolve(cfg.scenario))
            controller = ArmController(gains_overrides=run.gains_for("arm"))
        self.controller = controller
        self._stepped: int | None = None  # the tick of the last state stepped

    def _warmup_step(self, c: Any) -> None:
        s = rest_state()
        z = np.zeros(6)
        ve = velocity_element(VelocityElementMsg.make(-1, 0.0, "", V=z, V_r=z, dV_r=z, q_r=s.theta,
                                                      dq_r=np.zeros(7), ddq_r=np.zeros(7)))
        c.step(arm_measurement(s), ve)

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        s: PlantState = inputs[keys.STATE]  # type: ignore[assignment]
        v: VelocityElementMsg = inputs[keys.VELOCITY]  # type: ignore[assignment]
        # Ticks since the last state stepped: more than 1 in real time when a state was lost or
        # passed over. Past the stale limit the plant has stopped the robot: no gap.
        gap = 1 if self._stepped is None or not 1 < k - self._stepped <= STALE_TICKS else k - self._stepped
        self._stepped = k
        res = self.controller.step(arm_measurement(s), velocity_element(v), telemetry=self.telemetry_due(k),
                                   ticks=gap)
        out: list[tuple[str, Message]] = []
        if self.delay and k == 0:  # boundary: tick 0 is also driven by the answer to state 0
            out.append((keys.ARM_TORQUE, ArmTorque.make(0, s.t, self.name, tau=res.tau)))
        out += [
            (keys.ARM_TORQUE, ArmTorque.make(k + self.delay, s.t + self.delay * DT, self.name, tau=res.tau)),
            (keys.FORCE, ForceElementMsg.make(k, s.t, self.name, F_r=res.F_r_Pp)),
        ]
        self.telemetry = res.telemetry
        return out
