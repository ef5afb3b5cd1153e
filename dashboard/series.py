"""Telemetry history and its grouping into plot panels.

Nodes publish named float64 arrays (services.messages.Telemetry) at ~50 Hz. The
dashboard keeps the last `History.capacity` samples per node and groups the names into
panels by what they mean, recognising both today's names (``vpf_B``, ``theta_hat`` with
``theta_lower`` / ``theta_upper``, ``e_*``, ``step_us``) and the prefixed ones
(``vpf/<cut>``, ``nu/<subsystem>``, ``diss/<subsystem>``, ``vs_margin/<subsystem>``,
``theta_hat/<group>`` with ``theta_lo/<group>``, ``theta_hi/<group>``, ``pinned/<group>``).
Names that match no rule are still shown, in an "other" panel of their node. The arm's
torque command (``tau``, one value per joint) gets a panel of its own, as a share of each
joint's torque bound (`torque_panel`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from vdc_core.robot_params import ROBOT

# Panel kinds in display order: (kind, title).
PANEL_KINDS = (
    ("torque", "torque command / its bound (red lines: the bound)"),
    ("vpf", "virtual power flow at the cuts [W]"),
    ("nu", "accompanying function nu"),
    ("diss", "dissipation"),
    ("vs_margin", "virtual-stability margin (red: violated)"),
    ("error", "tracking errors"),
    ("timing", "loop timing [us]"),
    ("other", "other"),
)
MAX_LINES = 8  # components drawn per name (the rest are summarised by the norm of all)
PIN_TOL = 1e-9  # relative distance to a bound counted as pinned
TORQUE_NAME = "tau"  # the arm's torque command in its telemetry (vdc_core.controllers.ArmController.step)
# [N m], per arm joint: the bound the commands are clipped at (tau_limit). Not experiments'
# RATED_TORQUE, the URDF effort that `wmm experiment` divides the command's noise by.
TORQUE_BOUND = np.array([j.tau_limit for j in ROBOT.arm_joints])
HF_CUT_HZ = 50.0  # what `wmm experiment` measures of the command: its content above this


def kind_of(name: str) -> str | None:
    """Panel kind of a telemetry name, or None for the estimate/bound names (own view)."""
    head = name.split("/", 1)[0]
    if head in ("theta_hat", "theta_lo", "theta_hi", "pinned", "theta_lower", "theta_upper"):
        return None
    if head.startswith("vpf"):
        return "vpf"
    if head in ("nu", "diss", "vs_margin"):
        return head
    if head.startswith("e_"):
        return "error"
    if head == "step_us":
        return "timing"
    return "other"


@dataclass(frozen=True)
class Estimate:
    """One group of adaptive estimates against its projection bounds (eqs. 27-28).

    Attributes:
        node: producing node. group: "theta_hat" or the ``<group>`` of ``theta_hat/<group>``.
        value, lower, upper: estimates and their bounds, shape (n,).
        pinned: True where the estimate sits on a bound, shape (n,).
    """

    node: str
    group: str
    value: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    pinned: np.ndarray


def estimates(node: str, latest: dict[str, np.ndarray]) -> list[Estimate]:
    """Pair every theta_hat array with its bounds (both naming schemes)."""
    out = []
    pairs = [("theta_hat", "theta_lower", "theta_upper", None)]
    pairs += [(n, f"theta_lo/{n[10:]}", f"theta_hi/{n[10:]}", f"pinned/{n[10:]}")
              for n in sorted(latest) if n.startswith("theta_hat/")]
    for name, lo_name, hi_name, pin_name in pairs:
        if name not in latest or lo_name not in latest or hi_name not in latest:
            continue
        v, lo, hi = (np.ravel(latest[k]) for k in (name, lo_name, hi_name))
        if not (v.shape == lo.shape == hi.shape):
            continue
        if pin_name and pin_name in latest and np.ravel(latest[pin_name]).shape == v.shape:
            pinned = np.ravel(latest[pin_name]) > 0.5
        else:
            tol = PIN_TOL * np.maximum(1.0, np.abs(hi - lo))
            pinned = (v <= lo + tol) | (v >= hi - tol)
        out.append(Estimate(node, name if pin_name is None else name[10:], v, lo, hi, pinned))
    return out


class History:
    """Ring buffer of one node's telemetry: sim time [s] and every named array.

    A name that appears later (or changes size) starts its own history; the arrays are
    aligned on the most recent samples. Thread-safe: zenoh callbacks append, HTTP reads.
    Each name is one preallocated (capacity, n) array, so a read copies a few arrays
    instead of stacking `capacity` small ones per name.
    """

    def __init__(self, capacity: int = 300) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._t = _Ring(capacity, 1)
        self._data: dict[str, _Ring] = {}
        self.latest: dict[str, np.ndarray] = {}

    def append(self, t: float, arrays: dict[str, np.ndarray]) -> None:
        with self._lock:
            self._t.push(float(t))
            for name, a in arrays.items():
                flat = np.ravel(a)
                buf = self._data.get(name)
                if buf is None or buf.width != flat.size:
                    buf = self._data[name] = _Ring(self.capacity, flat.size)
                buf.push(flat)
            self.latest = dict(arrays)

    def series(self, every: int = 1) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(t, {name: samples x components}) of the newest samples, every `every`-th one."""
        with self._lock:
            t = self._t.ordered()[:, 0]
            data = {n: b.ordered() for n, b in self._data.items() if b.count}
        out = {n: d[::-1][::every][::-1] for n, d in data.items()}
        return t[::-1][::every][::-1], out


