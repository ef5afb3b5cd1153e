"""The plant's own minimal controller: a collocated joint PD that holds the arm.

Used by `wmm sim` (hold mode), the benchmark and the tests; it is not the VDC law.
PD on the motor side (collocated, so stable with the elastic joints at any gain)
with the reset's spring preload as gravity feed-forward:
tau = tau_0 + K_p (phi_0 - phi) - K_d dphi; wheels at zero velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plant_sim.plant import PlantCommand, PlantState

# Hold gains [D]: about a tenth of the joint stiffness (16000 / 7100 N m/rad) keeps
# the motor loop well below the elastic mode; damping near critical on B = 0.4 / 0.22.
HOLD_KP = (400.0, 400.0, 400.0, 400.0, 150.0, 150.0, 150.0)  # [N m/rad]
HOLD_KD = (20.0, 20.0, 20.0, 20.0, 8.0, 8.0, 8.0)  # [N m s/rad]


@dataclass
class HoldController:
    """Hold the arm at the state it had at reset and the wheels at rest.

    Attributes:
        phi0: motor-side set point [rad], shape (7,); tau0: feed-forward [N m], (7,).
    """

    phi0: np.ndarray
    tau0: np.ndarray
    kp: np.ndarray = field(default_factory=lambda: np.array(HOLD_KP))
    kd: np.ndarray = field(default_factory=lambda: np.array(HOLD_KD))

    @staticmethod
    def at(state: PlantState) -> HoldController:
        """Hold the configuration of `state` (typically the reset state)."""
        return HoldController(phi0=state.phi.copy(), tau0=state.tau_t.copy())

    def __call__(self, state: PlantState) -> PlantCommand:
        tau = self.tau0 + self.kp * (self.phi0 - state.phi) - self.kd * state.dphi
        return PlantCommand(tau_arm=tau, wheel_velocity=np.zeros(4))
