"""Viewer-load bench: lockstep rt_factor with and without 10 dashboard viewers, interleaved.

Starts `wmm up` unpaced (--pace 0, as fast as the loop goes; or --pace 1, as `make up`
runs) with a unique robot and free loopback ports, then alternates windows without and
with `--viewers` clients. A client is a viser websocket (it sends a camera message as a
browser does and receives every scene update) plus a landing-page poller of /api/plots and
/api/status (2 Hz and 1 Hz, as dashboard.js does). rt_factor of a window = plant ticks
advanced x 1 ms / wall time; dashboard_cpu = the dashboard process's CPU time / wall time
over the window (client_cpu: the same for this process, the clients). Prints one JSON line
per window and a summary.

    python -m dashboard.bench_viewers [--pairs 4] [--window 4] [--viewers 10] [--pace 0]
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
import uuid

import msgspec
import viser
from viser._messages import ViewerCameraMessage
from websockets.sync.client import connect

from services.ports import free_port_base


def _get(base: str, path: str) -> dict:
    """GET and decode JSON, accepting gzip as a browser does."""
    req = urllib.request.Request(base + path, headers={"Accept-Encoding": "gzip"})
    with urllib.request.urlopen(req, timeout=5) as r:
        raw = r.read()
        return json.loads(gzip.decompress(raw) if r.headers.get("Content-Encoding") == "gzip" else raw)


def _tick(base: str) -> int:
    """The newest plant tick (from the latest state, never from a cache)."""
    return int(_get(base, "/api/state")["tick"])


_CAMERA = msgspec.msgpack.encode(ViewerCameraMessage(
    wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.6, -2.4, 1.6), fov=1.0, near=0.01, far=100.0, image_height=600,
    image_width=960, look_at=(0.5, 0.0, 0.6), up_direction=(0.0, 0.0, 1.0)).as_serializable_dict())


def _viewer(base: str, viser_port: int, stop: threading.Event, counts: list[int], i: int,
            parts: str = "both") -> None:
    proto = f"viser-v{viser.__version__}"
    with connect(f"ws://127.0.0.1:{viser_port}", subprotocols=[proto], max_size=None, open_timeout=10) as ws:
        if parts != "page":
            ws.send(_CAMERA)  # as a browser does: viser counts a client from its first camera message
        next_poll = 0.0 if parts != "scene" else float("inf")
        n = 0
        while not stop.is_set():
            try:
                ws.recv(timeout=0.1)
                counts[i] += 1
            except TimeoutError:
                pass
            now = time.monotonic()
            if now >= next_poll:
                _get(base, "/api/plots")
                if n % 2 == 0:
                    _get(base, "/api/status")
                n += 1
                next_poll = now + 0.5


def _cpu_s(pid: int | None) -> float:
    """User + system CPU time of process `pid` [s] (0 when unknown)."""
    if pid is None:
        return 0.0
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _dashboard_pid(pid_file: str) -> int | None:
    try:
        return next(c["pid"] for c in json.load(open(pid_file))["children"] if "url" in c)
    except (OSError, ValueError, KeyError, StopIteration):
        return None


def window(base: str, seconds: float, dash_pid: int | None = None) -> tuple[float, float, float]:
    """(rt_factor, dashboard CPU fraction, this process's (the clients') CPU fraction) over `seconds`."""
    t0, k0, c0, b0 = time.monotonic(), _tick(base), _cpu_s(dash_pid), _cpu_s(os.getpid())
    time.sleep(seconds)
    wall = time.monotonic() - t0
    return (_tick(base) - k0) * 1e-3 / wall, (_cpu_s(dash_pid) - c0) / wall, (_cpu_s(os.getpid()) - b0) / wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=4)
    p.add_argument("--window", type=float, default=4.0, help="seconds per window")
    p.add_argument("--viewers", type=int, default=10)
    p.add_argument("--pace", default="0", help="wmm up --pace: 0 = unpaced (default), 1 = real time")
    p.add_argument("--parts", choices=("both", "scene", "page"), default="both",
                   help="what a viewer loads: the 3-D scene and the page's REST polls (default), or one of them")
    a = p.parse_args(argv)
    robot, zbase, http = "bench" + uuid.uuid4().hex[:8], free_port_base(4), free_port_base(2)
    base = f"http://127.0.0.1:{http}"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "up", "--robot", robot, "--port-base", str(zbase),
                             "--dashboard-port", str(http), "--pace", a.pace, "--quiet",
                             "--pid-file", f"/tmp/wmm-{robot}.json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    results: dict[int, list[float]] = {0: [], a.viewers: []}
    cpu: dict[int, list[float]] = {0: [], a.viewers: []}
    # The clients stand in for browsers on other machines: on this one they run niced (after
    # `wmm up` started, which keeps its own priority), so the bench measures the dashboard.
    from dashboard.app import yield_cpu

    yield_cpu(10)
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if _tick(base) > 1000 and len(_get(base, "/api/status")["nodes"]) >= 4:
                    break
            except (OSError, KeyError):
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                print("the stack did not come up", file=sys.stderr)
                return 1
            time.sleep(0.5)
        dash_pid = _dashboard_pid(f"/tmp/wmm-{robot}.json")
        for pair in range(a.pairs):
            order = (0, a.viewers) if pair % 2 == 0 else (a.viewers, 0)
            for n in order:
                stop, counts = threading.Event(), [0] * n
                threads = [threading.Thread(target=_viewer, args=(base, http + 1, stop, counts, i, a.parts),
                                            daemon=True)
                           for i in range(n)]
                for t in threads:
                    t.start()
                time.sleep(1.0 if n else 0.0)  # clients connected and receiving
                rt, dash_cpu, client_cpu = window(base, a.window, dash_pid)
                stop.set()
                for t in threads:
                    t.join(timeout=3)
                results[n].append(rt)
                cpu[n].append(dash_cpu)
                print(json.dumps({"pair": pair, "viewers": n, "rt_factor": round(rt, 3),
                                  "dashboard_cpu": round(dash_cpu, 3), "client_cpu": round(client_cpu, 3),
                                  "ws_messages": sum(counts)}), flush=True)
        summary = {f"rt_median_{n}_viewers": round(statistics.median(v), 3) for n, v in results.items()}
        summary.update({f"dashboard_cpu_median_{n}_viewers": round(statistics.median(v), 3) for n, v in cpu.items()})
        summary["pace"] = a.pace
        summary["ratio"] = round(statistics.median(results[a.viewers]) / statistics.median(results[0]), 3)
        print(json.dumps(summary), flush=True)
        return 0
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=8)
        except subprocess.TimeoutExpired:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


if __name__ == "__main__":
    sys.exit(main())
