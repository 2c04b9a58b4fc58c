"""The ``delaylab`` command line.

Exit codes: 0 when the run's expectations hold, 1 when they fail or the run
diverged, 2 for bad input (the message names the field).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np

from delaylab import scenario as scenario_mod

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="delaylab", description="Cloud-robot control under network delay.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario headless in lockstep (simulated time)")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--out", help="output folder (default: runs/<scenario name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scenario field, e.g. --set network.measurement.delay.high=0.3 (repeatable)")
    r.add_argument("--quiet", action="store_true", help="print nothing but errors")
    r.add_argument("--no-recording", action="store_true", help="write no DIR/recording.rrd (and never import rerun)")
    r.add_argument("--viewer", help="also stream the recording: 'spawn' a local viewer, or a viewer URL "
                   "such as rerun+http://127.0.0.1:9876/proxy")
    up = sub.add_parser("up", help="run a scenario in real time: robot, shim and cloud processes over Zenoh")
    up.add_argument("scenario", help="scenario YAML file")
    up.add_argument("--out", help="output folder (default: runs/<scenario name>-rt)")
    up.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    up.add_argument("--no-recording", action="store_true", help="write no recording")
    up.add_argument("--viewer", help="also stream the recording to a viewer URL, or 'spawn'")
    up.add_argument("--quiet", action="store_true", help="print nothing but errors")
    sw = sub.add_parser("sweep", help="run a scenario over a grid of field values and seeds, in parallel")
    sw.add_argument("scenario", help="scenario YAML file")
    sw.add_argument("--grid", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help="a field and its values (repeatable; the first two axes get heat maps)")
    sw.add_argument("--seeds", type=int, default=1, help="seeds per grid point: scenario seed, seed+1, ...")
    sw.add_argument("--out", help="output folder (default: runs/<scenario name>-sweep); rerun to resume")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    sw.add_argument("--jobs", type=int, default=0, help="local worker processes (default: one per core)")
    sw.add_argument("--scheduler", help="address of a running Dask distributed scheduler, e.g. tcp://host:8786")
    sw.add_argument("--metrics", default=",".join(("tracking_rms", "prediction_rms", "diverged")),
                    help="comma-separated metrics to draw as heat maps")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    an = sub.add_parser("analyze", help="linearised delay margins of the scenario's predictors")
    an.add_argument("scenario", help="scenario YAML file")
    an.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    an.add_argument("--json", help="also write the analysis to this JSON file")
    ch = sub.add_parser("chain", help="write the MJCF of an n-link chain (point masses, torque motors)")
    ch.add_argument("--dof", type=int, required=True)
    ch.add_argument("--layout", choices=["planar", "spatial"], default="spatial")
    ch.add_argument("--link-length", type=float, default=0.3)
    ch.add_argument("--mass", type=float, default=0.5)
    ch.add_argument("--out", required=True)
    rep = sub.add_parser("report", help="run the paper's experiments and write REPRODUCTION.md with figures")
    rep.add_argument("scenarios", help="folder of experiment scenarios, e.g. scenarios/paper/")
    rep.add_argument("--out", required=True, help="output folder for REPRODUCTION.md and the figures")
    rep.add_argument("--seeds", type=int, default=10, help="seeds per experiment and delay process (default 10)")
    rep.add_argument("--quick", action="store_true", help="the first 2 seeds only, at full length (what the CI claim checks re-measure)")
    rep.add_argument("--jobs", type=int, default=0, help="parallel processes (default: one per core)")
    return p


def _fmt(x, unit="") -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}{unit}"
    return f"{x}{unit}"


def summary(m: dict) -> str:
    d = m["effective_delay"]
    lines = [
        f"scenario {m['scenario']}  seed {m['seed']}  verdict {m['verdict'].upper()}"
        + (f" at t = {m['diverged_at_s']:.3f} s" if m["diverged_at_s"] is not None else ""),
        f"  {'':28s}{'rms':>12s}{'max':>12s}",
        f"  {'tracking error [rad]':28s}{_fmt(m['tracking_rms']):>12s}{_fmt(m['tracking_max']):>12s}",
        f"  {'prediction error [rad]':28s}{_fmt(m['prediction_rms']):>12s}{_fmt(m['prediction_max']):>12s}",
        f"  {'prediction error [rad/s]':28s}{_fmt(m['prediction_velocity_rms']):>12s}",
        f"  convergence time {_fmt(m['convergence_time_s'], ' s')}   effective delay mean {_fmt(d['mean'], ' s')}"
        f" p99 {_fmt(d['p99'], ' s')} max {_fmt(d['max'], ' s')}",
    ]
    for name, s in m["shadow"].items():
        lines.append(
            f"  shadow {name:21s}{_fmt(s['prediction_rms']):>12s}{_fmt(s['prediction_max']):>12s}"
            f"   conv {_fmt(s['convergence_time_s'], ' s')}"
            + (f"   diverged at {s['diverged_at_s']:.3f} s" if s["diverged_at_s"] is not None else "")
        )
    for e in m["expectations"]:
        bound = " and ".join(x for x in (e["min"] is not None and f">= {e['min']}", e["max"] is not None and f"<= {e['max']}") if x)
        lines.append(f"  expect {e['metric']} {bound}: {_fmt(e['value'])}  {'ok' if e['ok'] else 'FAILED'}")
    lines.append(f"  {m['steps']} steps, {m['sim_time_s']:.3f} s simulated in {m['wall_time_s']:.3f} s wall"
                 f" (real-time factor {_fmt(m['real_time_factor'])}"
                 + (f", {m['engine']} engine)" if "engine" in m else ")"))
    return "\n".join(lines)


def write_outputs(out: Path, metrics: dict, ts: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    np.savez_compressed(out / "timeseries.npz", **ts)


def cmd_run(args) -> int:
    sc = scenario_mod.load(args.scenario, args.overrides)
    if sc.fleet:
        return _run_fleet(sc, args)
    from delaylab import lockstep

    result = lockstep.run(sc)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    write_outputs(out, result.metrics, result.timeseries)
    wrote = [out / "metrics.json", out / "timeseries.npz"]
    if not args.no_recording:
        lockstep.record(result, sc, save=out / "recording.rrd", viewer=args.viewer)
        wrote.append(out / "recording.rrd")
    if not args.quiet:
        print(summary(result.metrics))
        print(f"  wrote {', '.join(str(w) for w in wrote)}")
    return EXIT_OK if result.metrics["verdict"] == "ok" else EXIT_FAILED


def _run_fleet(sc, args) -> int:
    from delaylab import fleet

    out = Path(args.out) if args.out else Path("runs") / sc.name
    metrics = fleet.run_lockstep(sc, out, recording=not args.no_recording, viewer=args.viewer)
    if not args.quiet:
        print(fleet.summary(metrics))
        print(f"  wrote {out}/metrics.json and, per robot, {out}/<robot>/metrics.json, timeseries.npz"
              + ("" if args.no_recording else f"; {out}/recording.rrd"))
    return EXIT_OK if metrics["verdict"] == "ok" else EXIT_FAILED


def cmd_up(args) -> int:
    from delaylab import realtime

    return realtime.main(args)


def cmd_sweep(args) -> int:
    from delaylab import sweep

    name = scenario_mod.load(args.scenario, args.overrides).name
    out = Path(args.out) if args.out else Path("runs") / f"{name}-sweep"
    rows = sweep.run_sweep(args.scenario, args.grid, seeds=args.seeds, out=out, overrides=args.overrides,
                           jobs=args.jobs, scheduler=args.scheduler, progress=not args.no_progress,
                           heatmap_metrics=[m for m in args.metrics.split(",") if m])
    diverged = sum(1 for r in rows if r.get("diverged"))
    print(f"{len(rows)} runs ({diverged} diverged): {out / 'results.csv'}")
    return EXIT_OK


def cmd_analyze(args) -> int:
    from delaylab import analyze

    return analyze.main(args)


def cmd_chain(args) -> int:
    from delaylab.chain import chain_xml

    try:
        text = chain_xml(args.dof, link_length=args.link_length, mass=args.mass, layout=args.layout)
    except ValueError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    Path(args.out).write_text(text)
    return EXIT_OK


def cmd_report(args) -> int:
    from delaylab import report

    return report.main(args)


def main(argv=None) -> int:
    if argv is None and hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `delaylab run ... | head` ends quietly
    args = _parser().parse_args(argv)
    try:
        return {"run": cmd_run, "up": cmd_up, "report": cmd_report, "chain": cmd_chain, "analyze": cmd_analyze,
                "sweep": cmd_sweep}[args.command](args)
    except scenario_mod.ScenarioError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
