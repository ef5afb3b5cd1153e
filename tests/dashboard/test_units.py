"""Fast tests of the dashboard's pure parts: panels, estimates, VPF per cut, gain files,
CLI/token rules, and the REST routes over a stand-in hub (no zenoh)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from dashboard import gainfile
from dashboard.api import make_app
from dashboard.app import is_loopback, parse
from dashboard.series import History, cut_vpf, estimates, panels
from services.messages import GainsAck


def _hist(samples: list[dict]) -> History:
    h = History(capacity=50)
    for i, s in enumerate(samples):
        h.append(0.02 * i, {k: np.atleast_1d(np.asarray(v, float)) for k, v in s.items()})
    return h


def test_panels_group_todays_and_prefixed_names():
    h = _hist([{"vpf_B": np.arange(7.0), "vpf/Pp": 1.0, "nu/arm": 2.0, "vs_margin/arm": 0.5, "e_q": [1, 2],
                "step_us": 30.0, "tau": np.zeros(3), "theta_hat": [1.0], "theta_lower": [0.0],
                "theta_upper": [2.0]}] * 3)
    kinds = {p["kind"]: p for p in panels("arm", h, every=1)}
    assert set(kinds) == {"vpf", "nu", "vs_margin", "error", "timing", "other"}
    assert {ln["label"] for ln in kinds["vpf"]["lines"]} == {f"vpf_B[{i}]" for i in range(7)} | {"vpf/Pp"}
    assert len(kinds["vpf"]["t"]) == 3 and all(len(ln["y"]) == 3 for ln in kinds["vpf"]["lines"])
    assert not kinds["vs_margin"]["red"]
    assert all("theta" not in ln["label"] for p in kinds.values() for ln in p["lines"])


def test_a_name_that_starts_later_holds_the_newest_samples():
    h = History(capacity=4)
    for i in range(6):  # "late" appears at the 4th sample; the ring keeps the newest 4
        h.append(0.1 * i, {"e_q": np.array([float(i)]), **({"e_late": np.array([10.0 + i])} if i >= 3 else {})})
    (p,) = panels("arm", h, every=1)
    np.testing.assert_allclose(p["t"], [0.2, 0.3, 0.4, 0.5])
    y = {ln["label"]: ln["y"] for ln in p["lines"]}
    np.testing.assert_allclose(y["e_q"], [2, 3, 4, 5])
    np.testing.assert_allclose(y["e_late"], [13, 14, 15])  # its samples end at t[-1]
    t, _ = h.series(every=2)
    np.testing.assert_allclose(t, [0.3, 0.5])  # decimation keeps the newest sample


def test_margin_panel_is_red_only_while_violated():
    h = _hist([{"vs_margin/platform": 0.1}, {"vs_margin/platform": -0.2}])
    assert panels("platform", h, every=1)[0]["red"]
    h.append(1.0, {"vs_margin/platform": np.array([0.3])})
    assert not panels("platform", h, every=1)[0]["red"]


def test_wide_arrays_are_drawn_as_their_norm():
    h = _hist([{"theta_like": np.full(20, 2.0)}])
    (p,) = panels("arm", h, every=1)
    assert p["lines"][0]["label"] == "|theta_like|" and np.isclose(p["lines"][0]["y"][0], np.sqrt(20) * 2)


def test_estimates_flag_pinned_with_both_naming_schemes():
    latest = {"theta_hat": np.array([0.0, 0.5, 1.0]), "theta_lower": np.zeros(3), "theta_upper": np.ones(3),
              "theta_hat/links": np.array([0.2, 0.3]), "theta_lo/links": np.zeros(2),
              "theta_hi/links": np.ones(2), "pinned/links": np.array([0.0, 1.0])}
    a, b = estimates("arm", latest)
    assert a.group == "theta_hat" and a.pinned.tolist() == [True, False, True]
    assert b.group == "links" and b.pinned.tolist() == [False, True]  # the node's own flag wins
    assert estimates("arm", {"theta_hat": np.ones(2)}) == []  # no bounds, nothing to compare


def test_cut_vpf_maps_names_to_scene_frames():
    v = cut_vpf({"arm": {"vpf_B": np.arange(1.0, 8.0), "vpf_Pp": np.array([-1.0]), "vpf_TEE": np.array([2.0])},
                 "platform": {"vpf_Pc": np.array([3.0]), "vpf/A1": np.array([-4.0])}})
    assert v == {**{f"B{i}": float(i) for i in range(1, 8)}, "Pp": -1.0, "EE": 2.0, "Pc": 3.0, "A1": -4.0}


def test_gain_file_round_trips_and_reads_scenario_tables():
    sets = {"arm": {"k_vphi": [100.0, 200.0], "rho_ee": 0.05}, "admittance": {"damping": 3.0}}
    assert gainfile.loads(gainfile.dumps(sets)) == sets
    scenario = 'name = "x"\n[trajectory]\nname = "ee"\n[gains]\narm = { rho_ee = 0.05 }\n'
    assert gainfile.loads(scenario) == {"arm": {"rho_ee": 0.05}}
    with pytest.raises(ValueError, match="no \\[gains\\]"):
        gainfile.loads('name = "x"\n')
    with pytest.raises(ValueError, match="not finite"):
        gainfile.dumps({"arm": {"k": float("nan")}})


def test_token_is_generated_off_loopback_only(monkeypatch):
    monkeypatch.delenv("WMM_DASHBOARD_TOKEN", raising=False)
    assert parse([]).token is None and parse([]).host == "127.0.0.1"
    assert parse([]).session.connect == ("tcp/127.0.0.1:7447",)
    assert parse([]).session.listen == ("tcp/127.0.0.1:0",)
    secured = parse(["--zenoh-config", "deploy/secure/client-dashboard.json5", "--zenoh-mode", "client"]).session
    assert secured.config_file and secured.mode == "client" and secured.connect == () and secured.listen == ()
    assert len(parse(["--host", "0.0.0.0"]).token) > 16
    monkeypatch.setenv("WMM_DASHBOARD_TOKEN", "s3cret")
    assert parse(["--host", "0.0.0.0"]).token == "s3cret"
    assert is_loopback("localhost") and is_loopback("::1") and not is_loopback("192.168.1.4")


class FakeHub:
    """A stand-in for dashboard.state.Hub: one node 'arm' with gain k in [0, 10]."""

    robot = "fake"

    def __init__(self) -> None:
        self.active = {"k": 1.0}
        self.sent: list[tuple[str, str]] = []
        self.history, self.stats, self.gain_log = {}, {}, []
        self.rate_limited = False

    def get_gains(self, node, timeout=1.0):
        return dict(self.active) if node == "arm" else None

    def put_gains(self, node, gains, origin):
        if self.rate_limited:
            return GainsAck(tick=0, t=0.0, node=node, ok=False, error="rate limited: at most 10 updates/s",
                            gains=dict(self.active))
        if node != "arm":
            return None
        v = gains.get("k")
        if v is None or v < 0:
            return GainsAck(tick=0, t=0.0, node=node, ok=False, error=f"gain 'k' = {v} is below its lower bound 0.0",
                            gains=dict(self.active))
        self.active.update(gains)
        return GainsAck(tick=0, t=0.0, node=node, ok=True, gains=dict(self.active))

    def run(self, command, arg=""):
        self.sent.append((command, arg))

    def state(self):
        return None

    def status(self):
        return {}

    def latest_telemetry(self):
        return {}


def _client(token=None):
    hub = FakeHub()
    return hub, TestClient(make_app(hub, token, 9999, lambda: {"tick": 3}))


def test_cpu_priority_defaults_to_idle_and_refuses_what_it_cannot_mean(monkeypatch):
    monkeypatch.delenv("WMM_DASHBOARD_PRIORITY", raising=False)
    assert parse([]).cpu_priority == "idle"
    assert parse(["--cpu-priority", "normal"]).cpu_priority == "normal"
    assert parse(["--cpu-priority", "19"]).cpu_priority == "19"
    monkeypatch.setenv("WMM_DASHBOARD_PRIORITY", "7")
    assert parse([]).cpu_priority == "7"
    for bad in ("0", "20", "-5", "fast"):
        with pytest.raises(SystemExit):
            parse(["--cpu-priority", bad])


def test_idle_priority_is_sched_idle_for_the_process_and_the_threads_it_starts():
    import subprocess
    import sys

    code = ("import os, threading\n"
            "from dashboard.app import yield_cpu\n"
            "print(yield_cpu('idle'))\n"
            "seen = []\n"
            "t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0))); t.start(); t.join()\n"
            "print(os.sched_getscheduler(0) == os.SCHED_IDLE, seen[0] == os.SCHED_IDLE)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split("\n")[:2] == ["idle (SCHED_IDLE)", "True True"], out.stdout + out.stderr


def test_shared_response_is_built_once_per_max_age_for_every_concurrent_viewer():
    import asyncio
    import gzip
    import json
    import time

    from dashboard.api import _Shared

    builds = []

    def build() -> dict:
        builds.append(time.monotonic())
        time.sleep(0.05)  # a slow build: the viewers that come meanwhile wait for it
        return {"n": len(builds), "y": np.array([1.0, np.nan])}

    shared = _Shared(build, max_age_s=0.3)

    async def viewers(n: int, enc: str) -> list:
        return await asyncio.gather(*(shared.response(enc) for _ in range(n)))

    async def main() -> None:  # one loop, as uvicorn's
        first = await viewers(20, "gzip, deflate")
        assert len(builds) == 1
        assert {r.body for r in first} == {first[0].body} and first[0].headers["content-encoding"] == "gzip"
        assert json.loads(gzip.decompress(first[0].body)) == {"n": 1, "y": [1.0, None]}
        plain = await viewers(5, "")
        assert len(builds) == 1 and "content-encoding" not in plain[0].headers
        assert json.loads(plain[0].body) == {"n": 1, "y": [1.0, None]}
        await asyncio.sleep(0.35)
        assert json.loads((await viewers(5, ""))[0].body)["n"] == 2 and len(builds) == 2

    asyncio.run(main())


def test_rest_gains_accept_reject_and_map_errors():
    hub, c = _client()
    assert c.get("/api/gains/arm").json() == {"k": 1.0}
    assert c.put("/api/gains/arm", json={"k": 2.5}).json() == {"k": 2.5}
    r = c.put("/api/gains/arm", json={"k": -5})
    assert r.status_code == 422 and "lower bound" in r.json()["detail"]
    assert c.get("/api/gains/arm").json() == {"k": 2.5}
    assert c.put("/api/gains/arm", json={"k": "big"}).status_code == 422  # type checked before the node
    assert c.get("/api/gains/nope").status_code == 404
    assert c.put("/api/gains/platform", json={"k": 1}).status_code == 504  # no acknowledgement
    hub.rate_limited = True
    assert c.put("/api/gains/arm", json={"k": 3}).status_code == 429


def test_rest_run_control_and_reference_names():
    hub, c = _client()
    assert c.post("/api/run", json={"command": "start"}).json()["sent"] == "resume"
    assert c.post("/api/run", json={"command": "restart", "arg": "dual1"}).status_code == 200
    assert c.post("/api/run", json={"command": "restart", "arg": "circle"}).status_code == 422
    assert c.post("/api/run", json={"command": "explode"}).status_code == 422
    assert hub.sent == [("resume", ""), ("restart", "dual1")]


def test_writes_need_the_token_when_one_is_set():
    hub, c = _client(token="abc")
    assert c.put("/api/gains/arm", json={"k": 2}).status_code == 401
    assert c.post("/api/run", json={"command": "pause"}).status_code == 401
    assert c.put("/api/gains/arm", json={"k": 2}, headers={"X-WMM-Token": "abc"}).status_code == 200
    assert c.post("/api/run", json={"command": "pause"}, headers={"Authorization": "Bearer abc"}).status_code == 200
    assert c.get("/api/gains/arm").status_code == 200  # reads stay open
    assert hub.sent == [("pause", "")]


def test_landing_page_docs_and_no_cors():
    _, c = _client()
    page = c.get("/")
    assert page.status_code == 200 and "<canvas" in page.text and "viser" in page.text
    assert c.get("/static/dashboard.js").status_code == 200
    assert c.get("/docs").status_code == 200
    assert "/api/gains/{node}" in c.get("/openapi.json").json()["paths"]
    r = c.get("/api/config", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers
    assert r.json()["viser_port"] == 9999 and r.json()["token_required"] is False


def test_gain_file_load_applies_each_table():
    hub, c = _client()
    assert c.post("/api/gains/file", content="[gains.arm]\nk = 4.0\n",
                  headers={"Content-Type": "text/plain"}).json() == {"arm": {"k": 4.0}}
    r = c.post("/api/gains/file", content="[gains.arm]\nk = -1.0\n", headers={"Content-Type": "text/plain"})
    assert r.status_code == 422 and hub.active == {"k": 4.0}
    assert c.post("/api/gains/file", content="[gains.wheelie]\nk = 1\n",
                  headers={"Content-Type": "text/plain"}).status_code == 404
    assert "[gains.arm]" in c.get("/api/gains/file").text


def test_plot_payload_is_strict_json_with_non_finite_values_as_null():
    import json

    from dashboard.api import _json_bytes

    raw = _json_bytes({"a": [1.0, float("nan"), float("inf")], "b": {"age_ms": float("-inf")}, "c": (2, "x")})
    assert json.loads(raw, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}")) == {
        "a": [1.0, None, None], "b": {"age_ms": None}, "c": [2, "x"]}
    # Arrays: 5 significant digits, sample times "t" to 0.1 ms, non-finite as null.
    y = np.array([1.234567e-7, -98765.4321, np.nan, 3.0])
    v = json.loads(_json_bytes({"t": np.array([1234.56789]), "y": y, "ok": np.array([True, False])}))
    assert v["t"] == [1234.5679] and v["ok"] == [True, False]
    assert v["y"][2] is None and v["y"][3] == 3.0
    np.testing.assert_allclose([v["y"][0], v["y"][1]], [1.2346e-7, -98765.0], rtol=0, atol=1e-12)


def test_the_benchs_median_interval_is_the_order_statistics_that_cover_95_percent():
    """median_ci: for 12 pairs the 3rd and 10th smallest (binomial coverage 96.1 %; the 4th
    and 9th cover 85 %); none below 6 pairs; and over draws of a skewed distribution of
    known median the interval holds it about as often as it says."""
    from dashboard.bench_viewers import median_ci

    x = [0.9 + 0.01 * i for i in range(12)][::-1]
    assert median_ci(x) == (x[-3], x[2])
    assert median_ci(x[:5]) is None and median_ci(x[:6]) == (min(x[:6]), max(x[:6]))
    rng = np.random.default_rng(7)
    draws = rng.lognormal(0.0, 0.1, size=(4000, 12))  # median exactly 1
    cover = np.mean([lo <= 1.0 <= hi for lo, hi in map(median_ci, draws.tolist())])
    assert 0.95 <= cover <= 0.975, cover  # 96.1 % exactly, within sampling error
