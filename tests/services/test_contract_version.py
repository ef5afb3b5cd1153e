"""A message of another contract version is refused with a one-line reason naming both
versions and the change list; the host logs the first one per stream and sender, counts
every one (status `bad_messages`), and a v1 state without an optional field is accepted
(docs/bridge.md, "Contract versions")."""

from __future__ import annotations

import json
import logging
from types import SimpleNamespace

import numpy as np
import pytest

from services import keys
from services.logs import JsonFormatter
from services.messages import (
    CHANGES_DOC,
    SCHEMA_VERSION,
    MessageError,
    PlantState,
    RunControl,
    VersionError,
    decode,
)
from services.nodes import NodeConfig
from tests.services.conftest import lone_host
from tests.services.doubles import make_node
from tests.services.wire import OMIT, tampered


def _state(tick: int = 0, src: str = "plant", **changes) -> bytes:
    """A plant_state payload as raw msgpack, with `changes` applied (OMIT: left out)."""
    return tampered(PlantState.make(tick, tick * 1e-3, src, **{n: np.zeros(sh) for n, sh in PlantState.ARRAYS.items()}),
                    **changes)


def _sample(raw: bytes) -> SimpleNamespace:
    return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: raw))


def _version_lines(caplog) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == "wmm.host" and "contract version" in r.getMessage()]


@pytest.fixture()
def host(monkeypatch):
    with lone_host(make_node("arm", NodeConfig(duration=0)), "tversion", monkeypatch) as h:
        yield h


def test_the_reason_names_both_versions_and_the_change_list():
    for v, said in [(SCHEMA_VERSION + 1, f"contract version {SCHEMA_VERSION + 1}"), (0, "contract version 0"),
                    (OMIT, "no contract version"), (True, "contract version True")]:
        with pytest.raises(VersionError) as e:
            decode(_state(v=v), PlantState)  # OMIT: no `v` at all
        text = str(e.value)
        assert said in text and f"this node speaks version {SCHEMA_VERSION}" in text and CHANGES_DOC in text, text
        assert "\n" not in text and text.startswith("plant_state from 'plant'")
        assert isinstance(e.value, MessageError)  # every caller that drops bad messages drops it too


def test_another_version_is_logged_once_per_stream_and_sender_and_counted_every_time(host, caplog):
    cb = host.inbox.wake_cb(keys.STATE)
    with caplog.at_level(logging.INFO, logger="wmm.host"):
        for k in range(5):
            cb(_sample(_state(k, v=0)))
        lines = _version_lines(caplog)
        assert len(lines) == 1, caplog.text
        assert host.bad[keys.STATE] == 5 and host.received[keys.STATE] == 0
        msg = lines[0].getMessage()
        assert "contract version 0" in msg and f"speaks version {SCHEMA_VERSION}" in msg and CHANGES_DOC in msg
        # the project's JSON log line: one line, the reason as its msg, the stream as a field
        out = JsonFormatter("arm").format(lines[0])
        assert "\n" not in out and json.loads(out)["msg"] == msg and json.loads(out)["stream"] == keys.STATE
        # another sender, or the same sender at another version: one more line each, once
        for k in range(3):
            cb(_sample(_state(k, src="plant2", v=0)))
            cb(_sample(_state(k, v=SCHEMA_VERSION + 1)))
        assert len(_version_lines(caplog)) == 3, caplog.text
        # another stream (run control, decoded by the control plane): its own first line
        rc = tampered(RunControl(tick=0, t=0.0, src="cli", command="estop"), v=0)
        for _ in range(2):
            host.control._on_run(_sample(rc))
        assert len(_version_lines(caplog)) == 4 and host.bad[keys.RUN] == 2
    assert host.bad[keys.STATE] == 11
    assert host.control.status(host.nodes[0]).counters["bad_messages"] == 13  # counted, every one
    assert host.received[keys.STATE] == 0  # none reached a node


def test_other_bad_messages_keep_the_once_a_second_log(host, caplog):
    cb = host.inbox.wake_cb(keys.STATE)
    with caplog.at_level(logging.INFO, logger="wmm.host"):
        for k in range(3):
            cb(_sample(_state(k, theta=OMIT)))
    dropped = [r for r in caplog.records if r.getMessage() == "bad message dropped"]
    assert len(dropped) == 1 and "plant_state.theta: missing" in dropped[0].fields["error"]
    assert host.bad[keys.STATE] == 3 and not _version_lines(caplog)


def test_a_version_1_state_without_an_optional_field_is_accepted(host, caplog):
    cb = host.inbox.wake_cb(keys.STATE)
    with caplog.at_level(logging.INFO, logger="wmm.host"):
        cb(_sample(_state(0, pose_stamp=OMIT)))
    assert host.received[keys.STATE] == 1 and not host.bad, caplog.text
    st = decode(_state(0, pose_stamp=OMIT), PlantState)
    assert st.pose_stamp.tolist() == [-1.0] and not st.pose_stamp.flags.writeable
