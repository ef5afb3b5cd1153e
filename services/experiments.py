"""The paper's Section V experiments through the service nodes, scored on true errors.

    res = run_experiment("joint", "vdc")            # in-process lockstep, realistic scenario
    res["metrics"]["joint2"]["rms"]                 # [rad]

An experiment is a reference of `vdc_core.task` (eq. 87, Section V-C, V-D) with a
duration and the signals it is scored on. A run drives the plant node through the same
nodes `wmm up` runs (the arm and platform roles filled by VDC or a baseline,
`services.nodes.baseline`), in one process (`services.inprocess`, bit-identical to the
distributed run) or as separate processes (`services.launch.run_set`).

Errors are desired - actual on the plant's exact state (``sim/truth``). A distributed run
records only the sensor stream, so it is scored on measured states and says so
(``"errors": "measured"``).

Metrics per signal (docs/baselines.md, "Metrics"), over the N ticks of the run:
    e_max = max_k |e_k|                  (the paper's e_M)
    l1    = (1/N) sum_k |e_k|            (the paper's L1[e] = (1/T) int |e| dt)
    rms   = sqrt((1/N) sum_k e_k^2)      (the paper's L2[e] = sqrt((1/T) int e^2 dt))
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import scenarios
from services import keys
from services.nodes import NodeConfig
from services.nodes.baseline import CONTROLLERS, make_controller_node, node_factory
from vdc_core.baselines.controllers import BaselineGains
from vdc_core.robot_params import ROBOT
from vdc_core.run_config import load_run_config
from vdc_core.task import Reference, make_reference


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments.

    Attributes:
        name: the trajectory name (vdc_core.task.TRAJECTORIES).
        duration: default run length [s].
        signals: scored signals (metrics keys), in table order.
        section: where the paper reports it.
    """

    name: str
    duration: float
    signals: tuple[str, ...]
    section: str


EXPERIMENTS: dict[str, Experiment] = {
    "joint": Experiment("joint", 20.0, ("joint2", "joint4", "joint6", "mp_x"), "V-B, eq. (87), Table III"),
    "ee": Experiment("ee", 15.0, ("ee_x", "ee_y", "ee_z"), "V-C, Figs. 9-12"),
    "dual1": Experiment("dual1", 20.0, ("ee_x", "ee_y", "mp_x", "mp_y"), "V-D scenario 1, Table IV"),
    "dual2": Experiment("dual2", 20.0, ("ee_x", "ee_y", "mp_x", "mp_y"), "V-D scenario 2, Table IV"),
}

# The paper's numbers: {experiment: {controller: {signal: {metric: value}}}} in SI units.
PAPER: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "joint": {c: {s: {"rms": v} for s, v in zip(EXPERIMENTS["joint"].signals, row, strict=True)} for c, row in {
        "pid": (4.2e-3, 1.8e-3, 3.2e-3, 1.13e-3), "asmc": (1.7e-3, 1.3e-3, 1.4e-3, 0.88e-3),
        "nnsmc": (1.6e-3, 8e-4, 1.0e-3, 0.79e-3), "vdc": (1.2e-3, 7e-4, 9e-4, 0.71e-3)}.items()},
    "ee": {"vdc": {"ee_y": {"e_max": 1.51e-3}, "ee_z": {"e_max": 3.02e-3}},
           "nnsmc": {"ee_y": {"e_max": 2.01e-3}, "ee_z": {"e_max": 4.82e-3}}},
    "dual1": {"vdc": {s: dict(zip(("e_max", "l1", "rms"), (x * 1e-3 for x in v), strict=True)) for s, v in {
        "ee_x": (2.56, 0.65, 0.77), "ee_y": (1.08, 0.42, 0.48), "mp_x": (1.89, 1.06, 1.13),
        "mp_y": (1.57, 0.75, 0.83)}.items()}},
    "dual2": {"vdc": {s: dict(zip(("e_max", "l1", "rms"), (x * 1e-3 for x in v), strict=True)) for s, v in {
        "ee_x": (4.74, 0.64, 0.99), "ee_y": (0.95, 0.32, 0.39), "mp_x": (257.05, 82.79, 128.83),
        "mp_y": (41.49, 9.05, 16.08)}.items()}},
}

