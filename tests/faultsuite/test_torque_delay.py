"""faultsuite.torque_delay: the plant applies the arm torque a few ticks late, in process.

With no extra delay the wrapped run is the plain lockstep run bit for bit; with a delay of
d ticks, the torque applied at each tick is the one the arm sent d ticks before; and the
law, scored on the exact state, follows the undelayed run closely at one tick."""

from __future__ import annotations

import numpy as np
import pytest

from faultsuite.torque_delay import compare, main, run
from tests.faultsuite.conftest import PLAIN_SECONDS

pytestmark = pytest.mark.cpu


def test_no_extra_delay_is_the_plain_run_bit_for_bit(plain_q):
    r = run(0, PLAIN_SECONDS)
    assert r["q"].tobytes() == plain_q.tobytes()
    assert np.array_equal(r["tau"], r["sent"])


@pytest.mark.parametrize("d", [1, 3])
def test_each_tick_applies_the_torque_sent_d_ticks_before(d):
    r = run(d, 0.3)
    sent, applied = r["sent"], r["tau"]
    assert len(applied) == len(sent) > 100
    for k in range(len(applied)):
        assert np.array_equal(applied[k], sent[max(k - d, 0)]), k


def test_one_tick_late_stays_on_the_undelayed_run():
    """4 s: two ticks late only shows after 3 s (joint 2 0.0095 rad and 28 % of its rating
    above 50 Hz at 4 s), one tick late stays at 4e-5 rad and 3 %. The bounds sit between."""
    one = compare([1], 4.0)["delays"]["1"]
    assert max(one["max_true_joint_deviation_rad"]) < 1e-3
    assert max(one["tau_hf_share"]) < 0.05


@pytest.mark.xfail(strict=True, reason="the arm's delay margin is 1-2 ticks (likely joint 2's motor loop, "
                   "crossing over near k_vphi / B = 500 rad/s): 3 ticks late it oscillates at its torque limits "
                   "(0.28 rad; docs/reliability.md, 'The arm's delay margin'). Open: passes once the law holds")
def test_three_ticks_late_stays_within_the_fault_suites_bound():
    from faultsuite.faults import JOINT_ERROR_BOUND

    res = compare([3], 3.0)
    assert max(res["delays"]["3"]["max_true_joint_deviation_rad"]) < JOINT_ERROR_BOUND


def test_bad_arguments_are_refused(capsys):
    assert main(["--ticks", "0"]) == 2
    assert "delays must be >= 1" in capsys.readouterr().err
    with pytest.raises(ValueError, match="ticks must be >= 0"):
        run(-1, 0.1)
