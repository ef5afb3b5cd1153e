"""Where a tick's CPU goes: py-spy samples of the loop, sorted into nodes and categories.

    python -m benchmarks.budget --topology inprocess --duration 10            # one process
    python -m benchmarks.budget --topology separate --duration 20             # four processes
    python -m benchmarks.budget --raw profile.txt                             # an existing py-spy raw file
    python -m benchmarks.budget --threads --topology separate --duration 10   # CPU per thread, no py-spy

Needs py-spy (`pip install py-spy`; not a dependency). Prints one JSON line. A sample's node
is the innermost node step on its stack (services/nodes/<node>.py), else "runtime" (the
bus, the scheduler, the host's callbacks); its category is decided by the innermost frame
of a known file (`CATEGORIES`, first match from the leaf): a numpy call made by the arm law
counts as "law". In process the shares times the process's CPU per tick (measured in the
same run, as `wmm bench loop` does) give ms per tick. For node processes each process gets
its own table over its Python samples, and "python_ms_per_tick" (samples / rate / ticks)
beside its /proc CPU per tick: the difference is zenoh's own threads (no Python frames).
docs/performance.md has the figures and how to read them.
"""

from __future__ import annotations

import argparse
import json
import linecache
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

# (category, test on (function, file, source line)), innermost matching frame wins.
CATEGORIES: tuple[tuple[str, object], ...] = (
    ("startup", lambda f, p, s: "numba/core" in p or "importlib" in p),
    ("mujoco", lambda f, p, s: p.endswith("plant_sim/plant.py") and "mujoco.mj" in s),
    ("telemetry", lambda f, p, s: "telemetry" in f.lower() or p.endswith("vdc_core/stability.py")),
    ("sensors_noise", lambda f, p, s: p.endswith(("plant_sim/noise.py",)) or (
        p.endswith("plant_sim/plant.py") and f.split(".")[-1].split("<")[0] in (
            "_measure", "_sense", "_exact_flat", "_truth_from", "_state_from", "_localisation",
            "_true_wheel_rate"))),
    ("plant_step", lambda f, p, s: p.startswith("plant_sim/")),
    ("message_make", lambda f, p, s: p.endswith("services/messages.py") and (
        f.startswith(("Message.make", "Message.from_flat", "_views", "_ro")) or "make" in f.split(".")[0])),
    ("encode_decode", lambda f, p, s: p.endswith("services/messages.py") or p.startswith("msgpack/")),
    ("law", lambda f, p, s: p.startswith("vdc_core/")),
    ("scheduler_routing", lambda f, p, s: p.endswith(("services/scheduler.py", "services/routing.py",
                                                       "services/inprocess.py"))),
    ("zenoh_put", lambda f, p, s: p.endswith("services/host_outbox.py") and f.endswith(".publish") and "put(" in s),
    ("channel_poll", lambda f, p, s: p.endswith("services/host_inbox.py") and ("_channels" in f)),
    ("waits", lambda f, p, s: p.endswith("threading.py") and f.startswith(("Condition.wait", "Event.wait"))),
    ("native_thread", lambda f, p, s: p.endswith("threading.py") and f == "Thread.run"),
    ("host", lambda f, p, s: p.endswith(("services/host.py", "services/clock.py", "services/watchdog.py",
                                         "faultsuite/faultinject.py", "services/control_plane.py",
                                         "services/host_api.py", "services/host_telemetry.py",
                                         "services/host_inbox.py", "services/host_outbox.py"))),
    ("node_glue", lambda f, p, s: p.startswith("services/nodes/")),
    ("zenoh_python", lambda f, p, s: p.startswith("zenoh/")),
)
FRAME = re.compile(r"^(?P<func>.*) \((?P<path>.*):(?P<line>\d+)\)$")
ROOT = Path(__file__).resolve().parents[1]


