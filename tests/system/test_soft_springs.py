"""Issue 24's robustness cliff: every joint spring 25 % softer than the table (k_f x 0.75).

Two readings of "a scenario like `realistic` whose only mismatch is k_f = 0.75", both run:
scenarios/soft_springs.toml (the nominal robot with realistic's sensing, k_f x 0.75 on every
joint, nothing else off) and realistic.toml with each of its k_f factors times 0.75 (its
other mismatches kept). The paper's joint experiment (eq. 87, 20 s) through the four service
nodes in lockstep, scored on the plant's exact state (true errors): within the VDC row of
Table III, and at most 1 % of the arm's ticks with a torque at its limit.

With the harmonic-drive curve (scenario key [springs], docs/robot.md §1.4) scaled by 0.75 the
springs are softer still at low torque (K1 x 0.75 = 0.45 of the table's k_f). The default law
meets Table III there because k_f_hat starts at K1 (decision 43): the law held with a k_f_hat
1.34x the spring and left Table III at 1.68x; the table's k_f is 2.2x these springs. k_f_hat is
practically frozen (rho_kf = 0.02, decision 30): with the torque sensed its signal s_kf holds
no information on k_f (decisions 38, 43).
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

import scenarios
from plant_sim.physics import HD_K1_OVER_K3, Mismatch, Payload, harmonic_drive_curve
from plant_sim.scenario import load_scenario
from tests.system.runs import lockstep, shared
from tests.system.test_tracking_mujoco import TABLE_III
from vdc_core.robot_params import ARM_JOINTS

pytestmark = pytest.mark.cpu

SOFT = 0.75  # the factor on every spring
SATURATED_MAX = 0.01  # of the arm's ticks


def test_soft_springs_differs_from_realistic_in_the_robot_only_by_the_springs():
    """soft_springs.toml: realistic's run and sensing, the table's robot but k_f x 0.75."""
    soft = load_scenario(scenarios.resolve("soft_springs"))
    real = load_scenario(scenarios.resolve("realistic"))
    assert soft.physics.mismatch == Mismatch(k_f=(SOFT,) * 7)
    assert soft.physics.payload == Payload() and soft.ee_force == ()
    assert soft.noise == real.noise and soft.seed == real.seed and soft.wheels == real.wheels
    assert replace(soft.run, source=None, name=real.run.name) == replace(real.run, source=None)


def _realistic_softer(tmp: str) -> str:
    """realistic.toml with each k_f factor times 0.75 (checked against the parsed file)."""
    text = scenarios.resolve("realistic").read_text()
    real = load_scenario(scenarios.resolve("realistic"))
    softer = tuple(SOFT * f for f in real.physics.mismatch.k_f)
    text, n = re.subn(r"^k_f = .*$", f"k_f = {list(softer)}", text, flags=re.M)
    assert n == 1
    path = f"{tmp}/realistic_soft.toml"
    with open(path, "w") as f:
        f.write(text)
    got = load_scenario(path)
    assert got.physics == replace(real.physics, mismatch=replace(real.physics.mismatch, k_f=softer))
    assert got.noise == real.noise and replace(got.run, source=None) == replace(real.run, source=None)
    return path


def _check(run, k_f_scale, achieved) -> np.ndarray:
    """Table III and no tick saturated; `achieved`: what this code achieves, with 2x."""
    assert len(run.E) == 20001 and np.all(np.isfinite(run.E))
    if k_f_scale is not None:  # linear springs: tau_t = k_f (phi - q) with the scenario's k_f
        k_f = np.array([j.k_f for j in ARM_JOINTS]) * np.asarray(k_f_scale)
        tr = run.truth[len(run.truth) // 2]
        np.testing.assert_allclose(tr.tau_t, k_f * (tr.phi - tr.q), rtol=1e-12, atol=1e-12)
    rms = run.rms()
    got = np.array([rms[1], rms[3], rms[5]])
    assert np.all(got <= TABLE_III[:3]), got
    assert np.all(got <= achieved), got  # and what this code achieves, with 2x
    assert run.saturated <= SATURATED_MAX, run.saturated
    return got


@pytest.mark.slow
def test_joint_experiment_on_the_nominal_robot_with_soft_springs_meets_table_iii():
    """soft_springs, eq. (87), 20 s: RMS joints 2 / 4 / 6 within Table III (measured 1.00e-3 /
    3.93e-4 / 1.45e-4 rad, mostly the spring's torsion at reset that the joint positions keep,
    docs/decisions.md 45), no tick saturated."""
    _check(shared("soft_springs"), (SOFT,) * 7, [2.0e-3, 8e-4, 3e-4])


@pytest.mark.slow
def test_joint_experiment_on_the_realistic_robot_with_every_spring_softer_meets_table_iii(tmp_path):
    """realistic with every k_f factor x 0.75 (0.60-0.90 of the table), eq. (87), 20 s: RMS
    joints 2 / 4 / 6 within Table III (measured 1.12e-3 / 3.90e-4 / 3.79e-4 rad; realistic
    itself 0.995e-3 / 3.87e-4 / 3.51e-4), no tick saturated."""
    real = load_scenario(scenarios.resolve("realistic"))
    _check(lockstep(_realistic_softer(str(tmp_path))), [SOFT * f for f in real.physics.mismatch.k_f],
           [2.2e-3, 8e-4, 7.6e-4])


def _soft_springs_hd(tmp) -> str:
    """soft_springs.toml with the harmonic-drive curve, checked parsed."""
    text = scenarios.resolve("soft_springs").read_text()
    assert text.count('model = "linear"') == 1
    path = tmp / "soft_springs_hd.toml"
    path.write_text(text.replace('model = "linear"', 'model = "harmonic_drive"'))
    got, base = load_scenario(path), load_scenario(scenarios.resolve("soft_springs"))
    assert got.physics == replace(base.physics, springs="harmonic_drive") and got.run.gains == {}
    assert got.noise == base.noise and got.seed == base.seed
    return str(path)


@pytest.mark.slow
def test_joint_experiment_on_soft_harmonic_drive_springs_meets_table_iii_with_the_default_gains(tmp_path):
    """Issue 24's done-when on the piecewise springs: soft_springs with the harmonic-drive curve
    x 0.75 (0.45 of the table's k_f at no torque on joints 1, 3, 5-7), eq. (87), 20 s, the
    default law: RMS joints 2 / 4 / 6 within Table III (measured 1.09e-3 / 3.94e-4 / 2.01e-4
    rad, with the link side estimated from the motor side, docs/decisions.md 45; 2.91e-5 /
    2.53e-5 / 3.08e-5 with version 1's link-side sensing), no tick saturated, k_f_hat where
    it started. Before k_f_hat started at the harmonic
    drive's K1 (KF_START, docs/decisions.md 43), from the table's k_f: 2.2e-3 / 9.4e-3 /
    5.5e-3 rad with 33 % of ticks saturated."""
    from vdc_core.arm import KF_START

    run = lockstep(_soft_springs_hd(tmp_path))
    c = harmonic_drive_curve(1.0)
    assert SOFT * c.k1 < KF_START < 1.4 * SOFT * c.k1  # the start sits just above the softest spring
    # vdc_core keeps its own copy of the catalogue's K1 / K3 (the controller may not import plant_sim)
    assert KF_START == pytest.approx(HD_K1_OVER_K3, rel=1e-12)
    _check(run, None, [2.2e-3, 8e-4, 4e-4])
    table = np.array([j.k_f for j in ARM_JOINTS])
    kf = run.theta[:, run.arm.params.slices["kf"]] / table
    # practically frozen (rho_kf 0.02): measured at most 2.9e-4 of the table (joint 1) over the 20 s
    assert np.all(np.abs(kf - KF_START) < 1e-3), (kf.min(0), kf.max(0))
