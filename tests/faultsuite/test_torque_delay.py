"""faultsuite.torque_delay: the plant applies the arm torque a few ticks late, in process.

With no extra delay the wrapped run is the plain lockstep run bit for bit; with a delay of
d ticks, the torque applied at each tick is the one the arm sent d ticks before; and the
law, scored on the exact state, follows the undelayed run closely at five ticks."""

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


def test_five_ticks_late_stays_on_the_undelayed_run():
    """6 s: the fault suite's delay_5ms in process. With the motor observer at 300 rad/s
    (decision 35 before decision 48) two ticks late grew after 3 s and five oscillated at
    the torque limits (0.95 rad); at 100 rad/s five ticks late stay at 6e-5 rad and 1-2 %
    of each rating above 50 Hz, seven 1.6e-3 rad (and 0.71 rad by 10 s: past the latency
    stop's limit, services.safe_stop). The bounds sit between."""
    five = compare([5], 6.0)["delays"]["5"]
    assert max(five["max_true_joint_deviation_rad"]) < 3e-4
    assert max(five["tau_hf_share"]) < 0.05
    assert max(five["saturated_share"]) == 0.0


def test_the_hold_stops_an_oscillating_arm_where_it_swings():
    """20 ticks late for 1.2 s: the arm oscillates at its torque limits (0.11 rad off its
    path) when the stop latches. A hold set from the latch instant's spring torque (tens of
    N m off the posture's gravity) carried joint 1 on to 0.58 rad; the window's means
    (vdc_core.hold.HoldWindow) hold it within the swing: 0.11 rad, and 0.07 rad at rest a
    second later (0.63 of the swing). The bounds sit between."""
    r = compare([20], 3.5, latch_at=1200)["delays"]["20"]
    swing = max(r["max_true_joint_deviation_before_latch_rad"])
    assert swing > 0.05  # the oscillation this test is about
    assert max(r["max_true_joint_deviation_held_rad"]) < 1.25 * swing
    assert max(r["max_true_joint_deviation_held_after_1s_rad"]) < 0.8 * swing


def test_bad_arguments_are_refused(capsys):
    assert main(["--ticks", "0"]) == 2
    assert "delays must be >= 1" in capsys.readouterr().err
    assert main(["--ticks", "20", "--seconds", "1", "--latch-at", "1000"]) == 2
    assert "--latch-at must be a tick within the run" in capsys.readouterr().err
    with pytest.raises(ValueError, match="ticks must be >= 0"):
        run(-1, 0.1)
