"""Scenario files: THE one way to describe a run (TOML or JSON, see docs/plant.md).

A scenario holds the run the controllers are asked to do (`run`: trajectory, duration,
initial configuration, gains; parsed by `vdc_core.run_config`, which a controller host
uses alone) and the true robot the plant simulates: physics (payload, mismatch, the joint
springs' model, floor friction), the external EE force profile and the sensor noise.

    scenario = load_scenario(scenarios.resolve("default"))

Errors are `ScenarioError` (a ValueError) naming the file, the key and, for an
unknown key, the valid ones; for a bad value, the bound it broke.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from plant_sim.noise import NoiseConfig
from plant_sim.physics import FLOOR_FRICTION, N_ARM, SPRING_MODELS, Mismatch, Payload, Physics
from scenarios import DEFAULT_SCENARIO, SCENARIO_DIR  # noqa: F401  (re-exported for callers)
from vdc_core.run_config import PLANT_SECTIONS, RUN_SECTIONS, ConfigError, RunConfig, parse_run_config, read_table

FORCE_SHAPES = ("step", "ramp", "sine")
WHEEL_MODELS = ("ideal", "rollers")

# Bounds on scenario values [D]: wide enough for any sensible experiment, tight enough
# to catch unit mistakes. Payload: the Gen3 is rated 4 kg mid-range, 2 kg at full
# reach (Kinova Gen3 specifications); 10 kg leaves room for overload studies.
MAX_PAYLOAD = 10.0  # [kg]
MAX_PAYLOAD_COM = 0.5  # [m]
MAX_EE_FORCE = 500.0  # [N]
MAX_EE_TORQUE = 50.0  # [N m]
SCALE_BOUNDS = (0.05, 20.0)  # mismatch scale factors (friction may also be 0)
FLOOR_BOUNDS = (0.01, 5.0)  # Coulomb friction coefficient
ROLLER_VISCOUS_BOUNDS = (0.0, 200.0)  # [N s/m] roller bearing resistance per contact
ROLLER_COULOMB_BOUNDS = (0.0, 100.0)  # [N]
MAX_COM_OFFSET = 0.1  # [m], per axis: a link is at most ~0.2 m long (docs/robot.md §1.1)
WHEEL_RADIUS_BOUNDS = (0.9, 1.1)  # scale; a worn or compressed roller changes R_w by a few %


class ScenarioError(ConfigError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class ForceSegment:
    """One segment of the external EE force profile (world axes, applied at the EE origin).

    Attributes:
        t_start, t_end: active interval [s].
        force: [N], torque: [N m], world axes, shape (3,).
        shape: "step" (constant), "ramp" (0 at t_start to full at t_end), "sine"
            (full * sin(2 pi (t - t_start) / period)).
        period: sine period [s].
    """

    t_start: float
    t_end: float
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shape: str = "step"
    period: float = 1.0

    def wrench(self, t: float) -> np.ndarray:
        """[f; m] at time t [s], shape (6,) (zeros outside [t_start, t_end))."""
        if not self.t_start <= t < self.t_end:
            return np.zeros(6)
        full = np.array([*self.force, *self.torque], dtype=float)
        if self.shape == "step":
            return full
        if self.shape == "ramp":
            return full * (t - self.t_start) / (self.t_end - self.t_start)
        return full * math.sin(2 * math.pi * (t - self.t_start) / self.period)


def ee_wrench(segments: tuple[ForceSegment, ...], t: float) -> np.ndarray:
    """Sum of the profile's segments at time t: [f; m] in world axes, shape (6,)."""
    out = np.zeros(6)
    for seg in segments:
        out += seg.wrench(t)
    return out


@dataclass(frozen=True)
class Scenario:
    """A run and the true robot: what the controllers are asked to do, and the plant.

    Attributes:
        run: the controller side (trajectory, duration, initial state, gains).
        seed: seed of the sensor noise (and of any random choice of a run).
        wheels: "ideal" or "rollers".
        physics: payload, plant-vs-nominal mismatch, floor friction.
        ee_force: external EE force profile.
        noise: sensor noise configuration.
        source: the file it was loaded from (None if built in code).
    """

    run: RunConfig = field(default_factory=RunConfig)
    seed: int = 0
    wheels: str = "ideal"
    physics: Physics = field(default_factory=Physics)
    ee_force: tuple[ForceSegment, ...] = ()
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    source: str | None = None


# --- parsing helpers ------------------------------------------------------------------

