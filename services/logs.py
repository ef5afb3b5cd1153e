"""Structured logs (one JSON object per line on stderr) and the signal handlers that end
a process's run."""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
from typing import Any


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ts, level, logger, msg, plus `extra={"fields": {...}}`."""

    def __init__(self, node: str = "") -> None:
        super().__init__()
        self.node = node

    def format(self, record: logging.LogRecord) -> str:
        d: dict[str, Any] = {
            "ts": round(record.created, 6),
            "level": record.levelname.lower(),
            "logger": record.name,
            "pid": record.process,
            "msg": record.getMessage(),
        }
        if self.node:
            d["node"] = self.node
        f = getattr(record, "fields", None)
        if isinstance(f, dict):
            d.update(f)
        if record.exc_info:
            d["exc"] = self.formatException(record.exc_info)
        return json.dumps(d, default=str)


def setup_logging(node: str = "", level: str = "INFO") -> None:
    """Structured (JSON lines) logs on stderr."""
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(JsonFormatter(node))
    root.addHandler(h)
    root.setLevel(level.upper())


def install_signal_handlers(stop: threading.Event, hard_exit_s: float = 1.8) -> None:
    """SIGINT/SIGTERM set `stop`; if shutdown takes longer than hard_exit_s, os._exit."""

    def handler(signum, frame):  # noqa: ARG001
        if stop.is_set():
            os._exit(130)
        stop.set()
        t = threading.Timer(hard_exit_s, lambda: os._exit(0 if signum == signal.SIGTERM else 130))
        t.daemon = True
        t.start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
