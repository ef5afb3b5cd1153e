"""`wmm experiment NAME --controller C` and `wmm report --out DIR` (services.experiments)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from services.experiments import (
    EXPERIMENTS,
    TOPOLOGIES,
    describe_miss,
    describe_saturation,
    run_experiment,
    summary,
    table_md,
    write_outputs,
)
from services.nodes import SCHEDULES
from services.nodes.baseline import CONTROLLERS


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm experiment", description="run one of the paper's Section V experiments "
                                "with one controller on the same plant, scored on true errors")
    p.add_argument("name", choices=tuple(EXPERIMENTS), help="joint (eq. 87) | ee (V-C) | dual1 | dual2 (V-D)")
    p.add_argument("--controller", choices=CONTROLLERS, default="vdc")
    p.add_argument("--scenario", default=None, help="scenario file or shipped name (default: realistic)")
    p.add_argument("--duration", type=float, default=None, help="run length [s] (default: the experiment's)")
    p.add_argument("--out", default=None, help="write metrics.json, table.md and PNG plots here")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object last on stdout")
    p.add_argument("--topology", default="inprocess",
                   help=f"{' | '.join(TOPOLOGIES)} | process groups 'plant+arm,platform,admittance'")
    p.add_argument("--schedule", choices=tuple(SCHEDULES), default="delayed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help="record every message that crossed a cut to MCAP (wmm replay plays it; in-process runs)")
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)
    try:
        res = run_experiment(a.name, a.controller, a.scenario, a.duration, a.topology, a.schedule,
                             progress=not a.no_progress, record=a.record)
    except (ValueError, FileNotFoundError) as e:
        print(f"wmm experiment: {e}", file=sys.stderr)
        return 2
    if a.record:
        print(f"recorded {a.record}", file=sys.stderr)
    if a.out:
        for f in write_outputs(res, Path(a.out)):
            print(f"wrote {f}", file=sys.stderr)
    if not res["stable"]:
        print(f"wmm experiment: NOT STABLE: {'; '.join(res['reasons'])}", file=sys.stderr)
    if a.json:
        print(json.dumps(summary(res)))
    else:
        print(table_md([res]))
    return 0 if res["stable"] else 1


def _value(signal: str, v: float) -> str:
    return f"{v:.2e} rad" if signal.startswith("joint") else f"{v * 1e3:.2f} mm"


def tune_main(argv: list[str]) -> int:
    from services.baseline_tuning import main as tune

    return tune(argv)


def report_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmm report", description="every experiment with every controller: one "
                                "Markdown report with tables and plots")
    p.add_argument("--out", required=True, help="report directory (report.md, one folder per run)")
    p.add_argument("--scenario", default=None)
    p.add_argument("--experiments", default=",".join(EXPERIMENTS))
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--duration", type=float, default=None, help="override every run's length [s] (smoke runs)")
    p.add_argument("--no-progress", action="store_true")
    return p


def report_main(argv: list[str]) -> int:
    a = report_parser().parse_args(argv)
    out = Path(a.out)
    exps = [e for e in a.experiments.split(",") if e]
    ctrls = [c for c in a.controllers.split(",") if c]
    for n in exps:
        if n not in EXPERIMENTS:
            print(f"wmm report: unknown experiment {n!r}; valid: {', '.join(EXPERIMENTS)}", file=sys.stderr)
            return 2
    for c in ctrls:
        if c not in CONTROLLERS:
            print(f"wmm report: unknown controller {c!r}; valid: {', '.join(CONTROLLERS)}", file=sys.stderr)
            return 2
    lines = ["# VDC against the baselines: the paper's Section V in simulation", "",
             f"Scenario `{a.scenario or 'realistic'}`; errors on the plant's exact state unless marked "
             "*measured*. Lengths in mm, angles in rad. e_max, l1, rms are the paper's e_M, L1[e], L2[e] "
             "(docs/baselines.md).", ""]
    everything = {}
    ok = True
    for n in exps:
        results = []
        for c in ctrls:
            r = run_experiment(n, c, a.scenario, a.duration, progress=not a.no_progress)
            write_outputs(r, out / n / c)
            results.append(r)
            everything[f"{n}/{c}"] = summary(r)
            ok &= r["stable"]
        lines += [f"## {n}: {EXPERIMENTS[n].section}", "", table_md(results), ""]
        for r in results:
            if not r["stable"]:
                why = describe_saturation(r["saturation"])
                lines.append(f"- **{r['controller']} not stable**: {'; '.join(r['reasons'])}"
                             + (f". Measured: {why}" if why else ""))
            if r["misses"]:
                lines.append(f"- **{r['controller']} above the paper's figure**: "
                             + "; ".join(describe_miss(x, _value) for x in r["misses"]))
        lines += ["", f"![{n} errors, vdc]({n}/{ctrls[0]}/errors.png) ![{n} paths]({n}/{ctrls[0]}/paths.png)", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(everything, indent=2) + "\n")
    print(f"wrote {out / 'report.md'}", file=sys.stderr)
    return 0 if ok else 1
