"""deploy/: every file parses, every `wmm` command and flag it names exists (parsed by the
command's own parser, nothing run), every zenoh config loads in zenoh, and the lock file
pins what pyproject.toml asks for, at the versions this venv has (so CI tests the lock)."""

from __future__ import annotations

import argparse
import configparser
import json
import re
import shlex
import signal
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
import yaml
import zenoh
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from services import cli

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
UNITS = sorted(DEPLOY.glob("*.service"))
ZENOH_CONFIGS = sorted(DEPLOY.glob("*.json5")) + sorted((DEPLOY / "secure").glob("*.json5"))
LOCK = DEPLOY / "requirements.lock"


class _Parsed(Exception):
    pass


def check_wmm_argv(argv: list[str], monkeypatch) -> argparse.Namespace:
    """Parse `wmm <argv>` with the command's own parser; stop right after parsing."""
    assert argv, "no wmm command"
    name = argv[0]
    assert name in cli.COMMANDS or name == "bench", f"wmm {name}: no such command (services/cli.py COMMANDS)"
    real = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise _Parsed(real(self, args, namespace))

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    try:
        try:
            cli.main(argv)
        except _Parsed as p:
            return p.args[0]
        except SystemExit as e:
            pytest.fail(f"wmm {shlex.join(argv)}: flags refused (exit {e.code})")
        pytest.fail(f"wmm {shlex.join(argv)}: did not parse its arguments")
    finally:
        monkeypatch.setattr(argparse.ArgumentParser, "parse_args", real)
        for s, h in saved.items():
            signal.signal(s, h)


