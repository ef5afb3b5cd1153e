"""The virtual-stability checker (vdc_core.stability) on MuJoCo closed loops (services
in process): the inequality of eq. (54) per subsystem within the documented discrete-time
excess, VPF cancellation at every cut, mutations that must make the checker fire and name
the subsystem, and required accelerations that are derivatives of the required velocities.
"""

import pytest

from services.commands.stability import Mutation, run
from vdc_core.stability import arm_cuts, arm_subsystems, platform_cuts, platform_subsystems

SHORT = 0.4  # [s] fast tests


def _violators(rep):
    return {k for k, st in rep["subsystems"].items() if st["violations"]}


def test_short_nominal_run_covers_every_subsystem_and_cancels():
    rep, _ = run(None, SHORT)
    assert set(rep["subsystems"]) == set(arm_subsystems()) | set(platform_subsystems())
    assert len(rep["subsystems"]) == 26
    assert set(rep["cuts"]) == set(arm_cuts()) | set(platform_cuts())
    assert not _violators(rep), rep["subsystems"]
    worst = max(c["cancel_err"] for c in rep["cuts"].values())
    assert worst < 1e-9
    assert all(c["max_abs_vpf"] > 0 for k, c in rep["cuts"].items() if k != "Pc")  # the cuts carry power


@pytest.mark.parametrize("link", [1, 3])
def test_flipped_link_gain_fires_and_names_the_link(link):
    rep, _ = run(None, SHORT, Mutation(link_K_sign=link))
    assert f"link{link + 1}" in _violators(rep)
    assert f"link{link + 1}" in rep["flagged"]


def test_wrong_required_acceleration_fires():
    """A biased required acceleration at P_p (not the derivative of V_r) is caught."""
    rep, _ = run(None, SHORT, Mutation(dV_r_bias=0.5))
    assert _violators(rep), rep["subsystems"]
    assert _violators(rep) <= set(rep["subsystems"])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [None, "payload"])
def test_ten_second_runs_hold_the_inequality(scenario):
    rep, _ = run(scenario, 10.0)
    assert len(rep["subsystems"]) == 26
    assert not _violators(rep), {k: v for k, v in rep["subsystems"].items() if v["violations"]}
    assert max(c["cancel_err"] for c in rep["cuts"].values()) < 1e-9
