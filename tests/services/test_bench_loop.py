"""`wmm bench loop --json`: one JSON line with its existing keys, plus the CPU each process
spends per tick in the steady state (cpu_ms_per_tick, docs/performance.md)."""

from __future__ import annotations

import json
import os

import pytest

from benchmarks.loop import _cpu_table, bench_loop, proc_cpu_s

LOCKSTEP_KEYS = {"ticks_per_s", "rt_factor", "hop_latency_us", "ticks", "processes", "topology"}
SEPARATE_KEYS = LOCKSTEP_KEYS | {"ticks_per_s_incl_warmup", "messages_per_tick", "hop_us_per_stream", "step_us",
                                 "callback_us", "bad_messages", "mode", "schedule"}


def _run(capsys, *argv: str) -> dict:
    rc = bench_loop(["--json", *argv])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1, lines
    res = json.loads(lines[0])
    assert rc == 0, res
    return res


def _sane(cpu: dict, parts: set[str]) -> None:
    assert set(cpu) == parts | {"total"}, cpu
    assert all(cpu[p] > 0 for p in parts), cpu
    assert cpu["total"] == pytest.approx(sum(cpu[p] for p in parts), abs=1e-3)


def test_cpu_table_total_is_the_sum_or_unknown():
    assert _cpu_table({"a": 0.12345, "b": 0.5})["total"] == pytest.approx(0.6235)
    assert _cpu_table({"a": 0.1, "b": None})["total"] is None


def test_proc_cpu_reads_this_process():
    c = proc_cpu_s(os.getpid())
    assert c is not None and c > 0
    assert proc_cpu_s(2**22 + 12345) is None  # above pid_max: no such process


@pytest.mark.cpu
def test_inprocess_reports_cpu_and_node_steps_per_tick(capsys):
    res = _run(capsys, "--mode", "lockstep", "--topology", "inprocess", "--duration", "0.4")
    assert LOCKSTEP_KEYS <= set(res), res
    assert res["ticks"] == 400 and res["cpu_window_ticks"] == 300
    _sane(res["cpu_ms_per_tick"], {"inprocess"})
    steps = res["step_ms_per_tick"]
    assert set(steps) == {"plant", "arm", "platform", "admittance"} and all(v > 0 for v in steps.values())
    # The nodes' steps are timed on the wall clock, one after the other on the loop's thread:
    # over the window they fit in the run's wall time (a bound that holds on a loaded host, where
    # a comparison with CPU time does not: 4.7 ms of steps per 1.0 ms of CPU at load 10).
    wall_ms_per_tick = 1e3 / res["ticks_per_s"] * res["ticks"] / res["cpu_window_ticks"]
    assert sum(steps.values()) <= wall_ms_per_tick * 1.001, (steps, wall_ms_per_tick)


@pytest.mark.slow
@pytest.mark.realtime
def test_separate_processes_report_cpu_per_process(capsys):
    res = _run(capsys, "--mode", "lockstep", "--topology", "separate", "--duration", "3")
    assert SEPARATE_KEYS <= set(res), res
    assert "cpu_error" not in res, res["cpu_error"]
    assert res["cpu_window_ticks"] > 1000, res
    _sane(res["cpu_ms_per_tick"], {"plant", "arm", "platform", "admittance"})


def test_budget_sorts_a_stack_by_its_innermost_node_and_known_frame(tmp_path):
    from benchmarks.budget import classify, read_raw, table

    root = "run_lockstep (services/inprocess.py:98);Router.drain (services/routing.py:69)"
    arm = root + ";Node.run (services/nodes/base.py:139);ArmNode.step (services/nodes/arm.py:48)"
    law = arm + ";ArmController.step (vdc_core/controllers.py:102);_all (numpy/_core/_methods.py:64)"
    assert classify(law) == ("arm", "law")  # numpy under the law is the law's
    assert classify(root + ";decode (services/messages.py:380)") == ("runtime", "encode_decode")
    assert classify(arm + ";Message.make (services/messages.py:110)") == ("arm", "message_make")
    raw = tmp_path / "p.raw"
    raw.write_text(f"{law} 3\n{root};decode (services/messages.py:380) 1\n")
    t = table(read_raw(str(raw)), ms_per_sample=0.25)
    assert t["node_shares"] == {"arm": 75.0, "runtime": 25.0}
    assert t["ms_per_tick"]["arm"]["law"] == 0.75


def test_ab_before_tree_takes_the_named_files_from_the_base_revision():
    import shutil
    import subprocess

    from benchmarks.ab import ROOT, before_tree

    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    path = "benchmarks/loop.py"
    tree, paths = before_tree("HEAD", [path])
    try:
        assert paths == [path]
        head = subprocess.run(["git", "show", f"HEAD:{path}"], cwd=ROOT, capture_output=True, text=True).stdout
        assert (tree / path).read_text() == head
        assert (tree / "plant_sim" / "plant.py").exists() and not (tree / ".git").exists()
    finally:
        shutil.rmtree(tree.parent, ignore_errors=True)


def test_thread_cpu_names_this_process_threads():
    from benchmarks.budget import thread_cpu_s

    c = thread_cpu_s(os.getpid())
    assert any(k.endswith(" user") for k in c) and sum(c.values()) > 0
    assert thread_cpu_s(2**22 + 12345) == {}


def test_ab_loads_a_plant_revision_as_its_own_module():
    from benchmarks.ab import _MODS, _plant_module
    from plant_sim import plant as shipped

    m = _plant_module("WORKTREE")
    try:
        assert m is not shipped and m.Plant is not shipped.Plant and m.SUBSTEPS == shipped.SUBSTEPS
    finally:
        import shutil

        for d in _MODS:
            shutil.rmtree(d, ignore_errors=True)
        _MODS.clear()