def wmm_commands_in_shell(text: str) -> list[list[str]]:
    """Every `wmm ...` invocation of a shell command line (split at ; && || | !)."""
    lex = shlex.shlex(text.replace("$$", "$"), posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    out, words = [], []
    for tok in [*lex, ";"]:
        if tok and set(tok) <= set(";&|!()<>"):
            if words and Path(words[0]).name == "wmm":
                out.append([w for w in words[1:] if not w.startswith(("2>", ">")) and not w.isdigit()])
            words = []
        else:
            words.append(tok)
    return out


def local_config(path: str) -> Path:
    """A config file a deployment names: deploy/... as is, /etc/wmm/<name> is a copy of deploy/<name>."""
    p = Path(path)
    return ROOT / p if not p.is_absolute() else DEPLOY / p.name


def check_configs_named(ns: argparse.Namespace) -> None:
    for attr in ("zenoh_config", "config"):
        path = getattr(ns, attr, None)
        if path:
            f = local_config(path)
            assert f.exists(), f"{path}: no such file in deploy/"
            zenoh.Config.from_file(str(f))


@pytest.mark.parametrize("path", ZENOH_CONFIGS, ids=lambda p: str(p.relative_to(DEPLOY)))
def test_zenoh_config_loads(path):
    c = zenoh.Config.from_file(str(path))
    assert json.loads(c.get_json("mode")) in ("peer", "client", "router")
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False


def test_the_three_kinds_of_config_exist():
    names = {p.name for p in ZENOH_CONFIGS}
    assert {"zenoh-peer-loopback.json5", "zenoh-router.json5", "zenoh-client.json5",
            "zenoh-router-secure.json5"} <= names


def test_compose_services_commands_and_health_checks(monkeypatch):
    doc = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    services = doc["services"]
    assert set(services) == {"router", "plant", "platform", "arm", "admittance", "dashboard"}
    for name, svc in services.items():
        assert svc["build"]["dockerfile"] == "deploy/Containerfile"
        assert (DEPLOY / svc["build"]["context"]).resolve() == ROOT.resolve()
        ns = check_wmm_argv(list(svc["command"]), monkeypatch)
        check_configs_named(ns)
        test = svc["healthcheck"]["test"]
        assert test[0] == "CMD-SHELL"
        health = wmm_commands_in_shell(test[1])
        assert health and all(h[0] == "status" for h in health), (name, test)
        for h in health:
            check_wmm_argv(h, monkeypatch)
        if name != "router":
            assert svc["depends_on"]["router"]["condition"] == "service_healthy"
            if name != "dashboard":
                assert f"'\"{name}\"'" in test[1], f"{name}: its health check must look for its own node"
    assert services["router"]["command"][:1] == ["router"]


def test_containerfile_installs_the_lock_then_the_project():
    text = (DEPLOY / "Containerfile").read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert lines[0].startswith("FROM python:3.11")
    runs = [ln for ln in lines if ln.startswith("RUN ")]
    lock_i = next(i for i, r in enumerate(runs) if "pip install -r deploy/requirements.lock" in r)
    proj_i = next(i for i, r in enumerate(runs) if "pip install --no-deps ." in r)
    assert lock_i < proj_i
    assert 'ENTRYPOINT ["wmm"]' in lines
    for ln in lines:
        if ln.startswith("COPY "):
            src = ln.split()[1]
            assert (ROOT / src).exists(), src
    assert "--python-version 3.11" in LOCK.read_text()  # the lock is made for the image's python
    assert ".venv/" in (ROOT / ".dockerignore").read_text().split()  # COPY . . never takes a local venv


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_systemd_unit_parses_and_names_real_commands(unit, monkeypatch):
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # systemd keys are case sensitive
    cp.read_string(unit.read_text())
    assert {"Unit", "Service", "Install"} <= set(cp.sections())
    argv = shlex.split(cp["Service"]["ExecStart"])
    assert argv[0] == "/opt/wmm/.venv/bin/wmm", argv[0]
    check_configs_named(check_wmm_argv(argv[1:], monkeypatch))
    for dep in re.findall(r"(wmm-[\w-]+\.service)", cp["Unit"].get("Requires", "")):
        assert (DEPLOY / dep).exists(), dep


def test_robot_units_exist():
    assert {"wmm-router.service", "wmm-plant.service", "wmm-controllers.service",
            "wmm-dashboard.service"} <= {u.name for u in UNITS}


# --- the lock file ---------------------------------------------------------------------
def _lock() -> dict[str, str]:
    pins = {}
    for ln in LOCK.read_text().splitlines():
        ln = ln.split("#", 1)[0].strip()
        if ln:
            name, _, ver = ln.partition("==")
            assert ver and ";" not in ver, f"not a plain pin: {ln!r}"
            pins[canonicalize_name(name)] = ver.split()[0]
    return pins


def _project_requirements() -> list[Requirement]:
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return [Requirement(r) for r in doc["project"]["dependencies"]]


def test_lock_pins_every_dependency_within_its_range():
    pins = _lock()
    for r in _project_requirements():
        name = canonicalize_name(r.name)
        assert name in pins, f"{r.name} (pyproject.toml) is not in {LOCK.name}: regenerate it (deploy/README.md)"
        assert r.specifier.contains(pins[name], prereleases=True), f"{r.name}=={pins[name]} outside {r.specifier}"


def test_venv_has_the_locked_versions():
    """The whole runtime closure of pyproject's dependencies, as installed here, equals the
    lock: the tests ran with the versions a deployment gets (make installs with the lock as
    constraints)."""
    pins, env = _lock(), default_environment()
    todo, seen, wrong = list(_project_requirements()), set(), []
    while todo:
        r = todo.pop()
        name = canonicalize_name(r.name)
        if name in seen or (r.marker is not None and not r.marker.evaluate(dict(env, extra=""))):
            continue
        seen.add(name)
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            wrong.append(f"{name}: not installed")
            continue
        if pins.get(name) != have:
            wrong.append(f"{name}: installed {have}, locked {pins.get(name)}")
        todo += [Requirement(x) for x in metadata.requires(name) or []]
    assert not wrong, "venv differs from deploy/requirements.lock: " + "; ".join(sorted(wrong))
    assert len(seen) > 20
