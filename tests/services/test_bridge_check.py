"""`wmm bridge check` passes on conforming bridges and fails, naming the requirement, on
broken ones (tests/services/toy_bridge.py, written from docs/bridge.md alone)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.launch import endpoint, free_port_base
from tests.services.conftest import ROOT, unique_robot

pytestmark = pytest.mark.slow


def _check(procs, bridge_cmd: list[str] | None, robot: str, port: int, *extra: str) -> tuple[int, str]:
    if bridge_cmd is not None:
        procs.start(bridge_cmd)
    r = subprocess.run([sys.executable, "-m", "services.cli", "bridge", "check", "--robot", robot,
                        "--connect", endpoint(port), "--timeout", "8", *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=240)
    return r.returncode, r.stdout


def _toy(robot: str, port: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "tests.services.toy_bridge", "--robot", robot, "--listen", endpoint(port), *extra]


def _failed(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("[FAIL]")]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_conforming_toy_bridge_passes(procs, mode):
    robot, port = unique_robot(), free_port_base(1)
    rc, out = _check(procs, _toy(robot, port, "--mode", mode), robot, port)
    assert rc == 0, out
    assert "0 failed" in out and f"mode {mode!r}" in out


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
}


@pytest.mark.parametrize("brk", list(BROKEN))
def test_broken_bridge_fails_with_a_clear_message(procs, brk):
    mode, requirement = BROKEN[brk]
    robot, port = unique_robot(), free_port_base(1)
    rc, out = _check(procs, _toy(robot, port, "--mode", mode, "--break", brk), robot, port)
    assert rc == 1, out
    assert any(requirement in line for line in _failed(out)), out


def test_no_liveliness_token_fails_fast(procs):
    robot, port = unique_robot(), free_port_base(1)
    rc, out = _check(procs, _toy(robot, port, "--break", "no-token"), robot, port, "--timeout", "3")
    assert rc == 1
    assert "[FAIL] liveliness token" in out and "not seen within 3 s" in out
