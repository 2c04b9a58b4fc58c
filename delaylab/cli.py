"""The ``delaylab`` command line: it parses, dispatches to the runners and studies, and prints what they return.

Each command imports what it runs when it runs it: ``delaylab run --no-recording`` never loads rerun,
``delaylab chain`` never loads MuJoCo, and no command loads zenoh but ``up``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from delaylab.core.extras import MissingExtra
from delaylab.results.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, run_exit_code
from delaylab.results.exits import exits_help
from delaylab.runners.plugin_errors import PluginFailed
from delaylab.scenario import ScenarioError

SET_HELP = "override a scenario field after the YAML is loaded, value read as YAML, e.g. " \
           "--set network.measurement.delay.high=0.3 (repeatable; default: the file as it is)"


def _version() -> str:
    try:
        return version("delaylab")
    except PackageNotFoundError:
        return "unknown"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="delaylab", description="Cloud-robot control under network delay: a MuJoCo "
                                "arm, a delayed network and the paper's predictor-based controller.",
                                epilog=exits_help(None))
    p.add_argument("--version", action="version", version=f"delaylab {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help_: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + ".",
                              epilog=exits_help(name))

    r = command("run", "run a scenario headless in lockstep (simulated time, deterministic)")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--out", metavar="DIR", help="output folder (default: runs/<scenario name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    r.add_argument("--quiet", action="store_true", help="print nothing but errors")
    r.add_argument("--no-recording", action="store_true", help="write no DIR/recording.rrd (and never import rerun)")
    r.add_argument("--viewer", metavar="spawn|URL", help="also stream the recording: 'spawn' a local viewer, or a "
                   "viewer URL such as rerun+http://127.0.0.1:9876/proxy (default: no viewer)")

    up = command("up", "run a scenario in real time: robot, shim and cloud processes over Zenoh")
    up.add_argument("scenario", help="scenario YAML file")
    up.add_argument("--out", metavar="DIR", help="output folder (default: runs/<scenario name>-rt)")
    up.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    up.add_argument("--no-recording", action="store_true", help="write no recording.rrd (nor the processes' .rrd)")
    up.add_argument("--viewer", metavar="spawn|URL", help="also stream the recording: 'spawn' a local viewer, or a "
                    "viewer URL (default: no viewer)")
    up.add_argument("--quiet", action="store_true", help="print nothing but errors")

    sw = command("sweep", "run a scenario over a grid of field values and seeds, in parallel")
    sw.add_argument("scenario", help="scenario YAML file")
    sw.add_argument("--grid", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help="a scenario field and its values, each read as YAML (required, repeatable; one axis "
                         "draws a line per metric, two or more draw heat maps over the first two)")
    sw.add_argument("--seeds", type=int, default=1, metavar="N",
                    help="seeds per grid point, >= 1: the scenario's seed, seed+1, ... (default 1)")
    sw.add_argument("--out", metavar="DIR", help="output folder (default: runs/<scenario name>-sweep); the same "
                    "command again resumes an interrupted sweep")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    sw.add_argument("--jobs", type=int, default=0, metavar="N", help="local worker processes (default 0: one per core)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask distributed scheduler, "
                    "e.g. tcp://host:8786 (default: a local process pool)")
    sw.add_argument("--metrics", default="tracking_rms,prediction_rms,diverged", metavar="NAMES",
                    help="comma-separated columns of results.csv to draw, checked against the first run's "
                         "(default: %(default)s; empty: no figures)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")

    an = command("analyze", "linearised delay margins of the scenario's predictors")
    an.add_argument("scenario", help="scenario YAML file")
    an.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    an.add_argument("--json", metavar="FILE", help="also write the analysis to this JSON file (default: print only)")
    an.add_argument("--design", metavar="SECONDS|process",
                    help="also propose PID-predictor gains that maximise the in-loop delay margin for this delay "
                    "bound [s], or 'process': the bound of the scenario's measurement delay process "
                    "(default: no proposal)")

    ch = command("chain", "write the MJCF of an n-link chain (point masses, torque motors)")
    ch.add_argument("--dof", type=int, required=True, metavar="N",
                    help="number of links and hinge joints, >= 1 (required)")
    ch.add_argument("--layout", choices=["planar", "spatial"], default="spatial",
                    help="planar: every axis z; spatial: z, y, z, ... (default: %(default)s)")
    ch.add_argument("--link-length", type=float, default=0.3, metavar="M",
                    help="length of each link [m], > 0 (default %(default)s)")
    ch.add_argument("--mass", type=float, default=0.5, metavar="KG",
                    help="point mass at each link's end [kg], > 0 (default %(default)s)")
    ch.add_argument("--out", required=True, metavar="FILE", help="MJCF file to write (required)")

    rep = command("report", "run the paper's experiments and write REPRODUCTION.md with figures")
    rep.add_argument("scenarios", help="folder of experiment scenarios, e.g. scenarios/paper/")
    rep.add_argument("--out", required=True, metavar="DIR",
                     help="output folder for REPRODUCTION.md and the figures (required)")
    rep.add_argument("--seeds", type=int, default=10, metavar="N",
                     help="seeds per experiment and delay process, >= 1 (default 10)")
    rep.add_argument("--quick", action="store_true",
                     help="the first 2 seeds only, at full length (what the CI claim checks re-measure)")
    rep.add_argument("--jobs", type=int, default=0, metavar="N", help="parallel processes (default 0: one per core)")

    ex = command("export", "write a run folder as a ROS 2 bag for Foxglove, PlotJuggler and ros2 bag")
    ex.add_argument("dir", metavar="DIR", help="a run folder (metrics.json, timeseries.npz), or a fleet's folder")
    ex.add_argument("--format", required=True, choices=["mcap"],
                    help="required; mcap: a ROS 2 bag in MCAP (cdr, ros2msg)")
    ex.add_argument("--out", metavar="FILE", help="bag file to write (default: DIR/run.mcap)")
    ex.add_argument("--rate-hz", type=float, metavar="HZ",
                    help="at most HZ messages per second on each topic [Hz], > 0 (default: every recorded row)")
    wm = command("warm", "compile the kernels that scenarios use now, into numba's cache, so that their runs start "
                 "at once")
    wm.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="scenario YAML files (default: every scenario under scenarios/ here)")
    wm.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)

    ce = command("certs", "make a throwaway CA, the zenoh router's certificate and one client certificate per "
                 "role, for mutual TLS")
    ce.add_argument("dir", metavar="DIR", help="folder to write ca.pem, router.{pem,key}, robot/shim/cloud.{pem,key} "
                    "into (made if missing; the CA's private key never enters it)")
    ce.add_argument("--san", action="append", default=[], metavar="DNS:NAME|IP:ADDRESS",
                    help="a name the clients dial the router by, besides localhost and 127.0.0.1 (repeatable; "
                         "default: none)")

    bm = command("benchmark", "every predictor in the loop and as a shadow over eight networks, as BENCHMARK.md")
    from delaylab.studies.benchmark import add_arguments as benchmark_arguments  # argparse only, nothing heavy

    benchmark_arguments(bm)
    return p


def cmd_run(args) -> int:
    from delaylab import scenario
    from delaylab.results.summary import summary
    from delaylab.runners.run import run_and_write

    sc = scenario.load(args.scenario, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    metrics, wrote, _ = run_and_write(sc, out, recording=not args.no_recording, viewer=args.viewer)
    if metrics.get("plugin_error"):  # an error: said on stderr, --quiet or not
        print(f"delaylab: {metrics['plugin_error']['message']}", file=sys.stderr)
    if not args.quiet:
        print(summary(metrics))
        print(f"  wrote {', '.join(str(w) for w in wrote)}" if not sc.fleet else
              f"  wrote {out}/metrics.json and, per robot, {out}/<robot>/metrics.json, timeseries.npz"
              + ("" if args.no_recording else f"; {out}/recording.rrd"))
        if not args.no_recording:
            print(f"  open the recording: rerun {out}/recording.rrd")
    return run_exit_code(metrics)


def cmd_up(args) -> int:
    from delaylab.results.summary import summary
    from delaylab.runners.realtime import up  # imports zenoh

    code, metrics = up(args.scenario, args.overrides, args.out, recording=not args.no_recording,
                       viewer=args.viewer, quiet=args.quiet)
    if metrics is not None and not args.quiet:
        out = args.out or f"runs/{metrics['scenario']}-rt"
        print(summary(metrics))
        print(f"  wrote {out}/metrics.json" + (", and per robot <robot>/metrics.json, timeseries.npz"
                                                if "robots" in metrics else ", timeseries.npz")
              + ("" if args.no_recording else ", recording.rrd"))
        if not args.no_recording:
            print(f"  open the recording: rerun {out}/recording.rrd")
    return code


def cmd_sweep(args) -> int:
    from delaylab import scenario
    from delaylab.studies import batch, sweep  # sweep imports matplotlib for the figures

    name = scenario.load(args.scenario, args.overrides).name
    out = Path(args.out) if args.out else Path("runs") / f"{name}-sweep"
    try:
        done = sweep.run_sweep(args.scenario, args.grid, seeds=args.seeds, out=out, overrides=args.overrides,
                               jobs=args.jobs, scheduler=args.scheduler, progress=not args.no_progress,
                               heatmap_metrics=[m.strip() for m in args.metrics.split(",") if m.strip()])
    except KeyboardInterrupt:
        kept = len(batch.read_log(out / "results.jsonl"))
        print(f"delaylab: interrupted; {out / 'results.jsonl'} keeps the {kept} finished run{'s' * (kept != 1)}: "
              "the same command again resumes the sweep", file=sys.stderr)
        return EXIT_INTERRUPTED
    diverged = sum(1 for r in done.rows if r.get("diverged"))
    print(f"{len(done.rows)} runs ({diverged} diverged): {out / 'results.csv'}")
    print(f"  figures: {', '.join(str(f) for f in done.figures)}" if done.figures
          else "  no figures (--metrics is empty)")
    return EXIT_OK


def cmd_analyze(args) -> int:
    from delaylab.studies import analyze

    return analyze.main(args)


def cmd_chain(args) -> int:
    from robot_node.chain import ChainError, chain_xml

    try:
        text = chain_xml(args.dof, link_length=args.link_length, mass=args.mass, layout=args.layout)
    except ChainError as exc:
        print(f"delaylab: --{exc.field.replace('_', '-')}: {exc.reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    Path(args.out).write_text(text)
    return EXIT_OK


def cmd_report(args) -> int:
    from delaylab.studies import report

    return report.main(args)


def cmd_benchmark(args) -> int:
    from delaylab.studies import benchmark

    return benchmark.main(args)


def cmd_export(args) -> int:
    from delaylab.results import export

    try:
        path, messages = export.export_run(Path(args.dir), args.out and Path(args.out), rate_hz=args.rate_hz)
    except export.ExportError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {path}: {messages} messages, {path.stat().st_size / 1e6:.1f} MB")
    return EXIT_OK


def cmd_certs(args) -> int:
    from delaylab.runtime.certs import CertError, make_certs

    try:
        written = make_certs(Path(args.dir), tuple(args.san))
    except CertError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {', '.join(p.name for p in written)} into {args.dir} (the CA's key is deleted: nothing can "
          "sign another)")
    return EXIT_OK


def cmd_warm(args) -> int:
    import time

    from delaylab import scenario
    from delaylab.core import kernels
    from delaylab.runners import lockstep
    from delaylab.scenario import build

    paths = [Path(p) for p in args.scenarios] or sorted(Path("scenarios").rglob("*.yaml"))
    if not paths:
        print("delaylab: warm: no SCENARIO given and no scenarios/ folder here", file=sys.stderr)
        return EXIT_BAD_INPUT
    for path in paths:
        t0 = time.perf_counter()
        sc = scenario.load(path, args.overrides)
        lockstep.warm_up(sc)  # the compiled rollout, when the scenario runs compiled
        for member in scenario.fleet_members(sc) if sc.fleet else [sc]:
            build.warm_up(member)  # the node kernels: the python engine's and the real-time processes'
        print(f"{path}: ready in {time.perf_counter() - t0:.1f} s")
    print(f"cache: {kernels.cache_dir()}")
    return EXIT_OK


# The commands that may compile kernels: they say so on stderr when they do (delaylab.core.kernels).
COMPILING = {"run", "up", "sweep", "report", "benchmark", "warm"}

COMMANDS = {"run": cmd_run, "up": cmd_up, "report": cmd_report, "chain": cmd_chain, "analyze": cmd_analyze,
            "sweep": cmd_sweep, "export": cmd_export, "benchmark": cmd_benchmark, "warm": cmd_warm,
            "certs": cmd_certs}


def main(argv=None) -> int:
    if argv is None and hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `delaylab run ... | head` ends quietly
    args = _parser().parse_args(argv)
    if args.command in COMPILING and not getattr(args, "quiet", False):
        from delaylab.core import kernels

        kernels.announce_compiles()
    try:
        return COMMANDS[args.command](args)
    except (ScenarioError, MissingExtra) as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except PluginFailed as exc:
        print(f"delaylab: {exc} (before the first step: nothing written)", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("delaylab: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