class _Ring:
    """The newest `capacity` rows of width `width`, oldest first on read."""

    def __init__(self, capacity: int, width: int) -> None:
        self.buf = np.empty((capacity, width))
        self.width, self.head, self.count = width, 0, 0

    def push(self, row: np.ndarray | float) -> None:
        self.buf[self.head] = row  # a scalar fills a width-1 row
        self.head = (self.head + 1) % len(self.buf)
        self.count = min(self.count + 1, len(self.buf))

    def ordered(self) -> np.ndarray:
        if self.count < len(self.buf):
            return self.buf[:self.count].copy()
        return np.concatenate((self.buf[self.head:], self.buf[:self.head]))


def panels(node: str, hist: History, every: int = 2) -> list[dict]:
    """Plot panels of a node: one per panel kind present.

    Each panel: ``{"kind", "title", "node", "red", "t", "lines": [{"label", "y"}]}``, with
    `t` the node's sample times [s] shared by its lines; a line that started later holds
    the newest ``len(y)`` samples (it ends at ``t[-1]``). ``red`` is set for a
    virtual-stability margin whose newest value is negative. Arrays stay numpy arrays
    (`dashboard.api` encodes them compactly).
    """
    t, data = hist.series(every)
    by_kind: dict[str, list[dict]] = {}
    red: dict[str, bool] = {}
    torque = None
    for name in sorted(data):
        if node == "arm" and name == TORQUE_NAME and data[name].shape[1] == len(TORQUE_BOUND):
            torque = torque_panel(node, t, data[name][-len(t):] if len(t) else data[name][:0])
            continue
        kind = kind_of(name)
        if kind is None:
            continue
        d = data[name][-len(t):] if len(t) else data[name][:0]
        lines = by_kind.setdefault(kind, [])
        if d.shape[1] <= MAX_LINES:
            for j in range(d.shape[1]):
                label = name if d.shape[1] == 1 else f"{name}[{j}]"
                lines.append({"label": label, "y": d[:, j]})
        else:
            lines.append({"label": f"|{name}|", "y": np.linalg.norm(d, axis=1)})
        if kind == "vs_margin" and len(d) and np.any(d[-1] < 0):
            red[kind] = True
    titles = dict(PANEL_KINDS)
    out = [{"kind": k, "title": f"{node}: {titles[k]}", "node": node, "red": red.get(k, False),
            "t": t, "lines": by_kind[k]} for k, _ in PANEL_KINDS if k in by_kind]
    return ([torque] if torque is not None else []) + out


def torque_panel(node: str, t: np.ndarray, tau: np.ndarray) -> dict:
    """The arm's torque command as a share of each joint's bound (+-1 = the bound the command
    is clipped at, `tau_limit`: the actuator's nominal torque, docs/decisions.md 41).

    A panel as `panels` gives (kind "torque"), plus ``range`` (the fixed y range),
    ``limits`` (the bound, drawn as lines), ``readout`` (per joint: label, bound [N m],
    newest and peak |share| over the window) and ``caption``. ``red``
    while the newest command of some joint is at its bound.

    The samples are the telemetry's (~50 Hz at the node), not the 1 kHz commands: the
    command's content above HF_CUT_HZ cannot be computed from them, and is not shown;
    the caption says so and where it is measured.
    """
    share = np.asarray(tau, dtype=float) / TORQUE_BOUND
    n = len(share)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
    rate = 1.0 / dt if dt > 0 else float("nan")
    labels = [f"j{j + 1} ({TORQUE_BOUND[j]:g} N m)" for j in range(len(TORQUE_BOUND))]
    readout = [{"label": labels[j], "bound": float(TORQUE_BOUND[j]),
                "now": float(share[-1, j]) if n else float("nan"),
                "peak": float(np.max(np.abs(share[:, j]))) if n else float("nan")} for j in range(share.shape[1])]
    seen = f"sampled at {rate:.0f} Hz here" if np.isfinite(rate) else "sampled at the telemetry rate"
    caption = (f"The command as the arm's telemetry carries it ({seen}, ~50 Hz at the node), not the 1 kHz "
               f"commands: its content above {HF_CUT_HZ:g} Hz cannot be seen at this rate and is not shown. "
               "wmm experiment NAME --json measures it from every command (torque.joints[].tau_hf_rms, "
               "tau_hf_share).")
    return {"kind": "torque", "title": f"{node}: {dict(PANEL_KINDS)['torque']}", "node": node,
            "red": bool(n and np.any(np.abs(share[-1]) >= 1.0 - 1e-9)), "t": t,
            "lines": [{"label": labels[j], "y": share[:, j]} for j in range(share.shape[1])],
            "range": [-1.1, 1.1], "limits": [-1.0, 1.0], "readout": readout, "caption": caption}


def cut_vpf(latest: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
    """Newest VPF per cutting point [W], keyed Pc, Pp, B1..B7, EE (frames of the scene).

    Today's names: platform vpf_Pc; arm vpf_Pp, vpf_B (one per joint), vpf_TEE.
    Prefixed names ``vpf/<cut>`` use the cut's name directly (B arrays are split).
    """
    out: dict[str, float] = {}
    for tel in latest.values():
        for name, a in tel.items():
            if not name.startswith(("vpf_", "vpf/")):  # (before any numpy call: ~100 names a node, 32 Hz)
                continue
            v = np.ravel(a)
            if not v.size:
                continue
            cut = name[4:]
            if cut == "TEE":
                cut = "EE"
            if cut == "B" or (v.size > 1 and cut.startswith("B")):
                out.update({f"B{i + 1}": float(x) for i, x in enumerate(v)})
            elif v.size == 1:
                out[cut] = float(v[0])
    return out
