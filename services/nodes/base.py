"""What every node is: ports, outputs, a timed `run` around its `step`, and the run's
configuration (schedule, scenario, duration). Transport-free.

A node declares its input `ports` (stream, lag, first tick) and, at tick k, gets the
message of tick ``k - lag`` of every port (None before the stream's first tick) and
returns ``[(stream, message), ...]``. `services.scheduler` decides *when* a node runs
(lockstep: every input of tick k present; real time: on the trigger port with the latest
other inputs); `services.routing` moves the messages inside a process and
`services.host` across processes.

The lockstep schedules (docs/services.md, "The lockstep schedule"):

    plant      tick k: consumes cmd/arm/torque@k, cmd/wheels/velocity@k  -> plant/state@k+1
    platform   tick k: consumes plant/state@k, vcp/Pp/force@k-1           -> vcp/Pp/velocity@k, cmd/wheels/torque@k
    arm        tick k: consumes plant/state@k, vcp/Pp/velocity@k-1        -> cmd/arm/torque@k(+1), vcp/Pp/force@k
    admittance tick k: consumes cmd/wheels/torque@k                       -> cmd/wheels/velocity@k+1

Boundary values: force@-1 = 0; velocity@-1 = PlatformController.initial_velocity_element
(state@0), published by the platform with its tick-0 answer; wheels/velocity@0 = 0.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from services.messages import Message
from vdc_core.robot_params import CONTROL_DT

DT = CONTROL_DT  # control tick [s]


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


# The lockstep schedules by name:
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


@dataclass(frozen=True)
class NodeConfig:
    """What every node needs to build itself.

    Attributes:
        scenario: scenario file or name (None: the default scenario, `scenarios`).
        pipeline: one-tick pipelining of velocity element and wheel velocity.
        torque_delay: the arm torque answering state k is applied from tick k + 1 (a
            one-sample computation delay, as on a real 1 kHz robot; default). Needs
            ``pipeline``.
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


DEFAULT_CONFIG = NodeConfig()


class Node(ABC):
    """Base: name, ports, outputs; `start` for initial messages; `run` per tick.

    Subclasses implement `step`; `run` wraps it with the step timing and the step count
    and calls the `after_step` hook (the host publishes telemetry there).
    """

    name: ClassVar[str] = ""
    clock_master: ClassVar[bool] = False  # the plant or a bridge: owns the tick
    outputs: ClassVar[tuple[str, ...]] = ()
    # The input whose arrival wakes the node's process in lockstep (the one that usually
    # comes last); the other remote inputs wait in zenoh FIFO channels (services.host).
    wake_on: ClassVar[str | None] = None  # None: the first port
    # The lagged input a first step may go without, as at tick 0 (the platform's force
    # element: its producer answers this node's outputs). With it a whole controller set
    # can join a running lockstep master (services.scheduler.LockstepScheduler.join), and
    # `bootstrap_lead` is how many ticks before the master's next step that first step is.
    bootstrap: ClassVar[str | None] = None
    bootstrap_lead: int = 0
    ports: tuple[Port, ...] = ()
    controller: Any = None  # object with get_gains/set_gains, if any

    def __init__(self) -> None:
        self.telemetry: dict[str, np.ndarray] = {}
        self.step_us = 0.0
        self.steps = 0
        # The tick the node's inputs start from: 0, or where a whole controller set joined a
        # running lockstep master (LockstepScheduler); its earlier inputs are None.
        self.origin = 0
        self.tel_every = 0  # set by the host: build telemetry on ticks k % tel_every == 0 (0: never)
        self.after_step: Callable[[Node, int], None] | None = None
        self.before_step: Callable[[Node], None] | None = None  # e.g. apply queued gain edits

    def telemetry_due(self, k: int) -> bool:
        """Telemetry is built only on the ticks that publish it (decimated, 50 Hz default)."""
        return self.tel_every > 0 and k % self.tel_every == 0

    def start(self) -> list[tuple[str, Message]]:
        """Messages to publish before any tick (only the clock master has some)."""
        return []

    def run(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        """One timed step of tick k (what schedulers call)."""
        if self.before_step is not None:
            self.before_step(self)
        t0 = time.perf_counter()
        out = self.step(k, inputs)
        self.step_us = (time.perf_counter() - t0) * 1e6
        self.steps += 1
        if self.after_step is not None:
            self.after_step(self, k)
        return out

    def warmup(self) -> float:
        """Run one step on a deep copy of the controller (first calls build caches and
        compiled code), leaving this node's state untouched. Returns the time spent [s]."""
        if self.controller is None:
            return 0.0
        import copy

        t0 = time.perf_counter()
        self._warmup_step(copy.deepcopy(self.controller))
        return time.perf_counter() - t0

    def _warmup_step(self, controller: Any) -> None:
        """One representative step of `controller` at rest; by default nothing to warm up."""
        del controller

    def safe_stop(self, latched: bool, t_latch: float | None = None) -> None:
        """The clock master's safe stop latched (at sim time t_latch; None: now) or was reset.
        A controller holds its reference and estimates while the robot is held and resumes
        from there, from rest, after the reset (vdc_core.reference_clock); others ignore it."""
        c = self.controller
        if c is not None and hasattr(c, "hold"):
            c.hold(t_latch) if latched else c.release()

    @abstractmethod
    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        """Consume tick k's inputs (tick k - lag of each port); return [(stream, message)]."""

    @property
    def done(self) -> bool:
        return False
