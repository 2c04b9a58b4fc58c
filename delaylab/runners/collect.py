"""Collect a real-time run: every process's files merged onto the robot's time grid, into the outputs of a run.

``python -m delaylab.realtime collect|clear`` runs it for processes started by hand or by compose;
``delaylab up`` calls :func:`collect_run` when its processes are done.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import subprocess
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from delaylab import scenario as scenario_mod
from delaylab.edges import telemetry
from delaylab.results import fleet
from delaylab.results.divergence import first_diverged
from delaylab.results.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, run_exit_code
from delaylab.results.metrics import compute_metrics
from delaylab.results.outputs import write_metrics, write_outputs
from delaylab.results.summary import summary
from delaylab.runtime.process import member_folder, setup_logging
from delaylab.runtime.rows import rows_to_npz
from delaylab.scenario import build

log = logging.getLogger("delaylab.collect")


def _segments(out: Path, role: str) -> list[dict]:
    """Status and arrays of every incarnation of a role, oldest first (a killed one's rows are saved as npz first)."""
    found = []
    for status_path in out.glob(f"{role}*.json"):
        stem = status_path.stem
        if not re.fullmatch(rf"{role}(-\d+)?", stem):
            continue
        try:
            status = json.loads(status_path.read_text())
        except (OSError, json.JSONDecodeError):
            status = {}
        npz = rows_to_npz(out, stem) or out / f"{stem}.npz"
        data = {}
        if npz.exists():
            with np.load(npz) as z:
                data = {k: z[k] for k in z.files}
        # What went through it: its status's at a clean exit, else its last checkpoint (it was killed).
        traffic = status.get("traffic")
        if traffic is None:
            try:
                traffic = json.loads((out / f"{stem}.counts.json").read_text())
            except (OSError, json.JSONDecodeError):
                traffic = {}
        index = 0 if stem == role else int(stem.rsplit("-", 1)[1])
        found.append((index, stem, status, data, traffic))
    return [{"stem": stem, "status": status, "data": data, "traffic": traffic}
            for _, stem, status, data, traffic in sorted(found)]


# Per channel: the key its sender publishes on, the key the shim delivers on, the kind the shim takes in.
CHANNEL_KEYS = {"measurement": ("joint_state_raw", "joint_state", "JointState"),
                "command": ("torque_raw", "torque", "TorqueCommand")}


def shim_channels(shim: dict) -> dict:
    """One shim incarnation's channel counters: its own at a clean exit; a killed one's from its last checkpoint,
    where what it took in and never delivered counts as lost (in flight when it died, or lost by the channel)."""
    channels = shim["status"].get("channels")
    if channels:
        return channels
    traffic = shim["traffic"]
    out = {}
    for channel, (_, key_out, kind) in CHANNEL_KEYS.items():
        sent, delivered = traffic.get("accepted", {}).get(kind, 0), traffic.get("published", {}).get(key_out, 0)
        out[channel] = {"sent": sent, "delivered": delivered, "lost": max(0, sent - delivered),
                        "duplicated": max(0, delivered - sent), "reordered": 0, "in_flight": 0}
        if "faults_lost" in traffic:
            out[channel]["faults_lost"] = traffic["faults_lost"][channel]
    return out


def lost_before_shim(senders: list[dict], shims: list[dict], key: str) -> int:
    """Messages the senders published on ``key`` that no shim took in, summed over the senders' incarnations.

    A killed sender's count is its last checkpoint's, which may be behind what the shims took from it: then
    it published at least that many.
    """
    lost = 0
    for seg in senders:
        traffic = seg["traffic"]
        sender = str(traffic.get("sender"))
        published = traffic.get("published", {}).get(key, 0)
        taken = sum(s["traffic"].get("received", {}).get(key, {}).get(sender, 0) for s in shims)
        lost += max(published, taken) - taken
    return lost


def refused(segments: Iterable[dict]) -> dict:
    """Frames refused for their length (``size``), their tag (``auth``) or as replays (``replay``), summed over
    the processes."""
    total = {"size": 0, "auth": 0, "replay": 0}
    for seg in segments:
        drops = seg["status"].get("drops") or seg["traffic"].get("drops", {})
        for reason in total:
            total[reason] += drops.get(reason, 0)
    return total


def hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, max_age: float) -> np.ndarray:
    """Zero-order hold of ``values`` (rows at ``t_src``, sorted) at times ``t``; NaN before the first row or older than max_age."""
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = np.full((len(t),) + values.shape[1:], np.nan)
    ok = idx >= 0
    ok[ok] = t[ok] - t_src[idx[ok]] <= max_age
    out[ok] = values[idx[ok]]
    return out