SATURATION_LIMIT = 0.01  # stable needs torque saturation in at most 1 % of ticks
DIVERGED = {"joint": 0.25, "ee": 0.25, "mp": 1.0}  # |e| beyond this [rad, m] is divergence
TOPOLOGIES = ("inprocess", "separate")
RECORD_ROBOT = "default"  # the robot name of a recorded experiment's keys (`wmm replay --robot` retargets)


def experiment(name: str) -> Experiment:
    """The experiment by name (an unknown name lists the valid ones)."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; valid: {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def node_config(exp: Experiment, scenario: str | None, duration: float | None, schedule: dict | None = None
                ) -> tuple[NodeConfig, Reference]:
    """The run's NodeConfig and reference. The scenario's own trajectory parameters apply
    when it names this experiment's trajectory; otherwise the paper's (the defaults)."""
    path = scenarios.resolve(scenario)
    run = load_run_config(path)
    own = run.trajectory == exp.name
    cfg = NodeConfig(scenario=str(path), duration=duration or exp.duration, trajectory=None if own else exp.name,
                     **(schedule or {}))
    ref = make_reference(exp.name, run.trajectory_params if own else None, q0=np.array(run.initial_q, dtype=float),
                         pose0=np.array(run.initial_pose, dtype=float))
    return cfg, ref


def errors(exp: Experiment, ref: Reference, t: np.ndarray, q: np.ndarray, pose: np.ndarray,
           ee: np.ndarray) -> dict[str, np.ndarray]:
    """desired - actual of every scored signal and the full vectors, per tick.

    Args:
        t: (N,) [s]; q: (N, 7) [rad]; pose: (N, 3) world [m, m, rad]; ee: (N, 3) EE position, world [m].
    Returns:
        {signal: (N,)} plus "desired_q", "desired_pose", "desired_ee" ((N, .) arrays; ee NaN in joint mode).
    """
    dq, dp, de = [], [], []
    for tk in t:
        d = ref.desired(float(tk))
        dq.append(d.q if d.mode == "joint" else np.full(7, np.nan))
        dp.append(d.q_p)
        de.append(d.x_ee if d.mode != "joint" else np.full(3, np.nan))
    Dq, Dp, De = np.array(dq), np.array(dp), np.array(de)
    out = {"desired_q": Dq, "desired_pose": Dp, "desired_ee": De}
    for s in exp.signals:
        if s.startswith("joint"):
            j = int(s[5:]) - 1
            out[s] = Dq[:, j] - q[:, j]
        elif s.startswith("ee_"):
            i = "xyz".index(s[3])
            out[s] = De[:, i] - ee[:, i]
        else:
            i = "xy".index(s[3])
            out[s] = Dp[:, i] - pose[:, i]
    return out


def metrics(e: np.ndarray) -> dict[str, float]:
    """e_max, l1, rms of one error signal (module docstring)."""
    e = np.asarray(e, dtype=float)
    return {"e_max": float(np.max(np.abs(e))), "l1": float(np.mean(np.abs(e))), "rms": float(np.sqrt(np.mean(e**2)))}


class Progress:
    """A one-line progress bar on stderr: sim time, real-time factor, current error."""

    def __init__(self, label: str, duration: float, stream=None, every_s: float = 0.5) -> None:
        self.label, self.duration, self.every = label, duration, every_s
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.last = -1.0

    def update(self, t_sim: float, err: float | None, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        self.last = now
        frac = min(1.0, t_sim / self.duration) if self.duration > 0 else 1.0
        n = int(frac * 30)
        rtf = t_sim / max(now - self.t0, 1e-9)
        e = f"{err * 1e3:7.3f} mm|mrad" if err is not None and math.isfinite(err) else "    n/a"
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {t_sim:6.2f}/{self.duration:.1f} s  "
                          f"rtf {rtf:4.2f}  |e| {e}")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _run_inprocess(cfg: NodeConfig, controller: str, ref: Reference, exp: Experiment,
                   progress: Progress | None, record: str | None = None,
                   baseline_gains: BaselineGains | None = None) -> dict[str, Any]:
    from services.inprocess import InProcessBus
    from services.messages import encode
    from services.record import McapFile

    nodes = [make_controller_node(controller, n, cfg, gains=baseline_gains,
                                  **({"record": True} if n == "plant" else {}))
             for n in ("plant", "platform", "arm", "admittance")]
    plant = nodes[0]
    tel: dict[str, list] = {"t": [], "arm": [], "platform": []}
    for n in nodes[1:3]:
        n.tel_every = 50  # 20 Hz: the estimates for the plots

        def grab(node, k, _n=n):
            if node.telemetry_due(k) and node.telemetry:
                tel[_n.name].append((k * 1e-3, {a: np.array(v, dtype=float) for a, v in node.telemetry.items()}))
        n.after_step = grab
    taus: list[np.ndarray] = []
    mcap = McapFile(record) if record else None
    t0_ns = time.time_ns()

    def sink(stream, m):
        if mcap is not None:  # log time: the simulated clock from the start (replays at sim speed)
            mcap.write(keys.key(RECORD_ROBOT, stream), encode(m), t0_ns + int(round(m.t * 1e9)))
        if stream == keys.ARM_TORQUE:
            taus.append(np.asarray(m.tau, dtype=float))
        elif stream == keys.TRUTH and progress is not None:
            err = None
            d = ref.desired(m.t)
            if d.mode == "joint":
                err = float(np.max(np.abs(d.q - m.q)))
            else:
                err = float(np.max(np.abs(d.x_ee - m.ee_pose[:3])))
            progress.update(m.t, err)

    bus = InProcessBus(nodes, sink=sink)
    t0 = time.perf_counter()
    try:
        bus.publish(plant.start())
        bus.run()
    finally:
        if mcap is not None:  # what ran so far is kept, also after Ctrl-C
            mcap.close()
    wall = time.perf_counter() - t0
    truth = plant.truth_states
    src = truth if truth else plant.states
    return {"wall_s": wall, "errors": "true" if truth else "measured", "states": src, "tau": taus,
            "telemetry": tel, "tau_limit": nodes[2].controller.chain.tau_limit if hasattr(
                nodes[2].controller, "chain") else None}


def _run_separate(cfg: NodeConfig, controller: str, topology: str, schedule: str) -> dict[str, Any]:
    import tempfile

    from services.launch import run_set
    from services.messages import PlantState
    from services.nodes import parse_topology

    rec = Path(tempfile.mkdtemp(prefix="wmm-exp-")) / "states.npz"
    extra = ["--scenario", str(cfg.scenario), "--schedule", schedule, "--record", str(rec)]
    spec = node_factory(controller)
    if spec:
        extra += ["--node-factory", spec]
    if cfg.trajectory:
        raise ValueError("--topology separate runs the scenario's own trajectory: pass a scenario whose "
                         f"[trajectory] is {cfg.trajectory!r}")
    t0 = time.perf_counter()
    res = run_set(parse_topology(topology), "lockstep", float(cfg.duration), extra)
    wall = time.perf_counter() - t0
    if not rec.exists():
        raise RuntimeError(f"the distributed run recorded no states (exit codes {res['codes']}; logs in {res['dir']})")
    z = np.load(rec)
    states = [PlantState.make(int(z["tick"][i]), float(z["t"][i]), "plant",
                              **{n: z[n][i] for n in PlantState.ARRAYS}) for i in range(len(z["t"]))]
    return {"wall_s": wall, "errors": "measured", "states": states, "tau": [], "telemetry": {"arm": [],
            "platform": []}, "tau_limit": None}


def run_experiment(name: str, controller: str = "vdc", scenario: str | None = None, duration: float | None = None,
                   topology: str = "inprocess", schedule: str = "delayed", progress: bool = False,
                   stream=None, record: str | None = None, baseline_gains: BaselineGains | None = None
                   ) -> dict[str, Any]:
    """Run one experiment with one controller; the result the JSON and the plots come from.

    `record`: an MCAP file that gets every message that crossed a cut (services.record's
    layout, keys under wmm/default/, log time = the simulated clock); in-process runs only.
    `baseline_gains`: replaces a baseline's shipped gains (in-process runs; the tuning scan).

    Returns:
        {"experiment", "controller", "scenario", "duration_s", "stable", "errors" ("true" |
        "measured"), "metrics": {signal: {e_max, l1, rms}}, "saturated_fraction", "wall_s",
        "reasons": [why not stable], "series": {...} (time series for the plots)}
    """
    from services.nodes import schedule_fields

    exp = experiment(name)
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {', '.join(CONTROLLERS)}")
    if topology not in TOPOLOGIES and "+" not in topology and "," not in topology:
        raise ValueError(f"unknown topology {topology!r}; valid: {', '.join(TOPOLOGIES)} or groups 'plant+arm,...'")
    if baseline_gains is not None and topology != "inprocess":
        raise ValueError("baseline_gains needs topology inprocess (a distributed baseline runs its shipped gains)")
    if record and topology != "inprocess":
        raise ValueError("--record needs --topology inprocess; for a distributed run, `wmm record` beside "
                         "`wmm up` records the mesh")
    cfg, ref = node_config(exp, scenario, duration, schedule_fields(schedule))
    bar = Progress(f"{name}/{controller}", float(cfg.duration), stream) if progress else None
    if topology == "inprocess":
        run = _run_inprocess(cfg, controller, ref, exp, bar, record, baseline_gains)
    else:
        run = _run_separate(replace(cfg), controller, topology, schedule)
    if bar is not None:
        bar.update(float(cfg.duration), None, force=True)
        bar.close()
    st = run["states"]
    t = np.array([s.t for s in st])
    q = np.array([s.q for s in st])
    pose = np.array([s.pose for s in st])
    ee = np.array([s.ee_pose[:3] for s in st])
    E = errors(exp, ref, t, q, pose, ee)
    reasons = []
    finite = all(np.all(np.isfinite(a)) for a in (q, pose, ee)) and all(np.all(np.isfinite(E[s])) for s in exp.signals)
    if not finite:
        reasons.append("non-finite state or error")
    for s in exp.signals:
        lim = DIVERGED["mp" if s.startswith("mp") else ("joint" if s.startswith("joint") else "ee")]
        if np.any(np.abs(np.nan_to_num(E[s], nan=np.inf)) > lim):
            reasons.append(f"{s} diverged (|e| > {lim})")
    sat, diagnosis, T, lim = 0.0, [], np.zeros((0, 7)), None
    if run["tau"]:
        T = np.array(run["tau"])
        lim = np.asarray(run["tau_limit"] if run["tau_limit"] is not None else [j.tau_limit for j in ROBOT.arm_joints])
        sat = float(np.mean(np.any(np.abs(T) >= lim - 1e-9, axis=1)))
        diagnosis = saturation_diagnosis(T, lim)
        if sat > SATURATION_LIMIT:
            reasons.append(f"torque saturated in {sat:.1%} of ticks (limit {SATURATION_LIMIT:.0%})")
    m = {s: metrics(E[s]) for s in exp.signals}
    return {"experiment": name, "controller": controller, "scenario": str(scenarios.resolve(scenario).stem),
            "duration_s": float(cfg.duration), "stable": not reasons, "errors": run["errors"], "metrics": m,
            "saturated_fraction": sat, "saturation": diagnosis, "wall_s": run["wall_s"], "reasons": reasons,
            "misses": [_with_peak(x, E, t, T, lim) for x in target_misses(name, controller, m)],
            "series": {"t": t, "q": q, "pose": pose, "ee": ee, "E": {s: E[s] for s in exp.signals},
                       "desired_q": E["desired_q"], "desired_pose": E["desired_pose"],
                       "desired_ee": E["desired_ee"], "telemetry": run["telemetry"],
                       "tau": np.array(run["tau"]) if run["tau"] else np.zeros((0, 7))}}


def summary(res: dict[str, Any]) -> dict[str, Any]:
    """The JSON object of `wmm experiment --json` (no time series)."""
    return {k: res[k] for k in ("experiment", "controller", "scenario", "duration_s", "stable", "metrics", "errors",
                                "saturated_fraction", "saturation", "misses", "reasons", "wall_s")}


def saturation_diagnosis(tau: np.ndarray, lim: np.ndarray, dt: float = 1e-3, slow_s: float = 0.1) -> list[dict]:
    """What drove each joint that reached its torque limit, measured from the command.

    The command splits into a slow part (its `slow_s` moving mean: load, gravity, the
    trajectory's torque) and a ripple (the rest). Per saturating joint (1-based): the
    fraction of ticks at the limit, the first such time [s], the slow part's |mean| over
    the saturated ticks as a share of the limit, the ripple's RMS there [N m], and the
    ripple's dominant frequency [Hz] over the second before the first saturation (where an
    oscillation that grows into the limit shows).
    """
    tau = np.asarray(tau, dtype=float)
    n = max(1, int(round(slow_s / dt)))
    kernel = np.ones(n) / n
    out = []
    for j in range(tau.shape[1]):
        at = np.abs(tau[:, j]) >= lim[j] - 1e-9
        if not at.any():
            continue
        slow = np.convolve(tau[:, j], kernel, mode="same")
        ripple = tau[:, j] - slow
        k0 = int(np.argmax(at))
        win = ripple[max(0, k0 - int(round(1.0 / dt))):k0]
        hz = None
        if len(win) >= 64:
            spec = np.abs(np.fft.rfft(win - win.mean()))
            f = np.fft.rfftfreq(len(win), dt)
            keep = f >= 2.0  # below that is the slow part's leakage
            hz = float(f[keep][np.argmax(spec[keep])])
        out.append({"joint": j + 1, "limit": float(lim[j]), "fraction": round(float(at.mean()), 4),
                    "first_s": round(k0 * dt, 3),
                    "slow_share": round(float(np.mean(np.abs(slow[at])) / lim[j]), 3),
                    "ripple_rms": round(float(np.sqrt(np.mean(ripple[at] ** 2))), 3),
                    "ripple_hz": None if hz is None else round(hz, 1)})
    return out


def peak_context(e: np.ndarray, t: np.ndarray, tau: np.ndarray, lim: np.ndarray, before_s: float = 0.2,
                 after_s: float = 0.5) -> dict:
    """Where an error peaks, against the torque limits: the time of |e|'s maximum [s], per
    saturating joint the share of the `before_s` before it spent at the limit, and the
    maximum of |e| over the ticks at least `after_s` past every saturated tick (None when
    none is) with the share of the run those ticks are: whether the peak is the
    saturation's, as far as the clear ticks cover the same motion."""
    e = np.abs(np.nan_to_num(np.asarray(e, dtype=float), nan=np.inf))
    k = int(np.argmax(e))
    out = {"at_s": round(float(t[k]), 3), "saturated_before": [], "e_max_unsaturated": None, "clear_share": 1.0}
    if len(tau) == 0:
        return out
    at = np.abs(tau) >= lim - 1e-9
    dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    n = min(len(e), len(at))
    lo, hi = max(0, k - int(round(before_s / dt))), min(k, len(at))
    if hi > lo:
        share = at[lo:hi].mean(axis=0)
        out["saturated_before"] = [{"joint": int(j) + 1, "share": round(float(share[j]), 3)}
                                   for j in np.flatnonzero(share)]
    hit = at[:n].any(axis=1)
    if hit.any():
        # a saturated tick shadows itself and the `after_s` that follow it
        near = np.convolve(hit, np.ones(max(1, int(round(after_s / dt)))))[:n] > 0
        clear = e[:n][~near]
        out["e_max_unsaturated"] = float(clear.max()) if len(clear) else None
        out["clear_share"] = round(float(len(clear) / n), 3)
    return out