# Keys that were renamed: the old name gets the new one in its error.
RENAMED_KEYS = {
    "noise.q_std": ("noise.theta_std", "the joint position sensed is the motor side (docs/robot.md §5)"),
    "noise.q_quantum": ("noise.theta_quantum", "the joint position sensed is the motor side (docs/robot.md §5)"),
}


class _Ctx:
    def __init__(self, path: str) -> None:
        self.path = path

    def err(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: {key}: {msg}")

    def table(self, raw: Any, key: str, valid: tuple[str, ...]) -> dict[str, Any]:
        if not isinstance(raw, Mapping):
            raise self.err(key or "<top level>", f"expected a table, got {type(raw).__name__}")
        unknown = sorted(set(raw) - set(valid))
        if unknown:
            where = f"{key}." if key else ""
            if f"{where}{unknown[0]}" in RENAMED_KEYS:
                new, why = RENAMED_KEYS[f"{where}{unknown[0]}"]
                raise self.err(f"{where}{unknown[0]}", f"renamed {new}: {why}")
            raise self.err(f"{where}{unknown[0]}", f"unknown key; valid keys here: {', '.join(valid)}")
        return dict(raw)

    def num(self, raw: Any, key: str, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise self.err(key, f"expected a number, got {raw!r}")
        x = float(raw)
        if not math.isfinite(x):
            raise self.err(key, f"must be finite, got {x}")
        if x < lo or (lo_open and x == lo):
            raise self.err(key, f"{x} is below the lower bound {lo}{' (exclusive)' if lo_open else ''}")
        if x > hi:
            raise self.err(key, f"{x} is above the upper bound {hi}")
        return x

    def vec(self, raw: Any, key: str, n: int, lo: float = -math.inf, hi: float = math.inf,
            scalar_ok: bool = False) -> tuple[float, ...]:
        if scalar_ok and isinstance(raw, int | float) and not isinstance(raw, bool):
            return (self.num(raw, key, lo, hi),) * n
        if not isinstance(raw, list | tuple) or len(raw) != n:
            what = f"a number or a list of {n} numbers" if scalar_ok else f"a list of {n} numbers"
            raise self.err(key, f"expected {what}, got {raw!r}")
        return tuple(self.num(v, f"{key}[{i}]", lo, hi) for i, v in enumerate(raw))

    def choice(self, raw: Any, key: str, valid: tuple[str, ...]) -> str:
        if raw not in valid:
            raise self.err(key, f"{raw!r} is not one of {', '.join(valid)}")
        return str(raw)


_TOP = RUN_SECTIONS + PLANT_SECTIONS


def _com_offsets(c: _Ctx, raw: Any) -> tuple[tuple[float, float, float], ...]:
    """mismatch.link_com_offset: one [dx, dy, dz] for every link, or a list of 7 of them [m]."""
    key = "mismatch.link_com_offset"
    if isinstance(raw, list | tuple) and len(raw) == 3 and all(not isinstance(v, list | tuple) for v in raw):
        return (c.vec(raw, key, 3, -MAX_COM_OFFSET, MAX_COM_OFFSET),) * N_ARM  # type: ignore[return-value]
    if not isinstance(raw, list | tuple) or len(raw) != N_ARM:
        raise c.err(key, f"expected [dx, dy, dz] or a list of {N_ARM} of them, got {raw!r}")
    return tuple(c.vec(v, f"{key}[{i}]", 3, -MAX_COM_OFFSET, MAX_COM_OFFSET)  # type: ignore[misc]
                 for i, v in enumerate(raw))


def _parse(raw: Any, path: str) -> Scenario:
    c = _Ctx(path)
    top = c.table(raw, "", _TOP)
    try:
        run = parse_run_config(top, path)
    except ConfigError as e:
        raise ScenarioError(str(e)) from None
    seed_raw = top.get("seed", 0)
    if isinstance(seed_raw, bool) or not isinstance(seed_raw, int) or seed_raw < 0:
        raise c.err("seed", f"expected a non-negative integer, got {seed_raw!r}")
    wheels = c.choice(top.get("wheels", "ideal"), "wheels", WHEEL_MODELS)

    pl = c.table(top.get("payload", {}), "payload", ("mass", "com", "inertia"))
    payload = Payload(
        mass=c.num(pl.get("mass", 0.0), "payload.mass", 0.0, MAX_PAYLOAD),
        com=c.vec(pl.get("com", [0.0, 0.0, 0.0]), "payload.com", 3, -MAX_PAYLOAD_COM, MAX_PAYLOAD_COM),
        inertia=c.vec(pl["inertia"], "payload.inertia", 3, 0.0, 10.0) if "inertia" in pl else None,
    )

    mm_keys = tuple(f.name for f in fields(Mismatch))
    mm = c.table(top.get("mismatch", {}), "mismatch", mm_keys)
    lo, hi = SCALE_BOUNDS
    kw: dict[str, Any] = {}
    for k in mm_keys:
        if k in mm:
            klo = 0.0 if "friction" in k else lo
            if k == "platform_mass":
                kw[k] = c.num(mm[k], f"mismatch.{k}", lo, hi)
            elif k == "link_com_offset":
                kw[k] = _com_offsets(c, mm[k])
            elif k == "wheel_radius":
                kw[k] = c.vec(mm[k], f"mismatch.{k}", 4, *WHEEL_RADIUS_BOUNDS, scalar_ok=True)
            else:
                kw[k] = c.vec(mm[k], f"mismatch.{k}", N_ARM, klo, hi, scalar_ok=True)
    mismatch = Mismatch(**kw)

    # [springs] model: "linear" (the default, tau_t = k_f (phi - q)) or "harmonic_drive" (the
    # catalogues' three slopes K1 / K2 / K3, plant_sim/physics.py; mismatch.k_f scales the
    # whole curve).
    sp = c.table(top.get("springs", {}), "springs", ("model",))
    springs = c.choice(sp.get("model", "linear"), "springs.model", SPRING_MODELS)

    # [floor] roller_viscous [N s/m] / roller_coulomb [N]: the rollers' bearing resistance
    # along each contact's free direction (plant_sim/physics.py: Physics).
    fl = c.table(top.get("floor", {}), "floor", ("friction", "roller_viscous", "roller_coulomb"))
    floor = c.num(fl.get("friction", FLOOR_FRICTION), "floor.friction", *FLOOR_BOUNDS)
    roller_v = c.num(fl.get("roller_viscous", 0.0), "floor.roller_viscous", *ROLLER_VISCOUS_BOUNDS)
    roller_c = c.num(fl.get("roller_coulomb", 0.0), "floor.roller_coulomb", *ROLLER_COULOMB_BOUNDS)

    segs_raw = top.get("ee_force", [])
    if not isinstance(segs_raw, list):
        raise c.err("ee_force", "expected an array of tables ([[ee_force]])")
    segs = []
    for i, s in enumerate(segs_raw):
        key = f"ee_force[{i}]"
        st = c.table(s, key, ("t_start", "t_end", "force", "torque", "shape", "period"))
        if "t_start" not in st or "t_end" not in st:
            raise c.err(key, "needs t_start and t_end")
        t0 = c.num(st["t_start"], f"{key}.t_start", 0.0)
        t1 = c.num(st["t_end"], f"{key}.t_end", t0, lo_open=True)
        segs.append(ForceSegment(
            t_start=t0, t_end=t1,
            force=c.vec(st.get("force", [0, 0, 0]), f"{key}.force", 3, -MAX_EE_FORCE, MAX_EE_FORCE),
            torque=c.vec(st.get("torque", [0, 0, 0]), f"{key}.torque", 3, -MAX_EE_TORQUE, MAX_EE_TORQUE),
            shape=c.choice(st.get("shape", "step"), f"{key}.shape", FORCE_SHAPES),
            period=c.num(st.get("period", 1.0), f"{key}.period", 0.0, lo_open=True),
        ))

    noise_keys = tuple(f.name for f in fields(NoiseConfig))
    nz = c.table(top.get("noise", {}), "noise", noise_keys)
    nkw: dict[str, Any] = {}
    for k, v in nz.items():
        if k == "enabled":
            if not isinstance(v, bool):
                raise c.err("noise.enabled", f"expected true or false, got {v!r}")
            nkw[k] = v
        elif k == "pose_std":
            nkw[k] = c.vec(v, f"noise.{k}", 3, 0.0)
        else:
            nkw[k] = c.num(v, f"noise.{k}", 0.0)
    noise = NoiseConfig(**nkw)

    return Scenario(run=run, seed=seed_raw, wheels=wheels,
                    physics=Physics(payload=payload, mismatch=mismatch, floor_friction=floor, springs=springs,
                                    roller_viscous=roller_v, roller_coulomb=roller_c),
                    ee_force=tuple(segs), noise=noise, source=path)


def parse_scenario(raw: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Build a Scenario from an already-parsed table (TOML/JSON structure)."""
    return _parse(raw, source)


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a .toml or .json file.

    Raises:
        ScenarioError: unreadable file, syntax error, unknown key or bad value.
    """
    try:
        raw = read_table(path)
    except ConfigError as e:
        raise ScenarioError(str(e)) from None
    return _parse(raw, str(path))
