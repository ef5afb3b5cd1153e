"""The secured zenoh configs (deploy/zenoh-router-secure.json5, deploy/secure/*.json5) at
work: mutual TLS with throwaway certificates, user/password, and the default-deny ACL.

The router and clients are zenoh sessions in this process, on loopback, with the files'
paths to keys and dictionary replaced by the tmp dir's."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import zenoh

from services.ports import free_port_base

from .certs import make_ca, make_cert

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
IDS = ("plant", "platform", "arm", "admittance", "controllers", "dashboard", "operator")


def _port() -> int:
    return free_port_base(1)  # below the ephemeral range, which outgoing connections use


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    ca = make_ca(d, "wmm-ca")
    rogue_ca = make_ca(d, "rogue-ca")
    certs = {"ca": ca, "router": make_cert(d, "router", ca)}
    for i in IDS:
        certs[i] = make_cert(d, i, ca)
    certs["rogue"] = make_cert(d, "rogue", rogue_ca)
    users = d / "users.txt"
    users.write_text("".join(f"{i}:pw-{i}\n" for i in IDS))
    return {"dir": d, "certs": certs, "users": users}


@pytest.fixture(scope="module")
def router(pki):
    port = _port()
    c = zenoh.Config.from_file(str(DEPLOY / "zenoh-router-secure.json5"))
    ca, (cert, key) = pki["certs"]["ca"], pki["certs"]["router"]
    c.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca[0])))
    c.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(cert)))
    c.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(key)))
    c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(pki["users"])))
    s = zenoh.open(c)
    yield port
    s.close()


def _client(pki, port: int, ident: str, password: str | None = None, cert: str | None = None,
            timeout_ms: int = 3000) -> zenoh.Session:
    c = zenoh.Config.from_file(str(DEPLOY / "secure" / f"client-{ident}.json5"))
    crt, key = pki["certs"][cert or ident]
    c.insert_json5("connect/endpoints", json.dumps([f"tls/localhost:{port}"]))
    c.insert_json5("connect/timeout_ms", json.dumps(timeout_ms))
    c.insert_json5("connect/exit_on_failure", "true")
    c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(pki["certs"]["ca"][0])))
    c.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(crt)))
    c.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(key)))
    c.insert_json5("transport/auth/usrpwd/password", json.dumps(password or f"pw-{ident}"))
    return zenoh.open(c)


def _delivered(flows: list[tuple[str, zenoh.Session, zenoh.Session, str]], n: int = 5) -> dict[str, int]:
    """Per flow (name, publisher, subscriber, key): how many of `n` puts reached the
    subscriber. The flows run at once, each with the bounds one alone had: the subscribers
    declared 0.4 s before the puts, then up to 1 s for every flow's n, then 0.1 s for any
    extra. A payload names its flow, so flows on one key at one subscriber count apart."""
    got = {name: 0 for name, *_ in flows}
    subs, lock = [], threading.Lock()  # callbacks come on zenoh's threads

    def count(smp) -> None:
        name = smp.payload.to_bytes().decode().rsplit("/", 1)[0]
        with lock:
            if name in got:
                got[name] += 1

    for sub, key in dict.fromkeys((sub, key) for _, _, sub, key in flows):
        subs.append(sub.declare_subscriber(key, count))
    try:
        time.sleep(0.4)  # the declarations reach the router
        for name, pub, _, key in flows:
            for i in range(n):
                pub.put(key, f"{name}/m{i}".encode())
        deadline = time.monotonic() + 1.0
        while any(v < n for v in got.values()) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.1)
        with lock:
            return dict(got)
    finally:
        for s in subs:
            s.undeclare()


def test_every_secure_config_loads():
    for p in [DEPLOY / "zenoh-router-secure.json5", *sorted((DEPLOY / "secure").glob("*.json5"))]:
        c = zenoh.Config.from_file(str(p))
        assert json.loads(c.get_json("transport/link/protocols")) == ["tls"], p
    ids = {p.stem.removeprefix("client-") for p in (DEPLOY / "secure").glob("client-*.json5")}
    assert ids == set(IDS)


@pytest.mark.slow
def test_acl_own_keys_only_dashboard_writes_gains_and_run(pki, router):
    op = _client(pki, router, "operator")
    arm = _client(pki, router, "arm")
    dash = _client(pki, router, "dashboard")
    plant = _client(pki, router, "plant")
    try:
        got = _delivered([(f"{who}>{key}", pub, sub, key) for who, pub, sub, key in [
            ("plant", plant, op, "wmm/r/ctl/run"), ("plant", plant, op, "wmm/r/cmd/arm/torque"),
            ("arm", arm, op, "wmm/r/cmd/arm/torque"), ("arm", arm, op, "wmm/r/plant/state"),
            ("arm", arm, op, "wmm/r/ctl/run"), ("arm", arm, op, "wmm/r/config/platform/gains"),
            ("dash", dash, op, "wmm/r/ctl/run"), ("dash", dash, op, "wmm/r/config/arm/gains"),
            ("dash", dash, op, "wmm/r/cmd/arm/torque"), ("op", op, arm, "wmm/r/telemetry/arm")]])
        assert got["plant>wmm/r/ctl/run"] == 5, got  # the plant announces its safe stop there
        assert got["plant>wmm/r/cmd/arm/torque"] == 0, got
        assert got["arm>wmm/r/cmd/arm/torque"] == 5, got  # its own stream
        assert got["arm>wmm/r/plant/state"] == 0, got  # another node's stream: dropped
        assert got["arm>wmm/r/ctl/run"] == 0, got  # run control: the dashboard only
        assert got["arm>wmm/r/config/platform/gains"] == 0, got
        assert got["dash>wmm/r/ctl/run"] == 5, got
        assert got["dash>wmm/r/config/arm/gains"] == 5, got
        assert got["dash>wmm/r/cmd/arm/torque"] == 0, got
        assert got["op>wmm/r/telemetry/arm"] == 0, got  # the operator is read only
    finally:
        for s in (op, arm, dash, plant):
            s.close()


# A refused client retries until its connect timeout: 1.5 s here (was 3 s), and the same
# client with the right credentials joins within that bound first, so the refusal is the
# credentials', not a slow handshake's.
REFUSAL_TIMEOUT_MS = 1500


@pytest.mark.slow
def test_wrong_password_is_refused(pki, router):
    _client(pki, router, "arm", timeout_ms=REFUSAL_TIMEOUT_MS).close()
    with pytest.raises(zenoh.ZError):
        _client(pki, router, "arm", password="not-the-password", timeout_ms=REFUSAL_TIMEOUT_MS).close()


@pytest.mark.slow
def test_certificate_of_another_ca_is_refused(pki, router):
    _client(pki, router, "arm", timeout_ms=REFUSAL_TIMEOUT_MS).close()
    with pytest.raises(zenoh.ZError):
        _client(pki, router, "arm", cert="rogue", timeout_ms=REFUSAL_TIMEOUT_MS).close()


@pytest.mark.slow
def test_dashboard_joins_the_secured_router_with_its_config_and_sends_run_control(pki, router, tmp_path):
    """`wmm service dashboard --zenoh-config` with the shipped client-dashboard.json5 (only
    its paths, address and password filled in, as an install does) reaches the router, and
    its REST run control arrives at another identity's subscriber."""
    import os
    import signal
    import subprocess
    import sys
    import urllib.request

    from services.ports import free_port_base

    text = (DEPLOY / "secure" / "client-dashboard.json5").read_text()
    certs = pki["certs"]
    for old, new in (("/etc/wmm/tls/ca.pem", certs["ca"][0]), ("/etc/wmm/tls/dashboard.pem", certs["dashboard"][0]),
                     ("/etc/wmm/tls/dashboard.key", certs["dashboard"][1]), ("CHANGE-ME", "pw-dashboard"),
                     ("tls/router:7447", f"tls/localhost:{router}")):
        assert old in text, old
        text = text.replace(old, str(new))
    conf = tmp_path / "client-dashboard.json5"
    conf.write_text(text)
    http = free_port_base(2)
    op = _client(pki, router, "operator")
    got: list[bytes] = []
    sub = op.declare_subscriber("wmm/sec/ctl/run", lambda smp: got.append(smp.payload.to_bytes()))
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "service", "dashboard", "--robot", "sec",
                             "--zenoh-config", str(conf), "--http-port", str(http), "--viser-port", str(http + 1)],
                            cwd=DEPLOY.parent, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, proc.stderr.read()
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{http}/api/config", timeout=2).read()
                break
            except OSError:
                assert time.monotonic() < deadline, "the dashboard did not serve"
                time.sleep(0.5)
        req = urllib.request.Request(f"http://127.0.0.1:{http}/api/run", data=b'{"command": "pause"}',
                                     method="POST", headers={"Content-Type": "application/json"})
        assert urllib.request.urlopen(req, timeout=5).status == 200
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got and b"pause" in got[0]
    finally:
        sub.undeclare()
        op.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=2)
