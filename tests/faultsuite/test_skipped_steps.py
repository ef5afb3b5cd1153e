"""faultsuite.skipped_steps: the arm node skips a share of its steps, in process.

With no skips the wrapped run is the plain lockstep run bit for bit; with skips, exactly the
skipped ticks carry the previous torque again, and as many steps are skipped as the share
says (binomial bounds)."""

from __future__ import annotations

import numpy as np
import pytest

from faultsuite.skipped_steps import main, run
from services.inprocess import run_lockstep
from services.nodes import NodeConfig
from tests.faultsuite.conftest import PLAIN_SECONDS

pytestmark = pytest.mark.cpu


def test_no_skips_is_the_plain_run_bit_for_bit(plain_q):
    r = run(0.0, PLAIN_SECONDS)
    assert r["q"].tobytes() == plain_q.tobytes()
    assert r["steps"] >= r["ticks"]  # every tick stepped (the delayed schedule's tick 0 too)


def test_the_skipped_ticks_hold_the_last_torque_and_their_number_follows_the_share():
    share = 0.5
    r = run(share, 0.6, seed=3)
    base = run(0.0, 0.6, seed=3)
    skipped = base["steps"] - r["steps"]
    n = base["steps"]
    # binomial(n - 1, share): the first step is never skipped; 5 sigma either way
    assert abs(skipped - share * (n - 1)) <= 5 * np.sqrt(n * share * (1 - share)), (skipped, n)
    tau = r["tau"]
    repeats = int(np.sum(np.all(tau[1:] == tau[:-1], axis=1)))
    # a held torque repeats its bits exactly; a computed one never does on a moving arm.
    # At the ends: the delayed schedule applies tick 0's answer twice (one more repeat), and
    # the last tick's answer drives a tick the run does not step (one fewer)
    assert skipped - 1 <= repeats <= skipped + 1, (repeats, skipped)
    assert not np.array_equal(r["q"], base["q"])


def test_a_skipped_platform_step_holds_its_velocity_element_and_wheel_torque():
    """The platform's skipped ticks re-send its last outputs, each labelled as far ahead of
    the tick as the step's own: the run completes, and with no skips it is the plain run."""
    r, base = run(0.3, 0.4, seed=5, node="platform"), run(0.0, 0.4, seed=5, node="platform")
    plain = run_lockstep(NodeConfig(duration=0.4))
    assert base["q"].tobytes() == np.array([t.q for t in plain["truth_states"]]).tobytes()
    assert len(r["q"]) == len(base["q"]) and r["steps"] < base["steps"]
    assert not np.array_equal(r["pose"], base["pose"])


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="share"):
        run(1.0, 0.1)
    with pytest.raises(ValueError, match="node"):
        run(0.1, 0.1, node="plant")
    assert main(["--share", "1.5"]) == 2
    assert main(["--seconds", "0"]) == 2