def interpolate(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, max_gap: float) -> np.ndarray:
    """Linear interpolation between rows no more than ``max_gap`` apart; held for up to max_gap past the last; NaN elsewhere."""
    out = hold(t_src, values, t, max_gap)
    idx = np.searchsorted(t_src, t, side="right") - 1
    inner = (idx >= 0) & (idx < len(t_src) - 1)
    inner[inner] &= t_src[idx[inner] + 1] - t_src[idx[inner]] <= max_gap
    i = idx[inner]
    w = ((t[inner] - t_src[i]) / (t_src[i + 1] - t_src[i]))
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    out[inner] = values[i] + w * (values[i + 1] - values[i])
    return out


def _pct(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}


def _sum_counters(dicts: Iterable[dict]) -> dict:
    """Counters of several incarnations of a process: integer counts add up; statistics (floats) of one are kept."""
    dicts = [d for d in dicts if d]
    if len(dicts) <= 1:
        return dicts[0] if dicts else {}
    total: dict = {}
    for d in dicts:
        for k, v in d.items():
            if isinstance(v, dict):
                total[k] = _sum_counters([total.get(k, {}), v])
            elif isinstance(v, int) and not isinstance(v, bool):
                total[k] = total.get(k, 0) + v
    return total


def collect(sc, out: Path, *, partial: bool = False, extra: dict | None = None) -> tuple[dict, dict]:
    """Merge the per-process files in ``out`` onto the robot's time grid; return (metrics, timeseries).

    Cloud series are interpolated (predictions) or held (the held measurement,
    the command) at the robot's step times, within a gap of 50 ms or five
    cloud periods: across a cloud outage they are NaN, which the metrics skip.
    ``q_desired`` is the reference at the robot's step times.
    """
    segments = {role: _segments(out, role) for role in ("robot", "shim", "cloud")}
    robots = [r for r in segments["robot"] if len(r["data"].get("t", ())) > 0]
    if not robots:
        raise RuntimeError(f"no robot data in {out}: the robot never started its clock")
    robot = robots[0]
    r = robot["data"]
    t = r["t"]
    n = r["q"].shape[1]
    trajectory = build.make_trajectory(sc, n)
    ts = {"t": t, "q": r["q"], "qd": r["qd"], "tau": r["tau"], "tau_cmd_received": r["tau_cmd"],
          "watchdog_safe": r["safe"], "tick_lateness": r["lateness"],
          "q_desired": np.array([trajectory(float(x))[0] for x in t]).reshape(len(t), n)}

    clouds = [c for c in segments["cloud"] if len(c["data"].get("t", ())) > 0]
    cloud_names = [sc.predictor.name] + [s.name for s in sc.shadows]
    max_gap = max(0.05, 5.0 / sc.cloud.rate_hz)
    series = {key: [] for key in ["t", "y", "y_t_sample", "tau_cmd"]
              + [f"{p}_{name}" for name in cloud_names for p in ("q_hat", "qd_hat")]}
    for c in clouds:
        for key in series:
            series[key].append(c["data"][key])
    raw = {}  # the cloud's own rows, in time order: where the divergence rule applies (the merge adds outages)
    if clouds:
        tc = np.concatenate(series.pop("t"))
        order = np.argsort(tc, kind="stable")
        tc = tc[order]
        for key, parts in series.items():
            raw[key] = np.ascontiguousarray(np.concatenate(parts)[order], dtype=float)
            ts[key] = (interpolate if "_hat_" in key else hold)(tc, raw[key], t, max_gap)
    else:
        tc = np.zeros(0)
        for key in series:
            if key != "t":
                ts[key] = np.full((len(t), n) if key != "y_t_sample" else len(t), np.nan)
    ts["effective_delay"] = t - ts["y_t_sample"]

    shims = segments["shim"]
    for channel_index, channel in enumerate(("measurement", "command")):
        parts = [s["data"] for s in shims if len(s["data"].get("channel", ())) > 0]
        # The delay as emulated: delivery minus the time it counted from (realtime.shim_delay_from; a run
        # recorded before the shim kept t_from counted from the arrival, t_in).
        sel = [(d["t_out"][d["channel"] == channel_index], d.get("t_from", d["t_in"])[d["channel"] == channel_index])
               for d in parts]
        t_out = np.concatenate([a for a, _ in sel]) if sel else np.zeros(0)
        t_from = np.concatenate([b for _, b in sel]) if sel else np.zeros(0)
        ts[f"shim_t_{channel}"] = t_out
        ts[f"shim_delay_{channel}"] = t_out - t_from

    limit = sc.metrics.divergence_limit

    def first_over(name: str) -> float | None:
        """When the cloud's rows of a predictor first diverged (results.divergence), or None."""
        hits = [i for i in (first_diverged(raw[f"{p}_{name}"], limit) for p in ("q_hat", "qd_hat") if raw)
                if i is not None]
        return float(tc[min(hits)]) if hits else None

    diverged = [d for d in (robot["status"].get("diverged_at"), first_over(sc.predictor.name)) if d is not None]
    diverged_at = min(diverged) if diverged else None
    retired = {}
    for s in sc.shadows:
        at = first_over(s.name)
        if at is not None:
            retired[s.name] = at
            ts[f"q_hat_{s.name}"][t >= at] = np.nan
            ts[f"qd_hat_{s.name}"][t >= at] = np.nan

    counters = {
        "channels": _sum_counters(shim_channels(s) for s in shims) or {"measurement": {}, "command": {}},
        "receiver": _sum_counters(c["status"].get("counters", {}).get("receiver", {}) for c in clouds),
        "robot": robot["status"].get("counters", {}).get("robot", {}),
    }
    periods = np.diff(r["t_wake"])
    dt = sc.physics.dt
    realtime = {
        "processes": {role: [{"stem": seg["stem"], "completed": seg["status"].get("completed", False),
                              "stopped_by": seg["status"].get("stopped_by"), "error": seg["status"].get("error"),
                              "drops": seg["status"].get("drops", {})}
                             for seg in segs]
                      for role, segs in (("robot", robots), ("shim", shims), ("cloud", clouds))},
        "robot_sched_fifo_priority": robot["status"].get("sched_fifo_priority"),
        "cloud_sched_fifo_priority": clouds[-1]["status"].get("sched_fifo_priority") if clouds else None,
        "robot_tick_lateness_s": _pct(r["lateness"]),
        "robot_tick_period_jitter_s": _pct(np.abs(periods - dt)),
        "robot_overruns": robot["status"].get("counters", {}).get("overruns"),
        "cloud_overruns": sum(c["status"].get("counters", {}).get("overruns", 0) or 0 for c in clouds),
        "shim_delay": {ch: _pct(ts[f"shim_delay_{ch}"]) for ch in ("measurement", "command")},
        # Published by the sender but never taken in by a shim: zenoh drops rather than queues when congested,
        # and nothing takes what is sent while no shim runs.
        "lost_before_shim": {
            ch: lost_before_shim(senders, shims, CHANNEL_KEYS[ch][0])
            for ch, senders in (("measurement", robots[:1]), ("command", segments["cloud"]))
        },
        # Frames no process took: a tag that is not the run key's, or a replay.
        "refused": refused(seg for segs in segments.values() for seg in segs),
    }
    if extra:
        realtime.update(extra)
    wall = robot["status"].get("wall_time_s") or float(t[-1] + dt)
    metrics = compute_metrics(sc, ts, counters, in_loop=sc.predictor.name, shadows=[s.name for s in sc.shadows],
                              retired=retired, diverged_at=diverged_at, wall_time_s=wall, steps=len(t),
                              lost_before_shim=realtime["lost_before_shim"]["command"])
    ended = robot["status"].get("completed", False) or robot["status"].get("diverged_at") is not None
    metrics["partial"] = bool(partial or not ended)
    metrics["realtime"] = realtime
    return metrics, ts


