"""One CLI (issue 27): every flag of every command has help text; a flag name means one
thing across commands (`--out` a file, `--out-dir` a folder, `--record FILE` with the format
named by its suffix, `--mode` lockstep / realtime, `--http-port`, `--cpu-priority`); the old
names still work, hidden, with one warning line."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from services import cli
from services.launch import free_port_base

from .conftest import ROOT, unique_robot

WMM = [sys.executable, "-m", "services.cli"]


class _Parsed(Exception):
    pass


def _parser_of(target: str) -> argparse.ArgumentParser:
    """The parser a command builds: its entry point is called and stopped at parse_args."""
    mod, fn = target.split(":")
    entry = getattr(importlib.import_module(mod), fn)
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    orig = argparse.ArgumentParser.parse_args

    def grab(self, *a, **k):
        raise _Parsed(self)

    argparse.ArgumentParser.parse_args = grab
    try:
        entry([])
    except _Parsed as e:
        return e.args[0]
    finally:
        argparse.ArgumentParser.parse_args = orig
        for s, h in saved.items():  # `wmm service` installs its handlers before parsing
            signal.signal(s, h)
    raise AssertionError(f"{target} returned without parsing its flags")


def _every_parser() -> dict[str, argparse.ArgumentParser]:
    targets = {name: t for name, (t, _) in cli.COMMANDS.items()}
    targets.update({f"bench {name}": t for name, (t, _) in cli.BENCHES.items()})
    targets["service dashboard"] = cli.DASHBOARD
    return {name: _parser_of(t) for name, t in targets.items()}


def _actions(p: argparse.ArgumentParser):
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sp in a.choices.values():
                yield from _actions(sp)
        elif not isinstance(a, argparse._HelpAction):
            yield p.prog, a


@pytest.fixture(scope="module")
def parsers() -> dict[str, argparse.ArgumentParser]:
    return _every_parser()


def test_every_command_is_walked(parsers):
    assert set(parsers) == {*cli.COMMANDS, *(f"bench {b}" for b in cli.BENCHES), "service dashboard"}
    assert any(prog == "wmm bridge check" for p in parsers.values() for prog, _ in _actions(p))  # sub-commands too


def test_every_flag_has_help(parsers):
    missing = [f"{prog} {'/'.join(a.option_strings) or a.dest}" for p in parsers.values()
               for prog, a in _actions(p) if not a.help]
    assert missing == []


def test_hidden_flags_are_only_the_deprecated_names(parsers):
    hidden = sorted({(prog, s) for p in parsers.values() for prog, a in _actions(p) if a.help == argparse.SUPPRESS
                     for s in a.option_strings})
    assert hidden == [("wmm bench loop", "--nice"), ("wmm experiment", "--out"), ("wmm report", "--out"),
                      ("wmm service", "--nice"), ("wmm sim", "--mode"), ("wmm up", "--dashboard-port")]


def test_one_meaning_per_flag_name(parsers):
    flags: dict[str, list[tuple[str, argparse.Action]]] = {}
    for p in parsers.values():
        for prog, a in _actions(p):
            if a.help != argparse.SUPPRESS:
                for s in a.option_strings:
                    flags.setdefault(s, []).append((prog, a))
    for prog, a in flags["--mode"]:  # the nodes' mode, nothing else
        assert set(a.choices) <= {"auto", "lockstep", "realtime"}, prog
    for prog, a in flags["--out"]:  # a file
        assert not any(w in a.help.lower() for w in ("folder", "director")), (prog, a.help)
    for prog, a in flags["--out-dir"]:
        assert "folder" in a.help, prog
    assert {prog for prog, _ in flags["--out-dir"]} == {"wmm experiment", "wmm report"}
    assert "--dashboard-port" not in flags and "--nice" not in flags
    assert {prog for prog, _ in flags["--http-port"]} == {"wmm up", "wmm service dashboard"}
    assert {prog for prog, _ in flags["--cpu-priority"]} == {"wmm service", "wmm service dashboard", "wmm bench loop"}
    for prog, a in flags["--record"]:  # a file, its format named by the suffix
        assert a.metavar and a.metavar.startswith("FILE"), prog


@pytest.mark.parametrize("command, old, value, dest, new_value", [
    ("service", ["all", "--nice"], "5", "cpu_priority", "5"),
    ("up", ["--dashboard-port"], "9100", "http_port", 9100),
    ("experiment", ["joint", "--out"], "D", "out_dir", "D"),
    ("report", ["--out"], "D", "out_dir", "D"),
    ("sim", ["--mode"], "open", "joints", "open"),
    ("bench loop", ["--nice"], "3", "cpu_priority", 3),
])
def test_an_old_name_still_works_with_one_warning(parsers, capsys, command, old, value, dest, new_value):
    p = parsers[command]
    args = p.parse_args([*old, value, old[-1], value])  # given twice: still one warning
    assert getattr(args, dest) == new_value
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and f"{old[-1]} is deprecated, use --{dest.replace('_', '-')}" in err[0], err
    assert old[-1] not in p.format_help().split()  # hidden


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    return lines[0]


@pytest.mark.parametrize("argv, says", [
    (["experiment", "joint", "--duration", "0.1", "--record", "{tmp}/run.npz"], "FILE.mcap"),
    (["service", "plant", "--record", "{tmp}/run.mcap"], "wmm up --record FILE.mcap"),
    (["up", "--no-dashboard", "--record", "{tmp}"], "a directory"),
    # the plant would wait for a recorder that cannot open its file
    (["up", "--no-dashboard", "--record", "{tmp}/no/run.mcap"], "no directory"),
    (["experiment", "joint", "--duration", "0.1", "--record", "{tmp}/no/run.mcap"], "no directory"),
    (["up", "--no-dashboard", "--record", "{tmp}/run.json"], "FILE.mcap: every message"),
    (["up", "--no-dashboard", "--without", "plant", "--record", "{tmp}/run.npz"], "need the plant"),
])
def test_record_takes_a_file_whose_suffix_names_the_format(tmp_path, argv, says):
    argv = [x.replace("{tmp}", str(tmp_path)) for x in argv] + (["--robot", unique_robot()] if argv[0] != "experiment"
                                                                 else [])
    r = subprocess.run(WMM + argv, cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert says in _one_line(r)
    assert list(tmp_path.iterdir()) == []  # refused before anything was written


def test_report_still_needs_its_folder():
    r = subprocess.run(WMM + ["report"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "--out-dir" in _one_line(r)


def test_up_record_mcap_records_every_message_of_the_set(tmp_path):
    from record_replay.record import read_mcap
    from services.messages import PlantState, decode

    out = tmp_path / "run.mcap"
    robot = unique_robot()
    # the plant's state 0 waits for the recorder (wmm record --ready-after, the plant's --expect)
    # 0.5 s (was 1 s): the assertions read every tick of the run, whatever its length
    r = subprocess.run(WMM + ["up", "--no-dashboard", "--quiet", "--duration", "0.5", "--robot", robot,
                              "--port-base", str(free_port_base(4)), "--pid-file", str(tmp_path / "up.json"),
                              "--record", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    ticks: dict[str, list[int]] = {}
    for m in read_mcap(str(out)):
        ticks.setdefault(m.topic.split("/", 2)[-1], []).append(m)
    states = sorted({decode(m.data, PlantState).tick for m in ticks.get("plant/state", [])})
    # every state of the 0.5 s lockstep run from state 0 to its last tick, and the controllers' answers
    assert states == list(range(0, 501)), (states[:3], states[-3:], len(states))
    assert len(ticks["cmd/arm/torque"]) >= 500, {k: len(v) for k, v in ticks.items()}
    assert {"cmd/wheels/velocity", "sim/truth"} <= set(ticks)


@pytest.mark.parametrize("restart", [[], ["--no-restart"]], ids=["supervised", "no-restart"])
def test_up_record_stops_the_set_when_its_recorder_dies(tmp_path, restart):
    """A recorder killed while the set runs (here: before the plant's state 0, which waits
    for it) is not restarted, since it would overwrite its file: `wmm up` says so in one line
    and stops the set with exit 1, instead of running unrecorded or waiting for ever."""
    import json
    import time

    pid_file = tmp_path / "up.json"
    proc = subprocess.Popen(WMM + ["up", "--no-dashboard", "--quiet", "--duration", "60", "--robot", unique_robot(),
                                   "--port-base", str(free_port_base(4)), "--pid-file", str(pid_file),
                                   "--record", str(tmp_path / "run.mcap"), *restart],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own group: a failed test stops the set it started
    try:
        deadline, rec_pid = time.monotonic() + 60, None
        while rec_pid is None and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
            try:
                kids = json.loads(pid_file.read_text())["children"]
            except (OSError, ValueError, KeyError):
                continue
            rec_pid = next((c["pid"] for c in kids if c["nodes"] == ["record"]), None)
        assert rec_pid is not None, proc.poll()
        os.kill(rec_pid, signal.SIGKILL)  # our own child's child: its pid from our own `wmm up`
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:  # the set's nodes hold the pipes too: stop the whole group
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=10)
    assert proc.returncode == 1, err[-2000:]
    said = f"the recorder exited with {-signal.SIGKILL}: {tmp_path / 'run.mcap'} ends here; stopping"
    assert said in err, err[-2000:]
    assert not pid_file.exists()


def test_up_record_npz_is_the_plants_states(tmp_path):
    import numpy as np

    out = tmp_path / "states.npz"
    r = subprocess.run(WMM + ["up", "--no-dashboard", "--quiet", "--duration", "0.5", "--robot", unique_robot(),
                              "--port-base", str(free_port_base(4)), "--pid-file", str(tmp_path / "up.json"),
                              "--record", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    with np.load(out) as z:
        assert len(z[next(iter(z.files))]) >= 500  # one row per tick of 0.5 s
    assert Path(out).stat().st_size > 0


def test_docs_cli_table_names_every_command_of_each_flag(parsers):
    """docs/cli.md, "One name, one meaning": each row lists exactly the commands that take it."""
    import re

    text = (ROOT / "docs" / "cli.md").read_text()
    section = text.split("## One name, one meaning", 1)[1].split("\n## ", 1)[0]
    progs = {prog for p in parsers.values() for prog, _ in _actions(p)}
    checked = 0
    for row in section.splitlines():
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        m = re.match(r"`(--[a-z-]+)", cells[0]) if len(cells) == 3 else None
        if not m or m.group(1) == "--joints":
            continue
        flag = m.group(1)
        listed = {f"wmm {w}" for w in re.findall(r"`([a-z][a-z -]*[a-z])`", cells[2])} & progs
        takes = {prog for p in parsers.values() for prog, a in _actions(p)
                 if flag in a.option_strings and a.help != argparse.SUPPRESS}
        assert listed == takes, (flag, listed ^ takes)
        checked += 1
    assert checked == 6
