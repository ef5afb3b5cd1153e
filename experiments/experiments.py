"""The paper's Section V experiments through the service nodes, scored on true errors.

    res = run_experiment("joint", "vdc")            # in-process lockstep, realistic scenario
    res.metrics["joint2"]["rms"]                    # [rad]
    res.to_json()                                   # the `wmm experiment --json` line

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

The arm's torque command is scored too (`torque_quality`), on every cmd/arm/torque the arm
sent, per joint against its rated torque (`RATED_TORQUE`, the joints' URDF effort `tau_effort`,
39 / 9 N m: the lower of Kinova's two published figures, below the 39 / 13 N m bound):
    tau_hf_rms   = RMS of the command's content above 50 Hz [N m] (mean removed, FFT over
                   the run at 1 kHz, bins <= 50 Hz zeroed, inverse FFT)
    tau_hf_share = tau_hf_rms / rated torque
    dtau_rms     = sqrt((1/(N-1)) sum_k (tau_{k+1} - tau_k)^2)   [N m per tick]
    saturated_share = share of ticks at the joint's torque bound (`TORQUE_LIMIT`, tau_limit)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import scenarios
from experiments.diagnosis import peak_context, saturation_diagnosis
from experiments.records import (
    ExperimentResult,
    JointTorque,
    Series,
    TargetMiss,
    TorqueSummary,
)
from services import keys
from services.commands.common import Progress, progress_due
from services.nodes import NodeConfig
from services.nodes.baseline import CONTROLLER_KINDS, make_controller_node, node_factory
from vdc_core.baselines.controllers import BaselineGains
from vdc_core.robot_params import CONTROL_DT, ROBOT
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
RATED_TORQUE = np.array([j.tau_effort for j in ROBOT.arm_joints])  # the share's denominator [N m]
TORQUE_LIMIT = np.array([j.tau_limit for j in ROBOT.arm_joints])  # the commands' bound [N m]
TORQUE_F_CUT_HZ = 50.0  # a torque command's content above this is its high-frequency part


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


def torque_quality(tau: np.ndarray, rated: np.ndarray, limit: np.ndarray | None = None, dt: float = CONTROL_DT,
                   f_cut: float = TORQUE_F_CUT_HZ) -> dict[str, np.ndarray]:
    """How a torque command is as a product, per joint (module docstring).

    Args:
        tau: (N, n) the commands, one row per tick [N m]. rated: (n,) [N m].
        limit: (n,) the torque limit for the saturated share (default: `rated`).
        dt: the command period [s]; f_cut: the high-frequency band starts above it [Hz].
    Returns:
        {"tau_hf_rms" [N m], "tau_hf_share", "dtau_rms" [N m per tick], "saturated_share"}, each (n,).
        The content above f_cut: the mean removed, rfft over the N commands, bins at or
        below f_cut zeroed, the inverse transform's RMS. A run of N < 2 commands has none.
    """
    T = np.asarray(tau, dtype=float)
    rated = np.asarray(rated, dtype=float)
    lim = rated if limit is None else np.asarray(limit, dtype=float)
    n = len(T)
    if n < 2:
        z = np.zeros(T.shape[1] if T.ndim == 2 else len(rated))
        return {"tau_hf_rms": z, "tau_hf_share": z.copy(), "dtau_rms": z.copy(),
                "saturated_share": np.mean(np.abs(T) >= lim - 1e-9, axis=0) if n else z.copy()}
    hf = np.sqrt(np.mean(high_frequency(T, dt, f_cut) ** 2, axis=0))
    return {"tau_hf_rms": hf, "tau_hf_share": hf / rated,
            "dtau_rms": np.sqrt(np.mean(np.diff(T, axis=0) ** 2, axis=0)),
            "saturated_share": np.mean(np.abs(T) >= lim - 1e-9, axis=0)}


def high_frequency(tau: np.ndarray, dt: float = CONTROL_DT, f_cut: float = TORQUE_F_CUT_HZ) -> np.ndarray:
    """The content above f_cut [Hz] of each column of `tau` (N, n): the mean removed, rfft
    over the N rows, the bins at or below f_cut zeroed, the inverse transform."""
    T = np.asarray(tau, dtype=float)
    F = np.fft.rfft(T - T.mean(axis=0), axis=0)
    F[np.fft.rfftfreq(len(T), dt) <= f_cut] = 0.0
    return np.fft.irfft(F, n=len(T), axis=0)


def torque_summary(tau: np.ndarray, limit: np.ndarray | None = None) -> TorqueSummary | None:
    """The arm's torque command: per joint (1-based) its rating, tau_hf_rms, tau_hf_share,
    dtau_rms and saturated_share (`torque_quality`); None without commands (a distributed
    run records none)."""
    T = np.asarray(tau, dtype=float)
    if T.ndim != 2 or len(T) == 0:
        return None
    q = torque_quality(T, RATED_TORQUE, limit)
    return TorqueSummary(TORQUE_F_CUT_HZ, CONTROL_DT, int(len(T)), tuple(
        JointTorque(j + 1, float(RATED_TORQUE[j]), **{k: float(v[j]) for k, v in q.items()})
        for j in range(T.shape[1])))


def _run_inprocess(cfg: NodeConfig, controller: str, ref: Reference, exp: Experiment,
                   progress: Progress | None, record: str | None = None,
                   baseline_gains: BaselineGains | None = None, record_format: str = "raw") -> dict[str, Any]:
    from record_replay.record import open_recording
    from services.inprocess import InProcessBus
    from services.messages import Telemetry

    nodes = [make_controller_node(controller, n, cfg, gains=baseline_gains,
                                  **({"record": True} if n == "plant" else {}))
             for n in ("plant", "platform", "arm", "admittance")]
    plant = nodes[0]
    tel: dict[str, list] = {"t": [], "arm": [], "platform": []}
    mcap = open_recording(record, record_format) if record else None  # record_replay.record's formats
    t0_ns = time.time_ns()
    for n in nodes[1:3]:
        n.tel_every = 50  # 20 Hz: the estimates for the plots

        def grab(node, k, _n=n):
            if node.telemetry_due(k) and node.telemetry:
                arrays = {a: np.array(v, dtype=float) for a, v in node.telemetry.items()}
                tel[_n.name].append((k * CONTROL_DT, arrays))
                if mcap is not None:  # the VPFs, errors and estimates, as a host publishes them
                    mcap.write(keys.telemetry(RECORD_ROBOT, _n.name),
                               Telemetry(tick=k, t=k * CONTROL_DT, src=_n.name, node=_n.name,
                                         arrays={a: np.atleast_1d(v) for a, v in arrays.items()}),
                               t0_ns + k * 1_000_000)
        n.after_step = grab
    taus: list[np.ndarray] = []

    def sink(stream, m):
        if mcap is not None:  # log time: the simulated clock from the start (replays at sim speed)
            mcap.write(keys.key(RECORD_ROBOT, stream), m, t0_ns + int(round(m.t * 1e9)))
        if stream == keys.ARM_TORQUE:
            taus.append(np.asarray(m.tau, dtype=float))
        elif stream == keys.TRUTH and progress is not None and progress_due(progress, m.t):  # the error only when drawn
            d = ref.desired(m.t)
            err = np.abs(d.q - m.q) if d.mode == "joint" else np.abs(d.x_ee - m.ee_pose[:3])
            progress.update(m.t, float(err.max()))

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
                   stream=None, record: str | None = None, baseline_gains: BaselineGains | None = None,
                   record_format: str = "raw") -> ExperimentResult:
    """Run one experiment with one controller; the result the JSON and the plots come from.

    `record`: an MCAP file that gets every message that crossed a cut (record_replay.record's
    layout, keys under wmm/default/, log time = the simulated clock); in-process runs only.
    `baseline_gains`: replaces a baseline's shipped gains (in-process runs; the tuning scan).
    `record_format`: "raw" (msgpack, `wmm replay` plays it), "foxglove" or "ros2"
    (services.ecosystem, docs/foxglove.md).

    Returns:
        an `ExperimentResult`: the verdict (stable, reasons), errors ("true" | "measured"),
        metrics {signal: {e_max, l1, rms}}, saturated_fraction, the saturation diagnosis,
        the arm's command per joint (`torque_summary`; None in a distributed run), the
        misses against the paper, wall_s, and the series for the plots; its `to_json()` is
        the `--json` line.
    """
    from services.nodes import schedule_fields

    exp = experiment(name)
    if controller not in CONTROLLER_KINDS:
        raise ValueError(f"unknown controller {controller!r}; valid: {', '.join(CONTROLLER_KINDS)}")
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
        run = _run_inprocess(cfg, controller, ref, exp, bar, record, baseline_gains, record_format)
    else:
        run = _run_separate(replace(cfg), controller, topology, schedule)
    if bar is not None:
        bar.update(float(cfg.duration), None, force=True)
        bar.close()
    st = run["states"]
    t = np.array([s.t for s in st])
    # the sensors' states (no truth: a distributed run) give the link side estimated from theta
    q = np.array([s.q_est if run["errors"] == "measured" else s.q for s in st])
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
    sat, diagnosis, T, lim = 0.0, (), np.zeros((0, 7)), None
    if run["tau"]:
        T = np.array(run["tau"])
        lim = np.asarray(run["tau_limit"] if run["tau_limit"] is not None else TORQUE_LIMIT)
        sat = float(np.mean(np.any(np.abs(T) >= lim - 1e-9, axis=1)))
        diagnosis = saturation_diagnosis(T, lim)
        if sat > SATURATION_LIMIT:
            reasons.append(f"torque saturated in {sat:.1%} of ticks (limit {SATURATION_LIMIT:.0%})")
    m = {s: metrics(E[s]) for s in exp.signals}
    series = Series(t=t, q=q, pose=pose, ee=ee, E={s: E[s] for s in exp.signals}, desired_q=E["desired_q"],
                    desired_pose=E["desired_pose"], desired_ee=E["desired_ee"], telemetry=run["telemetry"],
                    tau=np.array(run["tau"]) if run["tau"] else np.zeros((0, 7)))
    return ExperimentResult(
        experiment=name, controller=controller, scenario=str(scenarios.resolve(scenario).stem),
        duration_s=float(cfg.duration), stable=not reasons, metrics=m, errors=run["errors"],
        saturated_fraction=sat, saturation=diagnosis, torque=torque_summary(T, lim),
        misses=tuple(_with_peak(x, E, t, T, lim) for x in target_misses(name, controller, m)),
        reasons=tuple(reasons), wall_s=run["wall_s"], series=series)


def summary(res: ExperimentResult) -> dict[str, Any]:
    """The JSON object of `wmm experiment --json` (no time series): `res.as_dict()`."""
    return res.as_dict()


def target_misses(name: str, controller: str, m: dict[str, dict[str, float]]) -> tuple[TargetMiss, ...]:
    """Where this run is above the paper's own figure for this controller: signal, metric,
    ours, the paper's, and by how much (ours / paper - 1)."""
    out = []
    for s, row in PAPER.get(name, {}).get(controller, {}).items():
        for k, ref in row.items():
            got = m.get(s, {}).get(k)
            if got is not None and got > ref:
                out.append(TargetMiss(s, k, got, ref, round(got / ref - 1, 3)))
    return tuple(out)


def _with_peak(miss: TargetMiss, E: dict, t: np.ndarray, tau: np.ndarray, lim: np.ndarray | None) -> TargetMiss:
    """An e_max miss with its peak_context (the others are whole-run averages)."""
    if miss.metric != "e_max":
        return miss
    return replace(miss, peak=peak_context(E[miss.signal], t, tau, np.zeros(7) if lim is None else lim))

