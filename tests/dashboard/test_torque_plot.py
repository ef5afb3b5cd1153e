"""The dashboard's plot of the arm's torque command (dashboard.series.torque_panel): a share
of each joint's bound from the arm's telemetry, the bound drawn, a per-joint readout, and
a caption that says the telemetry's rate cannot show the content above 50 Hz. Pure parts,
the REST payload over a stand-in hub, and the page's drawing code under node (when it is
installed)."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from fastapi.testclient import TestClient

from dashboard.api import STATIC, make_app
from dashboard.series import HF_CUT_HZ, TORQUE_BOUND, History, panels
from tests.dashboard.test_units import FakeHub
from vdc_core.robot_params import ROBOT

TEL_DT = 0.02  # the arm's telemetry period at the node (~50 Hz)


def _arm(taus: list[np.ndarray], extra: dict | None = None) -> History:
    h = History(capacity=50)
    for i, tau in enumerate(taus):
        h.append(TEL_DT * i, {"tau": np.asarray(tau, float), "e_dq": np.zeros(7), **(extra or {})})
    return h


def test_the_bound_is_the_robots_joint_torque_limit():
    assert TORQUE_BOUND.tolist() == [j.tau_limit for j in ROBOT.arm_joints]


def test_the_arms_command_is_its_own_panel_as_a_share_of_the_bound():
    taus = [0.5 * TORQUE_BOUND * np.sin(i / 5) for i in range(20)]
    ps = panels("arm", _arm(taus), every=1)
    assert ps[0]["kind"] == "torque" and ps[0]["title"].startswith("arm: torque command")
    p = ps[0]
    assert [ln["label"] for ln in p["lines"]] == [f"j{j + 1} ({r:g} N m)" for j, r in enumerate(TORQUE_BOUND)]
    for j, ln in enumerate(p["lines"]):
        np.testing.assert_allclose(ln["y"], [tau[j] / TORQUE_BOUND[j] for tau in taus])
    assert len(p["t"]) == 20 and p["range"] == [-1.1, 1.1] and p["limits"] == [-1.0, 1.0]
    assert not p["red"]
    # the command is not drawn again among the arm's other names
    assert all(ln["label"] != "tau" and not ln["label"].startswith("tau[") for q in ps[1:] for ln in q["lines"])


def test_readout_is_the_newest_and_the_peak_share_per_joint():
    taus = [np.zeros(7), -0.8 * TORQUE_BOUND, 0.3 * TORQUE_BOUND]
    (p, *_) = panels("arm", _arm(taus), every=1)
    assert [r["bound"] for r in p["readout"]] == TORQUE_BOUND.tolist()
    np.testing.assert_allclose([r["now"] for r in p["readout"]], 0.3)
    np.testing.assert_allclose([r["peak"] for r in p["readout"]], 0.8)


def test_the_panel_is_red_while_a_joint_is_at_its_bound():
    last = np.zeros(7)
    last[5] = -TORQUE_BOUND[5]
    assert panels("arm", _arm([np.zeros(7), last]), every=1)[0]["red"]
    assert not panels("arm", _arm([last, np.zeros(7)]), every=1)[0]["red"]


def test_caption_says_the_telemetry_cannot_show_the_high_frequency_content():
    (p, *_) = panels("arm", _arm([np.zeros(7)] * 10), every=1)
    cap = p["caption"]
    assert f"above {HF_CUT_HZ:g} Hz cannot be seen" in cap and "sampled at 50 Hz" in cap
    assert "tau_hf_rms" in cap  # where it is measured instead
    assert not any("hf" in k for r in p["readout"] for k in r)  # nothing pretends to measure it


def test_other_nodes_and_other_widths_stay_in_their_panels():
    h = History(capacity=10)
    h.append(0.0, {"tau": np.ones(4)})
    assert [p["kind"] for p in panels("platform", h, every=1)] == ["other"]
    h7 = _arm([np.ones(7)])
    assert [p["kind"] for p in panels("platform", h7, every=1)] == ["error", "other"]


def test_plots_payload_carries_the_torque_panel_as_strict_json():
    hub = FakeHub()
    hub.history = {"arm": _arm([0.1 * TORQUE_BOUND * i for i in range(6)])}
    c = TestClient(make_app(hub, None, 9999, lambda: {}))
    d = json.loads(c.get("/api/plots").content, parse_constant=lambda x: pytest.fail(f"non-JSON {x}"))
    (p,) = [q for q in d["panels"] if q["kind"] == "torque"]
    assert p["node"] == "arm" and p["limits"] == [-1.0, 1.0] and len(p["lines"]) == 7
    assert p["lines"][4]["y"] == pytest.approx([0.1, 0.3, 0.5])  # every 2nd sample, the newest kept
    assert p["readout"][0]["peak"] == pytest.approx(0.5) and "sampled at 25 Hz here" in p["caption"]


def _js_function(src: str, name: str) -> str:
    start = src.index(f"function {name}(")
    return src[start:src.index("\n}\n", start) + 2]


def test_the_page_draws_the_rating_at_plus_minus_one_and_keeps_the_fixed_range():
    """drawPanel under node with a recording canvas: the limits are red dashed lines at the
    rows of +-1 in the fixed range [-1.1, 1.1], and small commands are not autoscaled."""
    src = (STATIC / "dashboard.js").read_text()
    harness = """
const COLOURS = ["#1f77b4"];
const calls = []; let style = "", dash = [];
const ctx = { clearRect() {}, beginPath() {}, stroke() {}, fillText() {}, save() {}, restore() {},
  setLineDash(d) { dash = d; },
  set strokeStyle(s) { style = s; }, get strokeStyle() { return style; },
  moveTo(x, y) { calls.push(["M", x, y, style, dash.length]); },
  lineTo(x, y) { calls.push(["L", x, y, style, dash.length]); } };
const canvas = { width: 560, height: 150, getContext: () => ctx };
""" + _js_function(src, "drawPanel") + _js_function(src, "readoutHtml") + """
drawPanel(canvas, { t: [0, 0.02, 0.04], lines: [{ label: "j1", y: [0.1, -0.1, 0.05] }],
                    range: [-1.1, 1.1], limits: [-1, 1] });
const rows = readoutHtml([{ label: "j1 (39 N m)", now: -0.25, peak: 0.5 }, { label: "j2", now: null, peak: null }]);
console.log(JSON.stringify({ calls, rows }));
"""
    assert shutil.which("node"), "node is needed to run the page's drawPanel (make test installs Debian's nodejs)"
    out = subprocess.run(["node", "-e", harness], capture_output=True, text=True, timeout=60, check=True)
    res = json.loads(out.stdout)
    H, lo, hi = 150, -1.1, 1.1

    def row(y):
        return H - 12 - (H - 26) * (y - lo) / (hi - lo)

    red = [c for c in res["calls"] if c[3] == "#d00" and c[4] > 0]
    assert sorted({round(c[2], 6) for c in red}) == sorted({round(row(1.0), 6), round(row(-1.0), 6)})
    data = [c for c in res["calls"] if c[3] == "#1f77b4"]
    assert [round(c[2], 6) for c in data] == [round(row(y), 6) for y in (0.1, -0.1, 0.05)]
    assert "-25 %" in res["rows"] and "50 %" in res["rows"] and "<td>-</td>" in res["rows"]
