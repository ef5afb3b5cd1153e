"""Ctrl-C in the long-running commands prints the partial result (and exits 130)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from services.inprocess import run_lockstep
from services.nodes import NODE_NAMES, NodeConfig, make_node
from tests.services.conftest import ROOT


def _nodes_interrupted_at(tick: int) -> list:
    cfg = NodeConfig(duration=1.0)
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]

    def ctrl_c(node, k):
        if k == tick:
            raise KeyboardInterrupt
    nodes[0].after_step = ctrl_c
    return nodes


def test_lockstep_run_returns_what_ran_when_interrupted():
    r = run_lockstep(nodes=_nodes_interrupted_at(30), partial_on_interrupt=True)
    assert r["interrupted"] and 30 <= len(r["truth_states"]) <= 32
    assert [s.tick for s in r["truth_states"]] == list(range(len(r["truth_states"])))
    with pytest.raises(KeyboardInterrupt):  # callers that did not ask for it see the interrupt
        run_lockstep(nodes=_nodes_interrupted_at(30))


def _interrupt_after(cmd: list[str], marker: str, stream: str, timeout: float = 120.0) -> tuple[int, str, str]:
    """Start `cmd`, wait for a line containing `marker` on `stream` (stdout/stderr), SIGINT it."""
    p = subprocess.Popen([sys.executable, "-m", "services.cli", *cmd], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        src = p.stdout if stream == "stdout" else p.stderr
        deadline = time.monotonic() + timeout
        seen = []
        while time.monotonic() < deadline:
            line = src.readline()
            seen.append(line)
            if marker in line or not line:
                break
        assert any(marker in s for s in seen), "".join(seen)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        return p.returncode, "".join(seen) + out if stream == "stdout" else out, (
            "".join(seen) + err if stream == "stderr" else err)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=5)


@pytest.mark.slow
@pytest.mark.realtime
def test_ctrl_c_in_wmm_sim_prints_the_real_time_factor_of_what_ran():
    rc, out, err = _interrupt_after(["sim", "--duration", "600"], "  t = ", "stdout")
    assert rc == 130, (out, err)
    assert "interrupted at t =" in err
    last = [ln for ln in out.splitlines() if ln.startswith("wmm sim:") and "simulated in" in ln][-1]
    ran = float(last.split()[2])
    assert 0.0 < ran < 600.0, last


@pytest.mark.slow
@pytest.mark.realtime
def test_ctrl_c_in_wmm_demo_prints_the_errors_of_what_ran():
    rc, out, err = _interrupt_after(["demo", "--plant", "reference", "--duration", "600"], "  t =   2.0 s", "stderr")
    assert rc == 130, (out, err)
    assert "interrupted: the result of the first" in err
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.strip()}
    assert "q2" in rows and float(rows["q2"][1]) > 0  # an RMS of the ticks that ran
