"""Sensor noise and quantisation: seeded Gaussian noise, then rounding to a quantum.

Defaults are order-of-magnitude values for the real sensors. Kinova publishes neither
the encoder resolution nor the torque-sensor noise of the Gen3 actuators, nor
Clearpath the Ridgeback's encoder counts, so every default below is an assumption
[D], chosen on the pessimistic side of typical parts, with the reasoning beside it.
`NoiseConfig.off()` gives exact measurements (tests use it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

# Gen3 joint position as the robot reports it (motor side, the rotor encoder in link-side
# units, docs/robot.md §5): Kinova publishes no resolution; an 18-bit class quantum,
# 2 pi / 2^18 = 24 urad, plus 20 urad white noise [D].
Q_QUANTUM = 2 * math.pi / 2**18
Q_STD = 2e-5
# Joint rates are not a separate sensor: the robot differences the position over one
# tick, dtheta = (theta_k - theta_k-1) / dt, so their noise follows from the position's:
# sqrt(2 (Q_STD^2 + Q_QUANTUM^2 / 12)) / 1 ms = 3.0e-2 rad/s (DQ_STD_IMPLIED, not a knob).
DQ_STD_IMPLIED = math.sqrt(2 * (Q_STD**2 + Q_QUANTUM**2 / 12)) / 1e-3
# Joint torque sensor: 0.05 N m white noise, 0.01 N m quantum (about 0.05 % of the
# 105 N m hard limit of docs/robot.md §1.3) [D], plus a constant offset per joint drawn at
# reset with 0.1 N m standard deviation (strain-gauge zero drift; Kinova recommends a
# torque-offset calibration, Gen3 user guide) [D].
TAU_STD = 0.05
TAU_QUANTUM = 0.01
TAU_OFFSET_STD = 0.1
# Motor current: the Gen3 reports each actuator's current. The applied motor torque over
# an assumed torque constant at the joint output (gear included), 10 N m/A for the large
# actuators and 4 N m/A for the small ones, 1 % of the 10 A class range as noise [D].
MOTOR_TORQUE_CONSTANT = (10.0, 10.0, 10.0, 10.0, 4.0, 4.0, 4.0)  # [N m/A]
MOTOR_CURRENT_STD = 0.02  # [A]
# Wheel encoders: 4 x 1024-count encoder on the motor, 20:1 gear -> 2 pi / 81920 [D]. The
# drives' rate is the count differenced over one tick (quantum / 1 ms = 0.077 rad/s).
WHEEL_QUANTUM = 2 * math.pi / (4 * 1024 * 20)
# External localisation (motion capture or a lidar localiser), optional: a fix of the
# platform pose every 1 / localisation_hz s, delivered localisation_latency s after it
# was taken, with white noise POSE_STD [D] (lidar localisers reach about 1 cm, motion
# capture a few tenths of a mm and mrad; the default is the motion-capture class).
POSE_STD = (3e-4, 3e-4, 3e-4)  # x [m], y [m], yaw [rad]
LOCALISATION_HZ = 0.0  # 0: no localisation (odometry only)
LOCALISATION_LATENCY = 0.02  # [s]
# Base F/T sensor: resolution class of a mid-size 6-axis sensor (e.g. ATI Mini58:
# 1/16 N, 1/376 N m resolution) with noise a few counts [D].
FT_FORCE_STD = 0.2  # [N]
FT_TORQUE_STD = 0.01  # [N m]


@dataclass(frozen=True)
class NoiseConfig:
    """Per-signal noise standard deviations and quantisation steps (0 = none).

    Attributes mirror the sensor fields of vdc_core.signals.RobotState: `<field>_std` is
    a Gaussian standard deviation in the field's units, `<field>_quantum` a rounding
    step. Rates (dtheta, wheel_rate) are positions differenced over one tick, so they have
    no noise of their own. `localisation_hz` > 0 adds the external localisation
    (`pose`, `pose_stamp`): a fix every 1 / localisation_hz s with noise `pose_std`,
    delivered `localisation_latency` s late. The EE pose (monitoring only) is exact.
    `enabled = False`: every sensor exact (the rates too), localisation without noise.
    """

    enabled: bool = True
    theta_std: float = Q_STD
    theta_quantum: float = Q_QUANTUM
    tau_t_std: float = TAU_STD
    tau_t_quantum: float = TAU_QUANTUM
    tau_t_offset_std: float = TAU_OFFSET_STD
    motor_current_std: float = MOTOR_CURRENT_STD
    wheel_angle_quantum: float = WHEEL_QUANTUM
    pose_std: tuple[float, float, float] = POSE_STD
    localisation_hz: float = LOCALISATION_HZ
    localisation_latency: float = LOCALISATION_LATENCY
    ft_force_std: float = FT_FORCE_STD
    ft_torque_std: float = FT_TORQUE_STD

    @staticmethod
    def off() -> NoiseConfig:
        """Exact measurements."""
        return NoiseConfig(enabled=False)

    @staticmethod
    def of(noise: bool | NoiseConfig) -> NoiseConfig:
        """Normalise the `noise` argument of `Plant` (True = defaults, False = off)."""
        if isinstance(noise, NoiseConfig):
            return noise
        return NoiseConfig() if noise else NoiseConfig.off()

    def of_field(self, name: str, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Std and quantum of state field `name` (vdc_core.signals.RobotState), each of `shape`,
        from the attributes `<name>_std` and `<name>_quantum` (absent: 0); the F/T wrench
        has separate force and torque noise."""
        if name == "ft_pp":
            std = np.array([self.ft_force_std] * 3 + [self.ft_torque_std] * 3)
        else:
            std = np.broadcast_to(np.asarray(getattr(self, f"{name}_std", 0.0), dtype=float), shape)
        quantum = np.broadcast_to(np.asarray(getattr(self, f"{name}_quantum", 0.0), dtype=float), shape)
        return np.array(std, dtype=float), np.array(quantum, dtype=float)

    def with_overrides(self, **kw: object) -> NoiseConfig:
        """A copy with some fields replaced (names checked)."""
        valid = {f.name for f in fields(self)}
        bad = sorted(set(kw) - valid)
        if bad:
            raise KeyError(f"unknown noise keys {bad}; valid: {sorted(valid)}")
        return replace(self, **kw)  # type: ignore[arg-type]


def corrupt(rng: np.random.Generator, x: np.ndarray, std: float | tuple[float, ...] | np.ndarray,
            quantum: float = 0.0) -> np.ndarray:
    """x + N(0, std^2), then rounded to a multiple of `quantum` (if > 0). Returns a new array."""
    std_a = np.broadcast_to(np.asarray(std, dtype=float), x.shape)
    y = x + std_a * rng.standard_normal(x.shape) if np.any(std_a > 0) else x.copy()
    if quantum > 0:
        y = np.round(y / quantum) * quantum
    return y