_OUTPUTS = re.compile(r"(robot|shim|cloud|router|idle_poll|guard)(-\d+)?(\.[a-z]+)?\.(json|rows|npz|rrd|log|tmp\.npz|json\.tmp)"
                      r"|metrics\.json|timeseries\.npz|recording\.rrd")


def clear_outputs(out: Path, robot_ids: Iterable[str] = ()) -> None:
    """Remove a previous run's files from ``out`` and its robots' folders (only names a run writes), so merging never mixes two runs."""
    for folder in (out, *(out / rid for rid in robot_ids)):
        if folder.is_dir():
            for path in folder.iterdir():
                if path.is_file() and _OUTPUTS.fullmatch(path.name):
                    path.unlink()


def collect_run(sc, out: Path, *, partial: bool = False, extra: dict | None = None) -> dict:
    """:func:`collect` a run and write its ``metrics.json`` and ``timeseries.npz``; a fleet's per robot, plus its summary."""
    if not sc.fleet:
        metrics, ts = collect(sc, out, partial=partial, extra=extra)
        write_outputs(out, metrics, ts)
        return metrics
    per_robot = {}
    for member in scenario_mod.fleet_members(sc):
        folder = member_folder(out, sc, member)
        try:
            metrics, ts = collect(member, folder, partial=partial)
        except RuntimeError as exc:
            log.error("robot %s: %s", member.robot.id, exc)
            metrics = fleet.missing_robot(member, str(exc))
        else:
            write_outputs(folder, metrics, ts)
        per_robot[member.robot.id] = metrics
    metrics = fleet.fleet_metrics(sc, per_robot)
    cloud_status = out / "cloud.json"
    metrics["realtime"] = dict(extra or {})
    if cloud_status.exists():
        metrics["realtime"]["cloud_cpu_s"] = json.loads(cloud_status.read_text()).get("cpu_s")
    write_metrics(out, metrics)
    return metrics


