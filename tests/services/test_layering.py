"""A controller host needs no simulator: building and stepping the controller nodes from a
scenario never imports plant_sim or mujoco (import-linter checks the static graph; this
checks what really gets imported, lazy imports included)."""

from __future__ import annotations

import subprocess
import sys

from .conftest import ROOT

PROBE = """
import sys
from services.nodes import make_node, NodeConfig
from services.nodes.signals import rest_state, velocity_element
from services.messages import VelocityElementMsg
import numpy as np
cfg = NodeConfig(scenario="payload")
nodes = [make_node(n, cfg) for n in ("platform", "arm", "admittance")]
s = rest_state()
out = nodes[0].run(0, {"plant/state": s, "vcp/Pp/force": None})
ve = next(m for k, m in out if k == "vcp/Pp/velocity")
nodes[1].run(0, {"plant/state": s, "vcp/Pp/velocity": ve})
wt = next(m for k, m in out if k == "cmd/wheels/torque")
nodes[2].run(0, {"cmd/wheels/torque": wt})
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("plant_sim", "mujoco"))
print("IMPORTED", bad)
sys.exit(1 if bad else 0)
"""


def test_controller_nodes_run_without_importing_the_simulator():
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "IMPORTED []" in r.stdout
