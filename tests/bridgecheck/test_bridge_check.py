"""`wmm bridge check` passes on conforming bridges and fails, naming the requirement, on
broken ones (examples/toy_bridge.py, written from docs/bridge.md alone). The toy bridge is
not a simulator, so every run here passes --yes (without it: tests/bridgecheck/test_cli_bridge_safety.py).

Every run here is `wmm bridge check --json`: its last line must parse as JSON, and the exit
status must be 0 exactly when no requirement failed (`_check`)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from services.launch import endpoint, free_port_base
from services.messages import SCHEMA_VERSION
from tests.services.conftest import ROOT, toy_bridge_cmd, unique_robot

pytestmark = pytest.mark.slow
LATE = "real time: a command that arrives after its tick is still applied"
LATENCY = "ticks latches the safe stop"  # the latency probe (bridgecheck.safestop.latency)


def _check(procs, bridge_cmd: list[str] | None, robot: str, port: int, *extra: str) -> tuple[int, str]:
    rc, out, _ = _check_json(procs, bridge_cmd, robot, port, *extra)
    return rc, out


def _check_json(procs, bridge_cmd: list[str] | None, robot: str, port: int, *extra: str) -> tuple[int, str, dict]:
    """Run `wmm bridge check --json`: (exit status, stdout, the JSON of its last line)."""
    if bridge_cmd is not None:
        procs.start(bridge_cmd)
    r = subprocess.run([sys.executable, "-m", "services.cli", "bridge", "check", "--robot", robot,
                        "--connect", endpoint(port), "--timeout", "8", "--yes", "--json", *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=240)
    summary = json.loads(r.stdout.strip().splitlines()[-1])  # (a numpy bool in a result used to crash here)
    failed = [x["name"] for x in summary["results"] if x["ok"] is False]
    assert summary["failed"] == len(failed) and summary["ok"] == (not failed), summary
    assert r.returncode == (1 if failed else 0), (r.returncode, failed, r.stdout)  # exit 0 exactly when none failed
    return r.returncode, r.stdout, summary


def _toy(robot: str, port: int, *extra: str) -> list[str]:
    return toy_bridge_cmd(robot, endpoint(port), *extra)


def _failed(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("[FAIL]")]


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_conforming_toy_bridge_passes(procs, mode):
    robot, port = unique_robot(), free_port_base(1)
    rc, out, summary = _check_json(procs, _toy(robot, port, "--mode", mode), robot, port)
    assert rc == 0, out
    assert "0 failed" in out and f"mode {mode!r}" in out
    assert summary["mode"] == mode and summary["failed"] == 0
    assert summary["contract_version"] == summary["bridge_version"] == SCHEMA_VERSION
    assert f"the check speaks {SCHEMA_VERSION} (services.messages.SCHEMA_VERSION)" in out
    late = [x for x in summary["results"] if x["name"].startswith(LATE)]
    assert (len(late), late[0]["ok"] if late else None) == ((1, True) if mode == "realtime" else (0, None)), late
    latency = [x for x in summary["results"] if "latency stop" in x["name"] or x["name"].endswith(LATENCY)]
    want = [True, True, True] if mode == "realtime" else [None]  # the latch; its announcement; the blend
    assert [x["ok"] for x in latency] == want, latency
    rate = next(x for x in summary["results"]
                if x["name"] in ("real time: 1 kHz with bounded jitter", "lockstep: rate (paced by the answers)"))
    assert "across the check's own pauses left out" in rate["figure"], rate


@pytest.mark.realtime  # the plant runs in real time: the check judges its rate and latency
def test_mujoco_plant_passes(procs):
    robot, port = unique_robot(), free_port_base(1)
    procs.start([sys.executable, "-m", "services.cli", "service", "plant", "--robot", robot,
                 "--listen", endpoint(port), "--log-level", "WARNING"])
    rc, out = _check(procs, None, robot, port, "--timeout", "60")
    assert rc == 0, out


# breakage -> the requirement that must fail (and only requirements of that family)
BROKEN = {
    "late": ("lockstep", "commands applied at their tick"),
    "no-saturation": ("lockstep", "arm torque saturated at the limit"),
    "bad-encoding": ("lockstep", "schema and encoding"),
    "wrong-src": ("lockstep", "schema and encoding"),
    "skip-ticks": ("lockstep", "consecutive ticks from 0"),
    "ignore-pause": ("lockstep", "pause freezes the clock"),
    "no-safe-stop": ("realtime", "staleness safe stop"),
    "no-announce": ("lockstep", "announces the e-stop and its release"),
    "drop-late": ("realtime", LATE),
    "no-latency-stop": ("realtime", LATENCY),
    "latency-in-a-row": ("realtime", LATENCY),  # the rule before docs/decisions.md 51: a timely tick restarts it
}


# The in-a-row bridge fails only if the probe's one timely answer in the lag phase lands
# within the latency limit: a wall-clock verdict, so it runs with the real-time tests (one at
# a time). A loaded CI pool once delivered it late, and that bridge passed the probe.
TIMING_BOUND = {"latency-in-a-row"}


@pytest.mark.parametrize("brk", [pytest.param(b, marks=pytest.mark.realtime) if b in TIMING_BOUND else b
                                 for b in BROKEN])
def test_broken_bridge_fails_with_a_clear_message(procs, brk):
    """--timeout 4 (the conforming runs: 8): a broken bridge's wait for what never comes
    (skip-ticks: the tick it stuck short of; bad-encoding: a valid state 0) runs out the
    bound, which decides nothing here; a conforming step takes well under 1 s."""
    mode, requirement = BROKEN[brk]
    robot, port = unique_robot(), free_port_base(1)
    rc, out = _check(procs, _toy(robot, port, "--mode", mode, "--break", brk), robot, port, "--timeout", "4")
    assert rc == 1, out
    assert any(requirement in line for line in _failed(out)), out


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_unclipped_wheel_rates_fail_the_wheel_saturation_probe(procs, mode):
    """The wheel probe compares the largest one-tick rise of the wheel rate (a step at the
    limit against one at 100x): the toy bridge that clips nothing rises ~100x as fast, in
    either mode, while its clipped runs pass (test_conforming_toy_bridge_passes)."""
    robot, port = unique_robot(), free_port_base(1)
    rc, out, summary = _check_json(procs, _toy(robot, port, "--mode", mode, "--break", "no-saturation"), robot, port)
    wheel = next(x for x in summary["results"] if x["name"].startswith("wheel rate command saturated"))
    assert rc == 1 and wheel["ok"] is False, out
    ratio = float(wheel["figure"].split("(ratio ")[1].split(")")[0])
    assert ratio > 10, wheel


def test_another_contract_version_fails_at_once_naming_both(procs):
    """A bridge speaking another contract version: one failure, at the first plant_state,
    naming both versions and the change list; nothing else is judged."""
    robot, port = unique_robot(), free_port_base(1)
    t0 = time.monotonic()
    rc, out, summary = _check_json(procs, _toy(robot, port, "--version", str(SCHEMA_VERSION + 1)), robot, port,
                                   "--timeout", "30")
    assert rc == 1 and time.monotonic() - t0 < 25, out  # at the first state, not after a 30 s wait for state 0
    assert summary["contract_version"] == SCHEMA_VERSION and summary["bridge_version"] == SCHEMA_VERSION + 1
    (fail,) = _failed(out)
    assert f"speaks contract version {SCHEMA_VERSION + 1}" in fail and f"this check speaks {SCHEMA_VERSION}" in fail
    assert "docs/bridge.md, 'Contract versions'" in fail, fail
    assert [x["name"] for x in summary["results"] if x["ok"] is not False] == [summary["results"][0]["name"]]


def test_no_liveliness_token_fails_fast(procs):
    robot, port = unique_robot(), free_port_base(1)
    rc, out = _check(procs, _toy(robot, port, "--break", "no-token"), robot, port, "--timeout", "3")
    assert rc == 1
    assert "[FAIL] liveliness token" in out and "not seen within 3 s" in out
