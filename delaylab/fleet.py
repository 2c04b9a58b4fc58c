"""Fleets: several robots, each its own namespace, seed and delay process, served by one cloud.

A scenario's ``fleet`` lists the robots; :func:`delaylab.scenario.fleet_members`
turns it into one scenario per robot.  Every robot's results go to
``<out>/<robot id>/`` (the files a one-robot run writes), and ``<out>/metrics.json``
holds them all under ``robots`` with a fleet verdict and the worst figures.

In lockstep (``delaylab run``) the robots are simulated one after another:
the cloud's work for one robot never reads another's state, so a fleet in
simulated time is exactly its robots' independent runs.  In real time
(``delaylab up``) they run at once, on one shim and one cloud process, which
is where they can disturb each other (CPU, the transport, the GIL).
"""

from __future__ import annotations

import json
from pathlib import Path

VERDICT_ORDER = ("ok", "expectations_failed", "diverged", "missing")  # best to worst
WORST_OF = ("tracking_rms", "tracking_max", "prediction_rms", "prediction_velocity_rms", "convergence_time_s")


def missing_robot(sc, reason: str) -> dict:
    """Stand-in metrics for a robot that left no data (it never started its clock)."""
    return {"scenario": sc.name, "seed": sc.seed, "robot_id": sc.robot.id, "verdict": "missing", "reason": reason,
            "partial": True}


def fleet_metrics(sc, per_robot: dict[str, dict]) -> dict:
    """The fleet's metrics.json: every robot's metrics, the worst verdict, and the worst of each headline figure."""
    verdict = max((m["verdict"] for m in per_robot.values()), key=VERDICT_ORDER.index, default="missing")
    worst = {}
    for key in WORST_OF:
        values = [(m.get(key), rid) for rid, m in per_robot.items() if m.get(key) is not None]
        # A robot without the figure (it never converged, or left no data) makes the fleet's unknown.
        complete = len(values) == len(per_robot)
        value, rid = max(values) if values and complete else (None, None)
        worst[key] = {"value": value, "robot": rid}
    return {
        "scenario": sc.name,
        "fleet": [r.id for r in sc.fleet],
        "verdict": verdict,
        "partial": any(m.get("partial", False) for m in per_robot.values()),
        "worst": worst,
        "robots": per_robot,
    }


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def summary(m: dict) -> str:
    """One line per robot and a worst-case line, for the terminal."""
    head = f"  {'robot':12s}{'seed':>6s}{'verdict':>22s}{'tracking rms':>14s}{'prediction rms':>16s}" \
           f"{'conv [s]':>10s}{'delay p99 [s]':>15s}"
    lines = [f"scenario {m['scenario']}  fleet of {len(m['robots'])}  verdict {m['verdict'].upper()}", head]
    for rid, r in m["robots"].items():
        delay = (r.get("effective_delay") or {}).get("p99")
        lines.append(f"  {rid:12s}{r.get('seed', '-'):>6}{r['verdict']:>22s}{_fmt(r.get('tracking_rms')):>14s}"
                     f"{_fmt(r.get('prediction_rms')):>16s}{_fmt(r.get('convergence_time_s')):>10s}"
                     f"{_fmt(delay):>15s}")
    w = m["worst"]
    lines.append(f"  {'worst':12s}{'':>6s}{'':>22s}{_fmt(w['tracking_rms']['value']):>14s}"
                 f"{_fmt(w['prediction_rms']['value']):>16s}{_fmt(w['convergence_time_s']['value']):>10s}")
    return "\n".join(lines)


def run_lockstep(sc, out: Path, *, recording: bool = True, viewer: str | None = None) -> dict:
    """Each robot's lockstep run into ``<out>/<id>/``, then the fleet's metrics.json; returns it."""
    import uuid

    from delaylab import lockstep, telemetry
    from delaylab.cli import write_outputs
    from delaylab.scenario import fleet_members

    per_robot, results = {}, []
    for member in fleet_members(sc):
        result = lockstep.run(member)
        write_outputs(out / member.robot.id, result.metrics, result.timeseries)
        per_robot[member.robot.id] = result.metrics
        results.append((member, result))
    if recording:
        # One recording id across the fleet, each robot's entities under robots/<id>/, one tab per robot.
        recording_id = f"{sc.name}-{uuid.uuid4().hex[:12]}"
        layout = [(f"robots/{m.robot.id}/", r.plant.dof, r.plant.joint_names, [p.name for p in r.cloud.predictors])
                  for m, r in results]
        parts = []
        for i, (member, result) in enumerate(results):
            parts.append(out / member.robot.id / "recording.rrd")
            lockstep.record(result, member, save=parts[-1], viewer=viewer, recording_id=recording_id,
                            prefix=layout[i][0], fleet_layout=layout if i == 0 else None)
        telemetry.merge_rrd(parts, out / "recording.rrd")
    metrics = fleet_metrics(sc, per_robot)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    return metrics
