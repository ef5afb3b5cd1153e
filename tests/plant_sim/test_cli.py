"""The `wmm sim` and `wmm bench plant` entry points run and report."""

from __future__ import annotations

import json

from benchmarks.plant import bench_plant
from plant_sim.cli import sim_main
from plant_sim.scenario import SCENARIO_DIR


def test_sim_runs_a_scenario(capsys):
    assert sim_main(["--scenario", str(SCENARIO_DIR / "payload.toml"), "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out and "200 ticks" in out


def test_sim_rejects_a_bad_scenario(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("duraton = 1\n")
    assert sim_main(["--scenario", str(bad)]) == 2
    assert "duraton" in capsys.readouterr().err


def test_bench_prints_one_json_line(capsys):
    assert bench_plant(["--json", "--scale", "0.02"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    res = json.loads(lines[0])
    for wheels in ("ideal", "rollers"):
        assert res[wheels]["step_us"]["p50"] > 0 and res[wheels]["rt_factor"] > 0
