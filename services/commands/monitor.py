"""The live tracking line `wmm up` prints: the platform's telemetry, every few seconds."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

from services import keys
from services.messages import MessageError, Telemetry, decode
from services.session import SessionConfig, open_session


def track_monitor(robot: str, endpoints: list[str], stop: threading.Event, every_s: float = 2.0) -> None:
    """Print the platform's tracking errors (its telemetry) every `every_s` seconds."""
    last = {"wall": 0.0}

    def on_tel(sample) -> None:
        now = time.monotonic()
        if now - last["wall"] < every_s:
            return
        try:
            m = decode(sample.payload.to_bytes(), Telemetry)
        except MessageError:
            return
        last["wall"] = now
        a = m.arrays
        parts = [f"t = {m.t:7.2f} s"]
        if "e_q" in a:
            parts.append(f"max|q_d - q| = {np.abs(a['e_q']).max():.2e} rad")
        if "e_ee" in a:
            parts.append(f"|x_d - x_ee| = {1e3 * np.linalg.norm(a['e_ee']):.3f} mm")
        if "e_pose" in a:
            parts.append(f"platform |e_xy| = {1e3 * np.linalg.norm(a['e_pose'][:2]):.3f} mm")
        if "step_us" in a:
            parts.append(f"platform step {a['step_us'][0]:.0f} us")
        print("  " + "   ".join(parts), flush=True)

    session, err = None, None
    for _ in range(60):  # the plant may still be starting
        try:
            # a peer of the mesh (like `wmm status`): same transport, no routing through the plant
            session = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=tuple(endpoints),
                                                 connect_timeout_ms=1000, gossip=False))
            break
        except Exception as e:  # the monitor is optional; the nodes keep running
            err = e
            if stop.wait(0.5):
                return
    if session is None:
        print(f"wmm up: tracking monitor unavailable: {err}", file=sys.stderr)
        return
    sub = session.declare_subscriber(keys.telemetry(robot, "platform"), on_tel)
    stop.wait()
    sub.undeclare()
    session.close()
