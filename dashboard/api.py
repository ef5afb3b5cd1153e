"""FastAPI routes: landing page, status, plots, gains (get / put / log / file), run control.

OpenAPI is served at ``/docs``. Reads are open; writes (PUT, POST) need the token when
one is configured (always when the server binds anything but loopback), sent as
``Authorization: Bearer <token>`` or ``X-WMM-Token: <token>``. No CORS middleware: the
browser's same-origin policy applies.
"""

from __future__ import annotations

import gzip
import hmac
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Literal

import numpy as np
from fastapi import Body, Depends, FastAPI, Header, HTTPException
from fastapi.responses import FileResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel

from dashboard import gainfile
from dashboard.series import cut_vpf, estimates, panels
from dashboard.state import Hub

STATIC = Path(__file__).with_name("static")
GAIN_NODES = ("platform", "arm", "admittance")
TRAJECTORIES = ("hold", "joint", "ee", "dual1", "dual2")
GainValue = float | list[float]
PLOTS_MAX_AGE_S = 0.5  # /api/plots is rebuilt at most twice a second (the page polls at 2 Hz)
STATUS_MAX_AGE_S = 0.5  # the nodes are asked for their status at most twice a second


class RunRequest(BaseModel):
    """A run-control request. start is resume (a paused run continues); restart goes back to
    the scenario's initial state, with arg = the reference to run from there (or "")."""

    command: Literal["start", "pause", "resume", "stop", "estop", "reset", "restart"]
    arg: str = ""


def _plain(v):
    return np.asarray(v).tolist() if isinstance(v, np.ndarray) else v


def _json_bytes(obj) -> bytes:
    """Compact JSON with NaN and infinities as null (as FastAPI's own encoding gives them).

    Float arrays are written with 5 significant digits, and arrays under a key "t" (sample
    times [s]) with 0.1 ms resolution: a plot needs no more, and the payload every viewer
    downloads and parses twice a second is ~3x smaller than with Python's 17 digits."""
    out: list[str] = []

    def put(v, key: str = "") -> None:
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.ndim == 1:
            out.append(_float_array(v, "%.4f" if key == "t" else "%.5g"))
        elif isinstance(v, np.ndarray):
            put(v.tolist(), key)
        elif isinstance(v, dict):
            out.append("{")
            for i, (k, x) in enumerate(v.items()):
                out.append(("," if i else "") + json.dumps(str(k)) + ":")
                put(x, str(k))
            out.append("}")
        elif isinstance(v, (list, tuple)):
            out.append("[")
            for i, x in enumerate(v):
                if i:
                    out.append(",")
                put(x, key)
            out.append("]")
        elif isinstance(v, float) and not math.isfinite(v):
            out.append("null")
        else:
            out.append(json.dumps(v.item() if isinstance(v, np.generic) else v, allow_nan=False))

    put(obj)
    return "".join(out).encode()


def _float_array(a: np.ndarray, fmt: str) -> str:
    items = [fmt % x for x in a.tolist()]
    for i in np.flatnonzero(~np.isfinite(a)):
        items[i] = "null"
    return "[" + ",".join(items) + "]"