def _short(path: str) -> str:
    """A frame's file relative to the repository or site-packages ('plant_sim/plant.py')."""
    for marker in ("site-packages/", str(ROOT) + "/"):
        if marker in path:
            return path.split(marker, 1)[1]
    return path


def _frames(stack: str) -> list[tuple[str, str, str]]:
    out = []
    for fr in stack.split(";"):
        m = FRAME.match(fr.strip())
        if m is None:
            out.append((fr.strip(), "", ""))
            continue
        full = m["path"]
        src = linecache.getline(full if os.path.isabs(full) else str(ROOT / full), int(m["line"])) or ""
        out.append((m["func"], _short(full), src))
    return out


def classify(stack: str) -> tuple[str, str]:
    """(node, category) of one py-spy raw stack (root first, ';'-separated)."""
    frames = _frames(stack)
    node = "runtime"
    for func, path, _ in reversed(frames):
        m = re.match(r"services/nodes/(plant|arm|platform|admittance)\.py$", path)
        if m and func.endswith(".step") or (m and func.split(".")[-1] in ("_publish", "_held")):
            node = m.group(1)
            break
    for func, path, src in reversed(frames):
        for cat, test in CATEGORIES:
            if test(func, path, src):  # type: ignore[operator]
                return node, cat
    return node, "other"


def read_raw(path: str, keep: str | None = None) -> dict[tuple[str, str], int]:
    """Samples per (node, category) of a py-spy raw file; `keep`: only stacks containing it."""
    c: Counter = Counter()
    for line in Path(path).read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit() or (keep and keep not in stack):
            continue
        c[classify(stack)] += int(n)
    return dict(c)


def table(samples: dict[tuple[str, str], int], ms_per_sample: float | None = None) -> dict:
    """{"shares": {node: {category: %}}, "node_shares": {node: %}, "category_shares": {...}}
    (+ the same in ms per tick when `ms_per_sample` is given); "startup" samples excluded."""
    run = {k: v for k, v in samples.items() if k[1] != "startup"}
    tot = sum(run.values()) or 1
    by_node: dict[str, dict[str, float]] = defaultdict(dict)
    node_tot: Counter = Counter()
    cat_tot: Counter = Counter()
    for (node, cat), n in sorted(run.items()):
        by_node[node][cat] = round(100.0 * n / tot, 1)
        node_tot[node] += n
        cat_tot[cat] += n
    out = {"samples": tot,
           "node_shares": {k: round(100.0 * v / tot, 1) for k, v in node_tot.most_common()},
           "category_shares": {k: round(100.0 * v / tot, 1) for k, v in cat_tot.most_common()},
           "shares": dict(by_node)}
    if ms_per_sample is not None:
        out["node_ms_per_tick"] = {k: round(v * ms_per_sample, 4) for k, v in node_tot.most_common()}
        out["ms_per_tick"] = {node: {cat: round(n * ms_per_sample, 4) for (nd, cat), n in sorted(run.items())
                                     if nd == node} for node in node_tot}
    return out


def _pyspy() -> str:
    exe = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
    if not Path(exe).exists():
        raise SystemExit("benchmarks.budget: py-spy not found (pip install py-spy)")
    return exe


def child_inprocess(duration: float, wire: bool, out: str) -> None:
    """The profiled process: `wmm bench loop --topology inprocess`'s run; its JSON to `out`."""
    from benchmarks.loop import bench_inprocess

    Path(out).write_text(json.dumps(bench_inprocess(duration, "delayed", wire=wire)))