def merge_recordings(out: Path, robot_ids: Sequence[str] = ()) -> Path | None:
    """DIR/recording.rrd from every process's .rrd, the fleet's robots' folders included (warn and go on if the rerun binary cannot merge)."""
    found = [*out.glob("*.rrd"), *(p for rid in robot_ids for p in (out / rid).glob("*.rrd"))]
    parts = sorted(p for p in found if p.name != "recording.rrd")
    if not parts:
        return None
    try:
        return telemetry.merge_rrd(parts, out / "recording.rrd")
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        log.warning("could not merge %s: %s", ", ".join(p.name for p in parts), exc)
        return None


def _clear(out: Path, owner: str | None) -> int:
    """Remove a previous run's files from ``out`` (a fleet's robot folders are the subfolders holding a robot's
    status: never another run's results), then give the folder to ``owner`` if one is named."""
    robots = [d.name for d in out.iterdir() if d.is_dir() and (d / "robot.json").exists()] if out.is_dir() else []
    clear_outputs(out, robots)
    if owner:
        import pwd

        try:
            user = pwd.getpwnam(owner)
        except KeyError:
            print(f"delaylab: --owner: no user {owner!r} here", file=sys.stderr)
            return EXIT_BAD_INPUT
        out.mkdir(parents=True, exist_ok=True)
        os.chown(out, user.pw_uid, user.pw_gid)
    return EXIT_OK


def tool_main(argv: list[str] | None = None) -> int:
    """``python -m delaylab.realtime collect|clear|keys``: for runs whose processes were started by hand (or by
    compose)."""
    p = argparse.ArgumentParser(prog="python -m delaylab.realtime")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="merge per-process files into metrics.json, timeseries.npz, recording.rrd")
    c.add_argument("scenario")
    c.add_argument("--out", required=True)
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    c.add_argument("--quiet", action="store_true")
    k = sub.add_parser("clear", help="remove a previous run's files from a folder before starting the processes")
    k.add_argument("--out", required=True)
    k.add_argument("--owner", metavar="USER", help="then give the folder to USER (made if missing), for processes "
                   "that run as USER: compose's `clear`, the one service that runs as root (default: leave it)")
    ks = sub.add_parser("keys", help="write a fresh run's keys, each process's own in a folder of its own "
                        "(OUT/robot/run.key, OUT/shim/run.key, OUT/cloud/run.key; a fleet's robots OUT/robot-ID/); "
                        "the master key is written nowhere")
    ks.add_argument("scenario")
    ks.add_argument("--out", required=True)
    ks.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    args = p.parse_args(argv)
    if args.command == "clear":
        return _clear(Path(args.out), args.owner)
    if args.command == "collect":
        setup_logging(args.quiet)
    try:
        sc = scenario_mod.load(args.scenario, args.overrides)
    except scenario_mod.ScenarioError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.command == "keys":
        from delaylab.runners.roles import write_role_keys  # derives the key expressions' keys: imports zenoh

        for name, path in write_role_keys(sc, Path(args.out)).items():
            print(f"{name}: {path}")
        return EXIT_OK
    out = Path(args.out)
    try:
        metrics = collect_run(sc, out)
    except RuntimeError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_FAILED
    merge_recordings(out, [r.id for r in sc.fleet])
    if not args.quiet:
        print(summary(metrics))
    return run_exit_code(metrics)