def make_app(hub: Hub, token: str | None, viser_port: int, scene_snapshot: Callable[[], dict]) -> FastAPI:
    """Build the app.

    Args:
        hub: the zenoh side.
        token: required for writes when set (None: writes are open, loopback only).
        viser_port: port of the viser server (the landing page embeds it).
        scene_snapshot: returns what the 3-D scene currently shows (tick, poses).
    """
    app = FastAPI(title="wmm-vdc dashboard", description="Status, plots, live gains and run control of one robot.")

    def require_token(authorization: str | None = Header(None), x_wmm_token: str | None = Header(None)) -> None:
        if token is None:
            return
        given = x_wmm_token or (authorization or "").removeprefix("Bearer ").strip()
        if not hmac.compare_digest(given.encode(), token.encode()):
            raise HTTPException(401, "this dashboard needs its token for writes (Authorization: Bearer <token>)")

    def check_node(node: str) -> None:
        if node not in GAIN_NODES:
            raise HTTPException(404, f"unknown node {node!r}; nodes with gains: {', '.join(GAIN_NODES)}")

    def apply(node: str, gains: dict, origin: str) -> dict:
        ack = hub.put_gains(node, gains, origin)
        if ack is None:
            raise HTTPException(504, f"node {node!r} did not acknowledge the update")
        if not ack.ok:
            raise HTTPException(429 if ack.error.startswith("rate limited") else 422, ack.error)
        return dict(ack.gains)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/config")
    def config() -> dict:
        """What the landing page needs: robot, viser port, whether writes need the token."""
        return {"robot": hub.robot, "viser_port": viser_port, "token_required": token is not None,
                "trajectories": list(TRAJECTORIES), "gain_nodes": list(GAIN_NODES)}

    status_cache: dict[str, object] = {"at": -1.0, "nodes": None}
    status_lock = threading.Lock()

    @app.get("/api/status")
    def status() -> dict:
        """Every node's liveness, rate [Hz] and counters, and per-stream message statistics.

        The nodes are queried at most every STATUS_MAX_AGE_S, whatever the number of viewers:
        each query reaches every node's status queryable."""
        hub.state()  # refresh the state stream's statistics
        with status_lock:
            if time.monotonic() - status_cache["at"] > STATUS_MAX_AGE_S:
                status_cache["nodes"], status_cache["at"] = hub.status(), time.monotonic()
            nodes = status_cache["nodes"]
        return {"robot": hub.robot, "nodes": nodes,
                "streams": {k: asdict(v) for k, v in sorted(hub.stats.items())}}

    @app.get("/api/state")
    def state() -> dict:
        """The newest plant state (arrays as lists; see services.messages.PlantState)."""
        m = hub.state()
        if m is None:
            raise HTTPException(503, "no plant state received yet")
        return {k: _plain(v) for k, v in asdict(m).items()}

    @app.get("/api/scene")
    def scene() -> dict:
        """What the 3-D scene shows: the tick it was posed from and world poses of bodies."""
        return scene_snapshot()

    plots_cache: dict[str, object] = {"at": -1.0, "body": b"", "gzip": b""}
    plots_lock = threading.Lock()

    @app.get("/api/plots", response_class=Response, responses={200: {"content": {"application/json": {}}}})
    def plots(accept_encoding: str = Header("")) -> Response:
        """Decimated plot panels per node, estimates against bounds, newest VPF per cut.

        Built, encoded and gzipped at most every PLOTS_MAX_AGE_S and the same bytes served to
        every viewer, so the cost does not grow with the number of viewers (FastAPI's generic
        encoder would walk every sample again for each request). Gzipped (~5x smaller) for
        a client that accepts it, as browsers do."""
        with plots_lock:
            if time.monotonic() - plots_cache["at"] > PLOTS_MAX_AGE_S:
                body = _json_bytes(build_plots())
                plots_cache.update(body=body, gzip=gzip.compress(body, compresslevel=1), at=time.monotonic())
            if "gzip" in accept_encoding:
                return Response(plots_cache["gzip"], media_type="application/json",
                                headers={"Content-Encoding": "gzip", "Vary": "Accept-Encoding"})
            return Response(plots_cache["body"], media_type="application/json", headers={"Vary": "Accept-Encoding"})

    def build_plots() -> dict:
        hist = dict(hub.history)
        return {
            "panels": [p for n in sorted(hist) for p in panels(n, hist[n])],
            "estimates": [{k: _plain(v) for k, v in asdict(e).items()}
                          for n in sorted(hist) for e in estimates(n, hist[n].latest)],
            "vpf": cut_vpf(hub.latest_telemetry()),
            "streams": {k: asdict(v) for k, v in sorted(hub.stats.items())},
        }

    @app.get("/api/gains/log")
    def gains_log() -> list[dict]:
        """Every gain change requested through the dashboard: time, origin, node, name, old, new."""
        return [asdict(c) for c in hub.gain_log]

    @app.get("/api/gains/file", response_class=PlainTextResponse)
    def gains_file() -> str:
        """The active sets of all nodes as a scenario-compatible TOML ([gains.<node>] tables)."""
        sets = {n: g for n in GAIN_NODES if (g := hub.get_gains(n)) is not None}
        return gainfile.dumps(sets)

    @app.post("/api/gains/file", dependencies=[Depends(require_token)])
    def load_gains_file(text: str = Body(..., media_type="text/plain")) -> dict:
        """Apply the [gains.<node>] tables of a scenario or saved file; returns the active sets."""
        try:
            tables = gainfile.loads(text)
        except ValueError as e:
            raise HTTPException(422, str(e)) from e
        for node in tables:
            check_node(node)
        return {node: apply(node, g, "file") for node, g in tables.items() if g}

    @app.get("/api/gains/{node}")
    def get_gains(node: str) -> dict:
        """The node's active gain set."""
        check_node(node)
        g = hub.get_gains(node)
        if g is None:
            raise HTTPException(503, f"node {node!r} does not answer")
        return g

    @app.put("/api/gains/{node}", dependencies=[Depends(require_token)])
    def put_gains(node: str, gains: dict[str, GainValue]) -> dict:
        """Change gains (name -> number or list). The node validates and applies them between
        ticks; a value it rejects gets a 422 naming the broken bound. Returns the active set."""
        check_node(node)
        if not gains:
            raise HTTPException(422, "no gains given")
        return apply(node, gains, "rest")

    @app.post("/api/run", dependencies=[Depends(require_token)])
    def run(req: RunRequest) -> dict:
        """Run control on ``ctl/run``: start (= resume), pause, resume, stop, estop (latches the
        plant's safe stop), reset (releases it), restart (initial state; arg = reference)."""
        if req.command == "restart" and req.arg and req.arg not in TRAJECTORIES:
            raise HTTPException(422, f"unknown reference {req.arg!r}; one of {', '.join(TRAJECTORIES)}")
        command = "resume" if req.command == "start" else req.command
        hub.run(command, req.arg)
        return {"sent": command, "arg": req.arg}

    return app