def describe_saturation(diagnosis: list[dict]) -> str:
    """One line per saturating joint, for the report."""
    parts = []
    for d in diagnosis:
        parts.append(f"joint {d['joint']}: {d['fraction']:.1%} of ticks from t = {d['first_s']:.2f} s; slow part "
                     f"{d['slow_share']:.0%} of its {d['limit']:g} N m, ripple {d['ripple_rms']:.1f} N m RMS"
                     + (f" at {d['ripple_hz']:.0f} Hz" if d["ripple_hz"] is not None else ""))
    return "; ".join(parts)


def target_misses(name: str, controller: str, m: dict[str, dict[str, float]]) -> list[dict]:
    """Where this run is above the paper's own figure for this controller: signal, metric,
    ours, the paper's, and by how much (ours / paper - 1)."""
    out = []
    for s, row in PAPER.get(name, {}).get(controller, {}).items():
        for k, ref in row.items():
            got = m.get(s, {}).get(k)
            if got is not None and got > ref:
                out.append({"signal": s, "metric": k, "ours": got, "paper": ref, "over": round(got / ref - 1, 3)})
    return out


def _with_peak(miss: dict, E: dict, t: np.ndarray, tau: np.ndarray, lim: np.ndarray | None) -> dict:
    """An e_max miss with its peak_context (the others are whole-run averages)."""
    if miss["metric"] != "e_max":
        return miss
    return {**miss, **peak_context(E[miss["signal"]], t, tau, np.zeros(7) if lim is None else lim)}