def budget_inprocess(duration: float, rate: int, wire: bool, keep: bool = False) -> dict:
    tmp = tempfile.mkdtemp(prefix="wmm-budget-")
    raw, res = str(Path(tmp) / "ip.raw"), str(Path(tmp) / "bench.json")
    cmd = [_pyspy(), "record", "-r", str(rate), "-f", "raw", "-o", raw, "--", sys.executable, "-m",
           "benchmarks.budget", "--child", res, "--duration", str(duration)] + ([] if wire else ["--no-wire"])
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bench = json.loads(Path(res).read_text())
    samples = read_raw(raw, keep="Router.drain")  # the ticks only (not the imports, the model build)
    cpu = bench["cpu_ms_per_tick"]["total"]
    tot = sum(v for k, v in samples.items() if k[1] != "startup") or 1
    out = {"topology": "inprocess", "wire": wire, "rt_factor": bench["rt_factor"], "cpu_ms_per_tick": cpu,
           "step_ms_per_tick": bench["step_ms_per_tick"], **table(samples, cpu / tot)}
    _done(tmp, keep, out)
    return out


def _sampled_set(topology: str, duration: float, tag: str, watcher) -> tuple[dict, list[str]]:
    """Run `topology` in lockstep for `duration` [s] with a CpuSampler and `watcher(sampler,
    ticks)` in a thread beside it. Returns (run_set's result with "n_groups", process names)."""
    from benchmarks.loop import CpuSampler
    from services.launch import endpoint, free_port_base, run_set
    from services.nodes import parse_topology

    groups = parse_topology(topology)
    names = ["+".join(g) for g in groups]
    robot, base = f"{tag}{os.getpid()}", free_port_base(len(groups))
    ticks = int(round(duration * 1e3))
    sampler = CpuSampler(robot, [endpoint(base + i) for i in range(len(groups))], names)
    sampler.thread.start()
    w = threading.Thread(target=watcher, args=(sampler, ticks), daemon=True)
    w.start()
    try:
        res = run_set(groups, "lockstep", duration, ["--schedule", "delayed"], robot=robot, port_base=base)
    finally:
        sampler.stop.set()
        sampler.thread.join(timeout=10.0)
        w.join(timeout=60.0)
    res["n_groups"] = len(groups)
    return res, names


