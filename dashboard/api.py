"""FastAPI routes: landing page, status, plots, gains (get / put / log / file), run control.

OpenAPI is served at ``/docs``. Reads are open; writes (PUT, POST) need the token when
one is configured (always when the server binds anything but loopback), sent as
``Authorization: Bearer <token>`` or ``X-WMM-Token: <token>``. No CORS middleware: the
browser's same-origin policy applies.
"""

from __future__ import annotations

import asyncio
import gzip
import hmac
import json
import math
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
from starlette.concurrency import run_in_threadpool

from dashboard import gainfile
from dashboard.series import cut_vpf, estimates, panels
from dashboard.state import CONTROL_NODES, Hub

STATIC = Path(__file__).with_name("static")
GAIN_NODES = CONTROL_NODES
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
    downloads and parses twice a second is ~3x smaller than with Python's 17 digits. The
    arrays are rounded together in one numpy pass (`_rounded`) and the whole object is
    printed by one call of json's C encoder (measured on ~200 lines of 110 samples: 13 ms
    per build, against 15 ms with "%.5g" per element; the floats' repr is most of it)."""
    arrays: list[tuple[list, np.ndarray, bool]] = []  # (list to fill, array, is a "t" array)

    def plain(v, key: str = ""):
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.ndim == 1:
            slot: list = []
            arrays.append((slot, v, key == "t"))
            return slot
        if isinstance(v, np.ndarray):
            return plain(v.tolist(), key)
        if isinstance(v, dict):
            return {str(k): plain(x, str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x, key) for x in v]
        if isinstance(v, np.generic):
            v = v.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v

    tree = plain(obj)
    if arrays:
        items = _rounded(np.concatenate([a for _, a, _ in arrays]),
                         np.repeat([t for _, _, t in arrays], [a.size for _, a, _ in arrays]))
        start = 0
        for slot, a, _ in arrays:
            slot[:] = items[start:start + a.size]
            start += a.size
    return json.dumps(tree, separators=(",", ":"), allow_nan=False).encode()


def _rounded(a: np.ndarray, to_decimals: np.ndarray) -> list:
    """`a` rounded to 5 significant digits, or to 4 decimals where `to_decimals`, as a list
    with non-finite values as None.

    x = k / 10^n (or k * 10^-n), k an integer, is the double nearest to that decimal, so
    its shortest repr (what json prints) is the decimal itself: the same text as "%.5g"."""
    finite = np.isfinite(a)
    x = np.where(finite, a, 0.0)
    with np.errstate(divide="ignore"):
        e = np.floor(np.log10(np.abs(x)))
    n = np.where(to_decimals, 4.0, np.where(np.isfinite(e), 4.0 - e, 0.0))  # places after the point
    scale = 10.0 ** np.abs(n)
    items = np.where(n >= 0, np.rint(x * scale) / scale, np.rint(x / scale) * scale).tolist()
    for i in np.flatnonzero(~finite):
        items[i] = None
    return items


class _Shared:
    """A JSON response built at most every `max_age_s` and served to every viewer as the same
    bytes (gzipped, ~5x smaller, for a client that accepts it, as browsers do).

    Requests are answered on the event loop from the cached bytes; only a stale cache sends
    one request to a worker thread to rebuild it (the others wait for that rebuild), so a
    poll costs a few hundred microseconds instead of a thread hop and an encode each."""

    def __init__(self, build: Callable[[], dict], max_age_s: float) -> None:
        self.build, self.max_age_s = build, max_age_s
        self.at, self.body, self.gzip = -math.inf, b"", b""
        self.lock: asyncio.Lock | None = None  # made on the server's loop

    def _rebuild(self) -> None:
        body = _json_bytes(self.build())
        self.body, self.gzip, self.at = body, gzip.compress(body, compresslevel=1), time.monotonic()

    async def response(self, accept_encoding: str) -> Response:
        if time.monotonic() - self.at > self.max_age_s:
            self.lock = self.lock or asyncio.Lock()
            async with self.lock:
                if time.monotonic() - self.at > self.max_age_s:
                    await run_in_threadpool(self._rebuild)
        if "gzip" in accept_encoding:
            return Response(self.gzip, media_type="application/json",
                            headers={"Content-Encoding": "gzip", "Vary": "Accept-Encoding"})
        return Response(self.body, media_type="application/json", headers={"Vary": "Accept-Encoding"})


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

    def build_status() -> dict:
        hub.state()  # refresh the state stream's statistics
        return {"robot": hub.robot, "nodes": hub.status(),
                "streams": {k: asdict(v) for k, v in sorted(hub.stats.items())}}

    status_cache = _Shared(build_status, STATUS_MAX_AGE_S)

    @app.get("/api/status", response_class=Response, responses={200: {"content": {"application/json": {}}}})
    async def status(accept_encoding: str = Header("")) -> Response:
        """Every node's liveness, rate [Hz] and counters, and per-stream message statistics.

        The nodes are queried at most every STATUS_MAX_AGE_S, whatever the number of viewers:
        each query reaches every node's status queryable."""
        return await status_cache.response(accept_encoding)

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

    @app.get("/api/plots", response_class=Response, responses={200: {"content": {"application/json": {}}}})
    async def plots(accept_encoding: str = Header("")) -> Response:
        """Decimated plot panels per node, estimates against bounds, newest VPF per cut.

        Built at most every PLOTS_MAX_AGE_S and the same bytes served to every viewer (see
        `_Shared`), so the cost does not grow with the number of viewers."""
        return await plots_cache.response(accept_encoding)

    def build_plots() -> dict:
        hist = dict(hub.history)
        return {
            "panels": [p for n in sorted(hist) for p in panels(n, hist[n])],
            "estimates": [{k: _plain(v) for k, v in asdict(e).items()}
                          for n in sorted(hist) for e in estimates(n, hist[n].latest)],
            "vpf": cut_vpf(hub.latest_telemetry()),
            "streams": {k: asdict(v) for k, v in sorted(hub.stats.items())},
        }

    plots_cache = _Shared(build_plots, PLOTS_MAX_AGE_S)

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