def describe_miss(x: dict, value) -> str:
    """One miss for the report: by how much, and for a peak, when and beside which saturation."""
    text = f"{x['signal']} {x['metric']} {value(x['signal'], x['ours'])} against {value(x['signal'], x['paper'])} " \
           f"(+{x['over']:.0%})"
    if "at_s" in x:
        text += f" at t = {x['at_s']:.2f} s"
        sat = x["saturated_before"]
        if sat:
            text += ", " + ", ".join(f"joint {d['joint']} at its limit in {d['share']:.0%}" for d in sat) + \
                " of the 0.2 s before"
        if x["e_max_unsaturated"] is not None:
            text += (f"; at most {value(x['signal'], x['e_max_unsaturated'])} from 0.5 s after any saturated tick "
                     f"on ({x['clear_share']:.0%} of the run)")
    return text


def _fmt(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    return f"{v * 1e3:.3f}" if unit == "mm" else f"{v:.2e}"


def table_md(results: list[dict[str, Any]], metric_names: tuple[str, ...] = ("e_max", "l1", "rms")) -> str:
    """A Markdown table of one experiment's results (rows: controllers, ours then the
    paper's), columns signal x metric. Lengths in mm, angles in rad."""
    exp = experiment(results[0]["experiment"])
    units = {s: ("rad" if s.startswith("joint") else "mm") for s in exp.signals}
    head = ["controller"] + [f"{s} {m} [{units[s]}]" for s in exp.signals for m in metric_names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        cells = [f"**{r['controller']}** (ours{'' if r['stable'] else ', UNSTABLE'}"
                 f"{', measured' if r['errors'] != 'true' else ''})"]
        cells += [_fmt(r["metrics"][s][m], units[s]) for s in exp.signals for m in metric_names]
        lines.append("| " + " | ".join(cells) + " |")
    for c, row in PAPER.get(exp.name, {}).items():
        cells = [f"{c} (paper)"] + [_fmt(row.get(s, {}).get(m), units[s]) for s in exp.signals for m in metric_names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], out: Path) -> list[Path]:
    """PNG figures like the paper's: desired vs actual, errors, joint positions, EE and MP
    paths, adaptive estimates against their bounds. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    S = res["series"]
    t, tag = S["t"], f"{res['experiment']} / {res['controller']} ({res['scenario']})"
    files = []

    def save(fig, name):
        p = out / f"{name}.png"
        fig.suptitle(tag)
        fig.tight_layout()
        fig.savefig(p, dpi=90)
        plt.close(fig)
        files.append(p)

    sigs = list(S["E"])
    fig, axs = plt.subplots(len(sigs), 1, figsize=(7, 1.9 * len(sigs)), sharex=True, squeeze=False)
    for ax, s in zip(axs[:, 0], sigs, strict=True):
        if s.startswith("joint"):
            j = int(s[5:]) - 1
            d, a, u = S["desired_q"][:, j], S["q"][:, j], "rad"
        elif s.startswith("ee_"):
            i = "xyz".index(s[3])
            d, a, u = S["desired_ee"][:, i], S["ee"][:, i], "m"
        else:
            i = "xy".index(s[3])
            d, a, u = S["desired_pose"][:, i], S["pose"][:, i], "m"
        ax.plot(t, d, "k--", lw=1, label="desired")
        ax.plot(t, a, "C0", lw=1, label="actual")
        ax.set_ylabel(f"{s} [{u}]")
    axs[0, 0].legend(loc="best", fontsize=7)
    axs[-1, 0].set_xlabel("t [s]")
    save(fig, "desired_vs_actual")

    fig, axs = plt.subplots(len(sigs), 1, figsize=(7, 1.9 * len(sigs)), sharex=True, squeeze=False)
    for ax, s in zip(axs[:, 0], sigs, strict=True):
        scale, u = (1.0, "rad") if s.startswith("joint") else (1e3, "mm")
        ax.plot(t, S["E"][s] * scale, "C3", lw=0.8)
        ax.set_ylabel(f"e {s} [{u}]")
        ax.grid(alpha=0.3)
    axs[-1, 0].set_xlabel("t [s]")
    save(fig, "errors")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for j in range(S["q"].shape[1]):
        ax.plot(t, S["q"][:, j], lw=1, label=f"q{j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint position [rad]")
    ax.legend(ncol=7, fontsize=7)
    save(fig, "joint_positions")

    fig, axs = plt.subplots(1, 2, figsize=(9, 4))
    de = S["desired_ee"]
    if np.all(np.isnan(de)):
        axs[0].plot(S["ee"][:, 0], S["ee"][:, 1], "C0", lw=1, label="actual")
    else:
        axs[0].plot(de[:, 0], de[:, 1], "k--", lw=1, label="desired")
        axs[0].plot(S["ee"][:, 0], S["ee"][:, 1], "C0", lw=1, label="actual")
    axs[0].set_title("EE path (world x-y)")
    axs[0].set_xlabel("x [m]")
    axs[0].set_ylabel("y [m]")
    axs[0].axis("equal")
    axs[0].legend(fontsize=7)
    dp = S["desired_pose"]
    axs[1].plot(dp[:, 0], dp[:, 1], "k--", lw=1, label="desired / nominal")
    axs[1].plot(S["pose"][:, 0], S["pose"][:, 1], "C2", lw=1, label="actual")
    axs[1].set_title("MP path (world x-y)")
    axs[1].set_xlabel("x [m]")
    axs[1].axis("equal")
    axs[1].legend(fontsize=7)
    save(fig, "paths")

    fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, role in zip(axs, ("arm", "platform"), strict=True):
        rows = S["telemetry"].get(role, [])
        ax.set_title(f"{role}: adaptive estimates, normalised to their bounds", fontsize=9)
        if not rows:
            ax.text(0.5, 0.5, "no adaptive estimates", ha="center", transform=ax.transAxes)
            continue
        tt = np.array([r[0] for r in rows])
        if "theta_hat" in rows[0][1]:  # VDC: (theta - lower) / (upper - lower) in [0, 1]
            th = np.array([r[1]["theta_hat"] for r in rows])
            lo, hi = rows[0][1]["theta_lower"], rows[0][1]["theta_upper"]
            span = np.where(np.isfinite(hi - lo) & (hi - lo > 0), hi - lo, np.nan)
            ax.plot(tt, (th - lo) / span, lw=0.6)
        else:
            pairs = [("est_k_hat", "est_k_hat_upper"), ("est_b_hat", "est_b_hat_upper"),
                     ("est_w_max_abs", "est_w_bound"), ("est_i_term", "est_i_limit")]
            shown = [(a, b) for a, b in pairs if a in rows[0][1]]
            for a, b in shown:
                v = np.array([r[1][a] for r in rows]) / rows[0][1][b]
                ax.plot(tt, v, lw=0.8, label=a[4:])
            if not shown:  # a role without estimates (the baselines' platform PD)
                ax.text(0.5, 0.5, "no adaptive estimates", ha="center", transform=ax.transAxes)
                continue
            ax.legend(fontsize=7)
        ax.axhline(1.0, color="r", lw=0.8)
        ax.axhline(0.0 if "theta_hat" in rows[0][1] else -1.0, color="r", lw=0.8)
    axs[-1].set_xlabel("t [s]")
    save(fig, "estimates")
    return files


def write_outputs(res: dict[str, Any], out: Path) -> list[Path]:
    """metrics.json, table.md and the PNGs of one run into `out`."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(summary(res), indent=2) + "\n")
    (out / "table.md").write_text(f"# {res['experiment']} ({experiment(res['experiment']).section}), "
                                  f"scenario {res['scenario']}, {res['duration_s']:g} s, {res['errors']} errors\n\n"
                                  + table_md([res]))
    return [out / "metrics.json", out / "table.md", *plot(res, out)]


ProgressFactory = Callable[[str, float], Progress]