def budget_separate(duration: float, rate: int, topology: str, keep: bool = False) -> dict:
    """Node processes in lockstep; py-spy attached to each from 20 % to 80 % of the run's ticks."""
    from benchmarks.loop import proc_cpu_s, summarize_lockstep

    tmp = tempfile.mkdtemp(prefix="wmm-budget-")
    win: dict = {}

    def profile(sampler, ticks: int) -> None:
        names = sampler.groups  # the process names
        while not sampler.stop.is_set() and sampler.tick < 0.2 * ticks:
            time.sleep(0.05)
        pids = dict(sampler.pids)
        if sampler.stop.is_set() or len(pids) < len(names):
            return
        spies = {g: subprocess.Popen([_pyspy(), "record", "--pid", str(p), "-r", str(rate), "-f", "raw",
                                      "-o", str(Path(tmp) / f"{g}.raw"), "--nonblocking", "--gil"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for g, p in pids.items()}
        win["k0"], win["cpu0"] = sampler.tick, {g: proc_cpu_s(p) for g, p in pids.items()}
        while not sampler.stop.is_set() and sampler.tick < 0.8 * ticks:
            time.sleep(0.05)
        win["k1"], win["cpu1"] = sampler.tick, {g: proc_cpu_s(p) for g, p in pids.items()}
        for s in spies.values():
            s.send_signal(2)  # SIGINT: py-spy writes its file and exits
        for s in spies.values():
            s.wait(timeout=30)

    res, names = _sampled_set(topology, duration, "budget", profile)
    summ = summarize_lockstep(res["reports"], res["n_groups"])
    out: dict = {"topology": topology, "rt_factor": summ.get("rt_factor"), "processes": {}}
    if "k1" not in win or win["k1"] <= win["k0"]:
        out["error"] = "no profile window (the run ended before 80 % of its ticks was seen)"
        return out
    n = win["k1"] - win["k0"]
    out["window_ticks"] = n
    for g in names:
        raw = Path(tmp) / f"{g}.raw"
        samples = read_raw(str(raw)) if raw.exists() else {}
        cpu = None
        if win["cpu0"].get(g) is not None and win["cpu1"].get(g) is not None:
            cpu = round((win["cpu1"][g] - win["cpu0"][g]) / n * 1e3, 4)
        tot = sum(v for k, v in samples.items() if k[1] != "startup")
        py = round(tot / rate / n * 1e3, 4)
        out["processes"][g] = {"cpu_ms_per_tick": cpu, "python_ms_per_tick": py, **table(samples, py / (tot or 1))}
    _done(tmp, keep, out)
    return out


def _done(tmp: str, keep: bool, out: dict) -> None:
    if keep:
        out["raw_dir"] = tmp
    else:
        shutil.rmtree(tmp, ignore_errors=True)


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU [s] of every thread of `pid` by thread name (digits stripped: rx-0, rx-1 -> "rx"),
    user and system apart: {"python user": ..., "python sys": ..., "rx user": ...}."""
    out: dict[str, float] = defaultdict(float)
    from benchmarks.loop import CLK_TCK

    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {}
    for t in tids:
        try:
            with open(f"/proc/{pid}/task/{t}/stat", "rb") as f:
                raw = f.read()
        except OSError:
            continue
        name = raw[raw.index(b"(") + 1:raw.rindex(b")")].decode(errors="replace").rstrip("0123456789-_")
        fields = raw[raw.rindex(b")") + 2:].split()
        out[f"{name} user"] += int(fields[11]) / CLK_TCK
        out[f"{name} sys"] += int(fields[12]) / CLK_TCK
    return dict(out)


def threads_separate(duration: float, topology: str) -> dict:
    """CPU per tick of each node process's threads, from 30 % to 80 % of a lockstep run."""
    from benchmarks.loop import summarize_lockstep

    snap: dict = {}

    def watch(sampler, ticks: int) -> None:
        for frac, tag in ((0.3, "a"), (0.8, "b")):
            while not sampler.stop.is_set() and sampler.tick < frac * ticks:
                time.sleep(0.05)
            if sampler.stop.is_set():
                return
            snap[tag] = (sampler.tick, {g: thread_cpu_s(p) for g, p in sampler.pids.items()})

    res, _ = _sampled_set(topology, duration, "threads", watch)
    rt = summarize_lockstep(res["reports"], res["n_groups"]).get("rt_factor")
    out: dict = {"topology": topology, "rt_factor": rt}
    if "b" not in snap or snap["b"][0] <= snap["a"][0]:
        out["error"] = "no window (the run ended before 80 % of its ticks was seen)"
        return out
    (k0, a), (k1, b) = snap["a"], snap["b"]
    n = k1 - k0
    out["window_ticks"] = n
    out["ms_per_tick"] = {g: {k: round((b[g].get(k, 0.0) - v) / n * 1e3, 4) for k, v in sorted(a[g].items())
                              if b[g].get(k, 0.0) - v > 0} for g in a}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.budget")
    p.add_argument("--topology", default="inprocess", help="inprocess | separate | groups 'plant+arm,...'")
    p.add_argument("--duration", type=float, default=10.0, help="sim seconds")
    p.add_argument("--rate", type=int, default=250, help="py-spy samples per second")
    p.add_argument("--no-wire", action="store_true", help="in process: no encode/decode of the messages")
    p.add_argument("--raw", default=None, help="classify this py-spy raw file instead of running")
    p.add_argument("--threads", action="store_true",
                   help="node processes: CPU per tick of each process's threads (no py-spy), user and system")
    p.add_argument("--keep", action="store_true", help="keep the py-spy raw files (their folder in the JSON)")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        child_inprocess(a.duration, not a.no_wire, a.child)
        return 0
    if a.raw:
        out = table(read_raw(a.raw))
    elif a.threads:
        out = threads_separate(a.duration, "separate" if a.topology == "inprocess" else a.topology)
    elif a.topology == "inprocess":
        out = budget_inprocess(a.duration, a.rate, not a.no_wire, a.keep)
    else:
        out = budget_separate(a.duration, a.rate, a.topology, a.keep)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
