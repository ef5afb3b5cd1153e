"""`wmm service dashboard`: the dashboard node (FastAPI + viser) of one robot.

FastAPI (uvicorn, in a thread) serves the landing page and REST API on --http-port; viser
serves the 3-D scene and its GUI on --viser-port; the main thread poses the scene from
the newest plant state at ~40 Hz. Both servers bind --host (127.0.0.1 by default). When
the host is not loopback, writes need a token (--token, WMM_DASHBOARD_TOKEN, or one
generated and printed at start). SIGINT/SIGTERM stop it within 2 s.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import secrets
import signal
import sys
import threading
import time
from dataclasses import dataclass

import uvicorn
import viser

from dashboard.api import make_app
from dashboard.gui import DashboardGui
from dashboard.scene import RobotScene
from dashboard.series import cut_vpf
from dashboard.state import Hub
from services.session import SessionConfig, add_session_args, session_config

log = logging.getLogger("dashboard")

SCENE_HZ = 32.0  # scene pose updates [Hz] (at most one per new plant tick; each is sent to every viewer)
PATH_EVERY = 15  # redraw the paths every this many scene updates (2 Hz)
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # the plant's default endpoint
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
HARD_EXIT_S = 1.8  # a stalled shutdown ends the process after this [s]


@dataclass(frozen=True)
class DashboardCfg:
    """Command-line configuration (see `parser`)."""

    robot: str
    session: SessionConfig  # how the dashboard joins the mesh (peer of the nodes, or a router's client)
    host: str
    http_port: int
    viser_port: int
    token: str | None
    log_level: str


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm service dashboard", description=__doc__.split("\n\n")[0],
                                epilog="zenoh defaults: --connect tcp/127.0.0.1:7447 --listen tcp/127.0.0.1:0 "
                                       "(none with --zenoh-config: the file decides, flags add to it)")
    add_session_args(p)  # --robot, --zenoh-mode, --listen, --connect, --zenoh-config (secured router) ...
    p.add_argument("--host", default="127.0.0.1", help="HTTP and viser bind address; default %(default)s")
    p.add_argument("--http-port", type=int, default=8800, help="FastAPI port; default %(default)s")
    p.add_argument("--viser-port", type=int, default=8801, help="viser (3-D scene) port; default %(default)s")
    p.add_argument("--token", default=None,
                   help="token for writes (env WMM_DASHBOARD_TOKEN); generated and printed when --host is "
                        "not loopback and none is given")
    p.add_argument("--log-level", default="INFO", help="default %(default)s")
    return p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse(argv: list[str]) -> DashboardCfg:
    a = parser().parse_args(argv)
    token = a.token or os.environ.get("WMM_DASHBOARD_TOKEN") or None
    if token is None and not is_loopback(a.host):
        token = secrets.token_urlsafe(18)
    if a.zenoh_config and not os.path.isfile(a.zenoh_config):
        parser().error(f"--zenoh-config {a.zenoh_config}: no such file")
    connect = a.connect or ([] if a.zenoh_config else [DEFAULT_CONNECT])
    sc = session_config(a, [DEFAULT_LISTEN], [DEFAULT_CONNECT], connect_timeout_ms=3000,
                        gossip=False if len(connect) > 1 else None)  # several endpoints: wmm up's full mesh
    return DashboardCfg(robot=a.robot, session=sc, host=a.host, http_port=a.http_port, viser_port=a.viser_port,
                        token=token, log_level=a.log_level)


def _install_signals(stop: threading.Event) -> None:
    def handler(signum, frame):  # noqa: ARG001
        if stop.is_set():
            os._exit(130)
        stop.set()
        t = threading.Timer(HARD_EXIT_S, os._exit, (0,))
        t.daemon = True
        t.start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _build_gui_until(gui: DashboardGui, stop: threading.Event) -> None:
    """Add gain editors as nodes come up (their queryables answer), then return."""
    while not stop.is_set() and len(gui.fields) < 3:
        gui.build_missing()
        stop.wait(1.0)


def run(cfg: DashboardCfg, stop: threading.Event) -> int:
    """Serve until `stop` is set. Returns the exit code."""
    try:
        hub = Hub(cfg.robot, cfg.session)
    except Exception as e:  # zenoh's error for a bad config file or endpoint: one line, exit 2
        print(f"dashboard: cannot open the zenoh session: {e}", file=sys.stderr)
        return 2
    viser_server = viser.ViserServer(host=cfg.host, port=cfg.viser_port, label=f"wmm {cfg.robot}", verbose=False)
    scene = RobotScene(viser_server)
    gui = DashboardGui(viser_server, hub, scene, read_only=cfg.token is not None)
    app = make_app(hub, cfg.token, cfg.viser_port, scene.snapshot)
    http = uvicorn.Server(uvicorn.Config(app, host=cfg.host, port=cfg.http_port, log_level="warning",
                                         lifespan="off", access_log=False))
    http_thread = threading.Thread(target=http.run, name="uvicorn", daemon=True)
    http_thread.start()
    threading.Thread(target=_build_gui_until, args=(gui, stop), name="gui-build", daemon=True).start()
    deadline = time.monotonic() + 10.0
    while not http.started and http_thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.02)
    rc = 0
    if not http.started:
        print(f"dashboard: cannot serve HTTP on {cfg.host}:{cfg.http_port}", file=sys.stderr)
        stop.set()
        rc = 1
    else:
        query = f"?token={cfg.token}" if cfg.token else ""
        print(f"dashboard: http://{cfg.host}:{cfg.http_port}/{query} (3-D scene: port {cfg.viser_port})", flush=True)
        if cfg.token:
            print(f"dashboard: writes need the token {cfg.token}", flush=True)
    n, last_tick = 0, None
    while not stop.is_set():
        t0 = time.monotonic()
        st = hub.scene_state()
        if st is not None and st.tick != last_tick:
            last_tick = st.tick
            try:
                tel = hub.latest_telemetry()
                scene.update(st, tel.get("platform"), cut_vpf(tel))
                n += 1
                if n % PATH_EVERY == 0:
                    scene.draw_paths()
            except Exception:  # a bad value never ends the dashboard
                log.exception("scene update failed at tick %s", st.tick)
        stop.wait(max(0.0, 1.0 / SCENE_HZ - (time.monotonic() - t0)))
    http.should_exit = True
    http_thread.join(timeout=1.0)
    viser_server.stop()
    hub.close()
    return rc


def yield_cpu(niceness: int | None = None) -> str:
    """Lower this process's CPU priority by `niceness` (default: WMM_DASHBOARD_NICE, 0), so
    that on a machine shared with the control nodes the dashboard gives way to the loop.
    Off by default: measured with a local headless browser, a niced (10) or SCHED_IDLE
    dashboard left the browser's 3-D scene unrendered for over 30 s."""
    n = int(os.environ.get("WMM_DASHBOARD_NICE", 0)) if niceness is None else niceness
    try:
        os.nice(n)
        return f"nice {n}"
    except OSError:
        return "normal"


def main(argv: list[str]) -> int:
    cfg = parse(argv)
    logging.basicConfig(level=cfg.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("wmm.dashboard").info("CPU priority: %s", yield_cpu())
    stop = threading.Event()
    _install_signals(stop)
    return run(cfg, stop)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
