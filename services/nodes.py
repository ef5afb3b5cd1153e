"""The four nodes: plain objects with a `step`, free of any transport.

A node declares its input `ports` (stream, lag, first tick) and, at tick k, gets the
message of tick ``k - lag`` of every port (None before the stream's first tick) and
returns ``[(stream, message), ...]``. `services.scheduler` decides *when* to call `step`
(lockstep: every input of tick k present; real time: on the trigger port with the
latest other inputs); `services.inprocess` and `services.runtime` move the messages.

The `pipelined` lockstep schedule (DESIGN 5; docs/services.md):

    plant      tick k: consumes cmd/arm/torque@k, cmd/wheels/velocity@k  -> plant/state@k+1
    platform   tick k: consumes plant/state@k, vcp/Pp/force@k-1           -> vcp/Pp/velocity@k, cmd/wheels/torque@k
    arm        tick k: consumes plant/state@k, vcp/Pp/velocity@k-1        -> cmd/arm/torque@k, vcp/Pp/force@k
    admittance tick k: consumes cmd/wheels/torque@k                       -> cmd/wheels/velocity@k+1

so the plant waits on one path only (state@k -> arm -> torque@k); the platform and the
admittance answer in the shadow of that path. Boundary values: force@-1 = 0; velocity@-1
= PlatformController.initial_velocity_element(state@0) (published by the platform with
its tick-0 answer); wheels/velocity@0 = 0 (the platform starts at rest). The named
schedules (SCHEDULES below): ``serial`` (pipeline=False: the arm uses velocity@k and the
plant wheels/velocity@k, path plant -> platform -> arm -> plant), ``pipelined`` (the
above) and ``delayed`` (torque_delay=True, the default: the arm's answer to state k is
labelled and applied at tick k + 1).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from services import keys
from services.messages import (
    ArmTorque,
    ForceElementMsg,
    Message,
    PlantState,
    VelocityElementMsg,
    WheelTorque,
    WheelVelocity,
)

NODE_NAMES = ("plant", "platform", "arm", "admittance")
DT = 1e-3  # control tick [s] (vdc_core.robot_params.CONTROL_DT)


@dataclass(frozen=True)
class Port:
    """One input of a node.

    Attributes:
        stream: key suffix under the robot prefix, e.g. ``plant/state``.
        lag: at tick k the node consumes the message of tick k - lag.
        first: first tick the stream carries; earlier ticks are None (node default).
    """

    stream: str
    lag: int = 0
    first: int = 0


@dataclass(frozen=True)
class NodeConfig:
    """What every node needs to build itself.

    Attributes:
        scenario: scenario file (None: plant_sim/scenarios/default.toml).
        pipeline: one-tick pipelining of velocity element and wheel velocity (default).
        torque_delay: the arm torque answering state k is applied from tick k + 1 (a
            one-sample computation delay, as on a real 1 kHz robot; default); takes the
            arm off the plant's critical path. Needs ``pipeline``.
        duration: run length [s] for the plant (None: the scenario's; <= 0: forever).
        noise: plant sensor noise (None: the scenario's).
        trajectory: override the scenario's trajectory name.
    """

    scenario: str | None = None
    pipeline: bool = True
    torque_delay: bool = True
    duration: float | None = None
    noise: bool | None = None
    trajectory: str | None = None


    @property
    def schedule(self) -> str:
        return "delayed" if self.torque_delay else ("pipelined" if self.pipeline else "serial")


# The lockstep schedules by name (docs/services.md, "The lockstep schedule"):
#   serial     every command answers state k before the plant steps k (four hops per tick);
#   pipelined  velocity element and wheel velocity one tick late (two hops: plant -> arm -> plant);
#   delayed    also the arm torque one tick late: nothing answers state k on the plant's
#              critical path (the one-sample computation delay of a real 1 kHz robot; default).
SCHEDULES: dict[str, dict[str, bool]] = {
    "serial": {"pipeline": False, "torque_delay": False},
    "pipelined": {"pipeline": True, "torque_delay": False},
    "delayed": {"pipeline": True, "torque_delay": True},
}


def schedule_fields(name: str) -> dict[str, bool]:
    """NodeConfig fields of a named schedule (an unknown name lists the valid ones)."""
    if name not in SCHEDULES:
        raise ValueError(f"unknown schedule {name!r}; valid: {', '.join(SCHEDULES)}")
    return dict(SCHEDULES[name])


DEFAULT_CONFIG = NodeConfig()


def load_scenario(cfg: NodeConfig):
    """The run's scenario (plant_sim.scenario), or None when plant_sim is unavailable."""
    from plant_sim.scenario import DEFAULT_SCENARIO
    from plant_sim.scenario import load_scenario as _load

    path = Path(cfg.scenario) if cfg.scenario else DEFAULT_SCENARIO
    return _load(path)


def _gains_for(scenario, node: str) -> dict | None:
    g = dict(getattr(scenario, "gains", {}) or {})
    sub = g.get(node)
    return dict(sub) if isinstance(sub, dict) else None


class Node(ABC):
    """Base: name, ports, outputs; `start` for initial messages; `step` per tick."""

    name: str = ""
    ports: tuple[Port, ...] = ()
    outputs: tuple[str, ...] = ()
    controller: Any = None  # object with get_gains/set_gains, if any

    def __init__(self) -> None:
        self.telemetry: dict[str, np.ndarray] = {}
        self.step_us = 0.0
        self.tel_every = 0  # set by the host: build telemetry on ticks k % tel_every == 0 (0: never)

    def telemetry_due(self, k: int) -> bool:
        """Telemetry is built only on the ticks that publish it (decimated, 50 Hz default)."""
        return self.tel_every > 0 and k % self.tel_every == 0

    def start(self) -> list[tuple[str, Message]]:
        """Messages to publish before any tick (only the clock master has some)."""
        return []

    def warmup(self) -> float:
        """Run one step on a deep copy of the controller (first calls build caches/JIT code),
        leaving this node's state untouched. Returns the time spent [s] (0 if skipped)."""
        if self.controller is None:
            return 0.0
        import copy

        t0 = time.perf_counter()
        try:
            self._warmup_step(copy.deepcopy(self.controller))
        except Exception:  # best effort only
            return 0.0
        return time.perf_counter() - t0

    def _warmup_step(self, controller: Any) -> None:
        """One representative step of `controller` at rest; by default nothing to warm up."""
        del controller

    @abstractmethod
    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        """Consume tick k's inputs (tick k - lag of each port); return [(stream, message)]."""

    @property
    def done(self) -> bool:
        return False


# ---------------------------------------------------------------------------- measurements


def arm_measurement(s: PlantState):
    from vdc_core.signals import ArmMeasurement

    return ArmMeasurement(q=s.q, dq=s.dq, phi=s.phi, dphi=s.dphi)


def platform_measurement(s: PlantState):
    from vdc_core.signals import PlatformMeasurement

    return PlatformMeasurement(
        t=s.t, pose=s.pose, twist=s.twist, wheel_angle=s.wheel_angle, wheel_rate=s.wheel_rate, q=s.q, dq=s.dq
    )


def velocity_msg(k: int, t: float, src: str, ve) -> VelocityElementMsg:
    return VelocityElementMsg.make(k, t, src, V=ve.V, V_r=ve.V_r, dV_r=ve.dV_r, q_r=ve.q_r, dq_r=ve.dq_r,
                                   ddq_r=ve.ddq_r)


def velocity_element(m: VelocityElementMsg):
    from vdc_core.signals import VelocityElement

    return VelocityElement(V=m.V, V_r=m.V_r, dV_r=m.dV_r, q_r=m.q_r, dq_r=m.dq_r, ddq_r=m.ddq_r)


def state_msg(s, src: str = "plant") -> PlantState:
    """plant_sim.plant.PlantState -> wire message."""
    return PlantState.make(
        s.tick,
        s.t,
        src,
        **{n: getattr(s, n) for n in PlantState.ARRAYS},
    )


def _rest_state() -> PlantState:
    """A plausible state at rest at the paper's q0 (warm-up input only)."""
    try:
        from vdc_core.robot_params import Q_PAPER0

        q = np.array(Q_PAPER0, dtype=float)
    except ImportError:
        q = np.zeros(7)
    z3, z4, z7 = np.zeros(3), np.zeros(4), np.zeros(7)
    return PlantState.make(0, 0.0, "warmup", pose=z3, twist=z3, wheel_angle=z4, wheel_rate=z4, q=q, dq=z7, phi=q,
                           dphi=z7, tau_t=z7, ft_pp=np.zeros(6), ee_pose=np.array([0, 0, 0, 1.0, 0, 0, 0]))


# ---------------------------------------------------------------------------- nodes


class PlantNode(Node):
    """The clock master: MuJoCo plant (plant_sim.plant.Plant) or any object with
    ``reset() -> state`` and ``step(PlantCommand) -> state``.

    Args:
        cfg: run configuration.
        plant: an already built plant (tests); default built from the scenario.
        record: keep every published state message in `self.states`.
    """

    name = "plant"
    outputs = (keys.STATE,)

    def __init__(self, cfg: NodeConfig = NodeConfig(), plant: Any = None, record: bool = False) -> None:
        super().__init__()
        self.ports = (Port(keys.ARM_TORQUE, 0, 0), Port(keys.WHEEL_VELOCITY, 0, 1 if cfg.pipeline else 0))
        self.cfg = cfg
        self.scenario = None
        if plant is None:
            from plant_sim.plant import Plant

            self.scenario = load_scenario(cfg)
            noise = self.scenario.noise if cfg.noise is None else cfg.noise
            plant = Plant(wheels=self.scenario.wheels, noise=noise, seed=self.scenario.seed,
                          noise_from_scenario=cfg.noise is None)
        self.plant = plant
        duration = cfg.duration
        if duration is None:
            duration = float(getattr(self.scenario, "duration", 0.0) or 0.0)
        self.n_ticks = int(round(duration / DT)) if duration and duration > 0 else None  # None: forever
        self.record = record
        self.states: list[PlantState] = []
        self.tick = 0
        self.last_state: PlantState | None = None
        self._cmd_cls = None

    def _command(self, tau: np.ndarray, omega: np.ndarray):
        if self._cmd_cls is None:
            try:
                from plant_sim.plant import PlantCommand

                self._cmd_cls = PlantCommand
            except ImportError:  # test doubles without plant_sim
                from types import SimpleNamespace

                def _cmd(tau_arm, wheel_velocity):
                    return SimpleNamespace(tau_arm=tau_arm, wheel_velocity=wheel_velocity)

                self._cmd_cls = _cmd
        return self._cmd_cls(tau_arm=tau, wheel_velocity=omega)

    def _publish(self, s) -> list[tuple[str, Message]]:
        m = state_msg(s)
        if self.record:
            self.states.append(m)
        self.last_state = m
        self.tick = m.tick
        return [(keys.STATE, m)]

    def start(self) -> list[tuple[str, Message]]:
        s = self.plant.reset(self.scenario) if self.scenario is not None else self.plant.reset()
        return self._publish(s)

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        t0 = time.perf_counter()
        tau = inputs[keys.ARM_TORQUE]
        wv = inputs[keys.WHEEL_VELOCITY]
        cmd = self._command(tau.tau if tau is not None else np.zeros(7), wv.omega if wv is not None else np.zeros(4))
        s = self.plant.step(cmd)
        out = self._publish(s)
        self.step_us = (time.perf_counter() - t0) * 1e6
        return out

    @property
    def done(self) -> bool:
        return self.n_ticks is not None and self.tick >= self.n_ticks


class PlatformNode(Node):
    """Chain root and task level: vdc_core.controllers.PlatformController."""

    name = "platform"
    outputs = (keys.VELOCITY, keys.WHEEL_TORQUE)

    def __init__(self, cfg: NodeConfig = NodeConfig(), controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.ports = (Port(keys.STATE, 0, 0), Port(keys.FORCE, 1, 0))
        if controller is None:
            from vdc_core.controllers import PlatformController

            sc = load_scenario(cfg)
            controller = PlatformController(
                trajectory=cfg.trajectory or sc.trajectory.name,
                trajectory_params=dict(sc.trajectory.params) if not cfg.trajectory else None,
                gains_overrides=_gains_for(sc, "platform"),
                q0=np.array(sc.initial_q, dtype=float) if sc.initial_q is not None else None,
                pose0=np.array(sc.initial_pose, dtype=float),
            )
        self.controller = controller
        self._zero_force = np.zeros(6)

    def _warmup_step(self, c: Any) -> None:
        meas = platform_measurement(_rest_state())
        c.initial_velocity_element(meas)
        c.step(meas, np.zeros(6))

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        t0 = time.perf_counter()
        s: PlantState = inputs[keys.STATE]  # type: ignore[assignment]
        f = inputs[keys.FORCE]
        meas = platform_measurement(s)
        out: list[tuple[str, Message]] = []
        if k == 0 and self.cfg.pipeline:
            ve0 = self.controller.initial_velocity_element(meas)
            out.append((keys.VELOCITY, velocity_msg(-1, s.t, self.name, ve0)))
        res = self.controller.step(meas, f.F_r if f is not None else self._zero_force,
                                   telemetry=self.telemetry_due(k))
        out.append((keys.VELOCITY, velocity_msg(k, s.t, self.name, res.velocity)))
        out.append((keys.WHEEL_TORQUE, WheelTorque.make(k, s.t, self.name, tau=res.tau_wheels)))
        self.telemetry = res.telemetry
        self.step_us = (time.perf_counter() - t0) * 1e6
        return out


class ArmNode(Node):
    """Arm VDC: vdc_core.controllers.ArmController."""

    name = "arm"
    outputs = (keys.ARM_TORQUE, keys.FORCE)

    def __init__(self, cfg: NodeConfig = NodeConfig(), controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        if cfg.torque_delay and not cfg.pipeline:
            raise ValueError("torque_delay needs the pipelined schedule (pipeline=True)")
        vel = Port(keys.VELOCITY, 1, -1) if cfg.pipeline else Port(keys.VELOCITY, 0, 0)
        self.delay = 1 if cfg.torque_delay else 0  # torque of state k is labelled with the tick it drives
        self.ports = (Port(keys.STATE, 0, 0), vel)
        if controller is None:
            from vdc_core.controllers import ArmController

            sc = load_scenario(cfg)
            controller = ArmController(gains_overrides=_gains_for(sc, "arm"))
        self.controller = controller

    def _warmup_step(self, c: Any) -> None:
        s = _rest_state()
        z = np.zeros(6)
        ve = velocity_element(VelocityElementMsg.make(-1, 0.0, "", V=z, V_r=z, dV_r=z, q_r=s.q,
                                                      dq_r=np.zeros(7), ddq_r=np.zeros(7)))
        c.step(arm_measurement(s), ve)

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        t0 = time.perf_counter()
        s: PlantState = inputs[keys.STATE]  # type: ignore[assignment]
        v: VelocityElementMsg = inputs[keys.VELOCITY]  # type: ignore[assignment]
        res = self.controller.step(arm_measurement(s), velocity_element(v), telemetry=self.telemetry_due(k))
        out = []
        if self.delay and k == 0:  # boundary: tick 0 is also driven by the answer to state 0
            out.append((keys.ARM_TORQUE, ArmTorque.make(0, s.t, self.name, tau=res.tau)))
        out += [
            (keys.ARM_TORQUE, ArmTorque.make(k + self.delay, s.t + self.delay * DT, self.name, tau=res.tau)),
            (keys.FORCE, ForceElementMsg.make(k, s.t, self.name, F_r=res.F_r_Pp)),
        ]
        self.telemetry = res.telemetry
        self.step_us = (time.perf_counter() - t0) * 1e6
        return out


class AdmittanceNode(Node):
    """Admittance wheel interface: vdc_core.controllers.WheelAdmittance."""

    name = "admittance"
    outputs = (keys.WHEEL_VELOCITY,)

    def __init__(self, cfg: NodeConfig = NodeConfig(), controller: Any = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.ports = (Port(keys.WHEEL_TORQUE, 0, 0),)
        self.offset = 1 if cfg.pipeline else 0
        if controller is None:
            from vdc_core.controllers import WheelAdmittance

            controller = WheelAdmittance()
            try:
                g = _gains_for(load_scenario(cfg), "admittance")
                if g:
                    controller.set_gains(g)
            except ImportError:
                pass
        self.controller = controller

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        t0 = time.perf_counter()
        m: WheelTorque = inputs[keys.WHEEL_TORQUE]  # type: ignore[assignment]
        omega = self.controller.step(m.tau)
        self.telemetry = {"omega": np.asarray(omega, dtype=float), "tau_wheels": m.tau} if self.telemetry_due(k) else {}
        k_out = k + self.offset
        out = [(keys.WHEEL_VELOCITY, WheelVelocity.make(k_out, m.t + self.offset * DT, self.name, omega=omega))]
        self.step_us = (time.perf_counter() - t0) * 1e6
        return out


NODE_CLASSES: dict[str, type[Node]] = {
    "plant": PlantNode,
    "platform": PlatformNode,
    "arm": ArmNode,
    "admittance": AdmittanceNode,
}


def make_node(name: str, cfg: NodeConfig = NodeConfig(), **kwargs: Any) -> Node:
    """Build a node by name (an unknown name lists the valid ones)."""
    if name not in NODE_CLASSES:
        raise ValueError(f"unknown node {name!r}; valid: {', '.join(NODE_CLASSES)}")
    return NODE_CLASSES[name](cfg, **kwargs)


def parse_group(text: str) -> list[str]:
    """'plant+arm' or 'plant,arm' -> ['plant', 'arm'] (validated)."""
    names = [n.strip() for n in text.replace("+", ",").split(",") if n.strip()]
    if names == ["all"]:
        return list(NODE_NAMES)
    for n in names:
        if n not in NODE_CLASSES:
            raise ValueError(f"unknown node {n!r}; valid: {', '.join(NODE_CLASSES)} (or 'all')")
    return names


def parse_topology(text: str) -> list[list[str]]:
    """Process groups: 'separate' | 'all' | 'plant+arm+platform,admittance' (',' separates
    processes, '+' joins nodes in one process). Every node must appear exactly once."""
    if text == "separate":
        groups = [[n] for n in NODE_NAMES]
    elif text == "all":
        groups = [list(NODE_NAMES)]
    else:
        groups = [parse_group(g) for g in text.split(",") if g.strip()]
    seen = [n for g in groups for n in g]
    if sorted(seen) != sorted(NODE_NAMES):
        raise ValueError(f"topology {text!r} must place each of {', '.join(NODE_NAMES)} exactly once; got {seen}")
    return groups
