"""Baseline controllers for the paper's comparison (Section V): pure math, one module each.

Every baseline is a per-axis law on a tracking error e = r - y (r: reference, y:
measured), e_dot = dr - dy, with the reference acceleration ddr as feedforward, and
returns the command u for that axis. The same laws run on the arm joints (u: motor
torque [N m]) and on the platform pose (u: world acceleration [m/s^2, rad/s^2] through
the inverted wheel admittance, `vdc_core.baselines.controllers`).

    pid    PID with anti-windup clamp                      (pid.py)
    asmc   adaptive sliding mode: adaptive switching gain and bias (asmc.py)
    nnsmc  sliding mode plus an online-adapted RBF network    (nnsmc.py)
    ctc    computed torque on the nominal rigid model plus PD  (ctc.py)

docs/baselines.md gives every structure, the gains and how they were tuned.
"""

from vdc_core.baselines.asmc import AsmcParams, AsmcState, asmc_step
from vdc_core.baselines.ctc import CtcParams, ctc_arm_torque
from vdc_core.baselines.nnsmc import NnsmcParams, NnsmcState, nnsmc_step, rbf_features
from vdc_core.baselines.pid import PidParams, PidState, pid_step

BASELINES = ("pid", "asmc", "nnsmc", "ctc")

__all__ = ["BASELINES", "AsmcParams", "AsmcState", "CtcParams", "NnsmcParams", "NnsmcState", "PidParams",
           "PidState", "asmc_step", "ctc_arm_torque", "nnsmc_step", "pid_step", "rbf_features"]
