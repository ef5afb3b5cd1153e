"""The plant node: the clock master. This file is the contract a real-robot bridge meets
(docs/services.md, "Replacing the plant"): publish ``plant/state`` for tick 0 at `start`,
then for tick k + 1 after stepping tick k with ``cmd/arm/torque@k`` and
``cmd/wheels/velocity@k``.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

import scenarios
from plant_sim.plant import TRUTH_FIELD_SLICES, Plant, PlantCommand
from plant_sim.scenario import load_scenario
from services import keys
from services.messages import Message, PlantState, PlantTruth
from services.nodes.base import DEFAULT_CONFIG, DT, Node, NodeConfig, Port
from services.safe_stop import RESUME_TICKS
from vdc_core.hold import HoldController, HoldWindow

log = logging.getLogger("wmm.plant")
TRUTH_EVERY = 20  # sim/truth on the wire every 20 ticks (50 Hz at 1x) unless the run is recorded
TRUTH_PERIOD_S = 0.02  # ... and at least every 20 ms of wall time when the loop runs slower than 1x
_PHI, _TAU_T = TRUTH_FIELD_SLICES["phi"], TRUTH_FIELD_SLICES["tau_t"]  # the hold window's fields


def state_msg(s: Any, src: str = "plant") -> PlantState:
    """A sensor state record (vdc_core.signals.RobotState or a bridge's) -> wire message."""
    return PlantState.make(s.tick, s.t, src, **{n: getattr(s, n) for n in PlantState.ARRAYS})


def truth_msg(s: Any, src: str = "plant") -> PlantTruth:
    """The simulated plant's exact state (vdc_core.signals.TrueState) -> wire message."""
    return PlantTruth.make(s.tick, s.t, src, **{n: getattr(s, n) for n in PlantTruth.ARRAYS})


class PlantNode(Node):
    """The MuJoCo plant (plant_sim.plant.Plant), or any object with ``reset() -> state``
    and ``step(PlantCommand) -> state``.

    Args:
        cfg: run configuration.
        plant: an already built plant (tests, bridges); default built from the scenario.
        record: keep every published state message in `self.states`.
    """

    name = "plant"
    clock_master = True
    outputs = (keys.STATE, keys.TRUTH)

    def __init__(self, cfg: NodeConfig = DEFAULT_CONFIG, plant: Any = None, record: bool = False) -> None:
        super().__init__()
        self.ports = (Port(keys.ARM_TORQUE, 0, 0), Port(keys.WHEEL_VELOCITY, 0, 1 if cfg.pipeline else 0))
        self.cfg = cfg
        self.scenario = None
        if plant is None:
            self.scenario = load_scenario(scenarios.resolve(cfg.scenario))
            noise = self.scenario.noise if cfg.noise is None else cfg.noise
            plant = Plant(wheels=self.scenario.wheels, noise=noise, seed=self.scenario.seed,
                          noise_from_scenario=cfg.noise is None)
        self.plant = plant
        # said in status/plant: `wmm bridge check` runs against the MuJoCo plant without asking
        self.simulator = isinstance(plant, Plant)
        # the MuJoCo plant itself (not a subclass): its state vectors go into the messages
        # without the RobotState / TrueState records (Plant.advance)
        self._flat = type(plant) is Plant
        duration = cfg.duration
        if duration is None:
            duration = self.scenario.run.duration if self.scenario is not None else 0.0
        self.n_ticks = int(round(duration / DT)) if duration and duration > 0 else None  # None: forever
        self.record = record
        self.states: list[PlantState] = []
        self.truth_states: list[PlantTruth] = []  # with record: the exact state of every tick
        self._truth_at = -1.0  # wall clock [s] of the last sim/truth put
        self.tick = 0
        self.last_state: PlantState | None = None
        self.estop_latched = False
        self.latched_by = ""  # why the safe stop is latched (run control e-stop, a stale stream)
        self.latched_at = -1  # the tick it latched at
        self.resume_ticks = RESUME_TICKS
        self._hold: HoldController | None = None  # the hold law of the current e-stop
        self._window = HoldWindow()  # the newest motor sides: the hold's set point (vdc_core.hold)
        self._ramp = 0  # ticks since the e-stop was reset (blend from the hold)

    def latch_estop(self, latched: bool, src: str = "") -> None:
        """E-stop: the plant ignores the commands and holds (wheels to zero velocity, arm held
        by vdc_core.hold) until `latch_estop(False)` (reset); then the commands blend in
        over `resume_ticks` ticks (RESUME_TICKS)."""
        if latched == self.estop_latched:
            return
        self.estop_latched = latched
        self.latched_by = src if latched else ""
        if latched:
            self.latched_at = self.tick
        if latched:
            self._hold = self._window.hold()
        self._ramp = 0
        log.warning("e-stop latched" if latched else "e-stop reset", extra={"fields": {"from": src, "tick": self.tick}})

    def _publish(self, s: Any) -> list[tuple[str, Message]]:
        """Publish the state record `s`; None: the MuJoCo plant's current state, from its
        vectors (Plant.advance: the same messages, no records built)."""
        plant = self.plant
        if s is None:
            m = PlantState.from_flat(plant.tick, plant.tick * DT, "plant", plant.state_flat)  # t as Plant's records
            truth, truth_flat = None, plant.truth_flat
            self._window.push(truth_flat[_PHI], truth_flat[_TAU_T])
        else:
            m = state_msg(s)
            truth, truth_flat = getattr(plant, "truth", None), None  # the simulator's exact state (a bridge has none)
        out: list[tuple[str, Message]] = [(keys.STATE, m)]
        # every tick when recording (scoring), else decimated: observers need no 1 kHz truth,
        # and the plant is on the loop's critical path. Below 1x (a paced or a slow lockstep
        # loop) 20 ticks are more than 20 ms: the wall-clock floor keeps the dashboard's
        # 32 Hz scene fed (it drew 12.5 Hz at 0.25x, 24 at 0.5x).
        now = time.monotonic()
        has_truth = truth is not None or truth_flat is not None
        if has_truth and (self.record or m.tick % TRUTH_EVERY == 0 or now - self._truth_at >= TRUTH_PERIOD_S):
            self._truth_at = now
            tm = (PlantTruth.from_flat(m.tick, m.t, "plant", truth_flat) if truth_flat is not None
                  else truth_msg(truth))
            out.append((keys.TRUTH, tm))
            if self.record:
                self.truth_states.append(tm)
        if self.record:
            self.states.append(m)
        self.last_state = m
        self.tick = m.tick
        if s is not None:  # the flat path pushed its vectors above (no TrueState record built)
            h = self._hold_state()
            self._window.push(h.phi, h.tau_t)
        return out

    def start(self) -> list[tuple[str, Message]]:
        self._window.clear()
        s = self.plant.reset(self.scenario) if self.scenario is not None else self.plant.reset()
        return self._publish(s)

    def step(self, k: int, inputs: dict[str, Message | None]) -> list[tuple[str, Message]]:
        tau = inputs[keys.ARM_TORQUE]
        wv = inputs[keys.WHEEL_VELOCITY]
        cmd = PlantCommand(tau_arm=tau.tau if tau is not None else np.zeros(7),  # type: ignore[union-attr]
                           wheel_velocity=wv.omega if wv is not None else np.zeros(4))  # type: ignore[union-attr]
        if self._hold is not None:
            cmd = self._held(cmd)
        if self._flat:
            self.plant.advance(cmd)
            return self._publish(None)
        return self._publish(self.plant.step(cmd))

    def _hold_state(self) -> Any:
        """What the hold law reads: the simulator's exact motor side (a robot's own safe stop
        reads its motor encoders), else the sensor state's estimate (RobotState.phi)."""
        truth = getattr(self.plant, "truth", None)
        return truth if truth is not None else self.last_state

    def _held(self, cmd: PlantCommand) -> PlantCommand:
        """The e-stop hold, or the blend from it back to `cmd` after a reset."""
        s = self._hold_state()
        tau_hold = self._hold.torque(s.phi, s.dphi)  # type: ignore[union-attr]
        if self.estop_latched:
            return PlantCommand(tau_arm=tau_hold, wheel_velocity=np.zeros(4))
        self._ramp += 1
        a = min(1.0, self._ramp / self.resume_ticks)
        if a >= 1.0:
            self._hold = None
        return PlantCommand(tau_arm=tau_hold + a * (np.asarray(cmd.tau_arm) - tau_hold),
                            wheel_velocity=a * np.asarray(cmd.wheel_velocity))

    @property
    def done(self) -> bool:
        return self.n_ticks is not None and self.tick >= self.n_ticks
