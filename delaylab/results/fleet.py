"""A fleet's metrics: several robots, each its own namespace, seed and delay process, served by one cloud.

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

VERDICT_ORDER = ("ok", "expectations_failed", "no_data", "unsafe", "diverged", "plugin_error", "missing")  # best to worst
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
