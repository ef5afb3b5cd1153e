"""A lockstep run whose nodes are zenoh clients of `wmm router` (loopback or namespaces)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from services.recording import states_to_arrays

ROOT = Path(__file__).resolve().parents[2]
WMM = [sys.executable, "-m", "services.cli"]


def start_router(popen, listen: str, log: Path) -> subprocess.Popen:
    """`wmm router --listen ...`; returns once it printed its endpoints (bounded)."""
    out = open(log, "w+b")
    p = popen(WMM + ["router", "--listen", listen], stdout=subprocess.PIPE, stderr=out, cwd=ROOT)
    line = p.stdout.readline()  # the JSON line, printed once it listens
    if not line:
        out.seek(0)
        raise RuntimeError(f"wmm router did not start: {out.read().decode()[-2000:]}")
    info = json.loads(line)
    assert info["listen"] == [listen], info
    return p


def client_argv(nodes: str, robot: str, router: str, duration: float, extra: list[str] = ()) -> list[str]:
    return WMM + ["service", nodes, "--robot", robot, "--zenoh-mode", "client", "--connect", router,
                  "--mode", "lockstep", "--duration", str(duration), "--exit-at-end", "--log-level", "WARNING",
                  *extra]


def wait_all(procs: list[subprocess.Popen], timeout: float) -> list[int | None]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(p.poll() is None for p in procs):
        time.sleep(0.1)
    return [p.poll() for p in procs]


def compare_states(ref_states, npz_path: Path) -> None:
    a = states_to_arrays(ref_states)
    b = dict(np.load(npz_path))
    assert b["tick"].tolist() == a["tick"].tolist()
    diff = [k for k in a if a[k].tobytes() != b[k].tobytes()]
    assert not diff, f"fields differ: {diff}"
