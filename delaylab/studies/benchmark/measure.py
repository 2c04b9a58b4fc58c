"""One benchmark run in a worker, reduced to the numbers the table needs (only numbers cross the process boundary)."""

from __future__ import annotations

from delaylab import scenario as scenario_mod
from delaylab.runners import lockstep

PREDICTOR_FIELDS = ("prediction_rms", "convergence_time_s", "diverged_at_s")


def summarise(m: dict) -> dict:
    """The run's loop and every predictor's figures from its metrics.json."""
    in_loop = m["predictors"]["in_loop"]
    predictors = {in_loop: {k: m[k] for k in PREDICTOR_FIELDS}}
    predictors.update({name: {k: s[k] for k in PREDICTOR_FIELDS} for name, s in m["shadow"].items()})
    return {
        "seed": m["seed"],
        "in_loop": in_loop,
        "diverged_at_s": m["diverged_at_s"],
        "tracking_rms": m["tracking_rms"],
        "sim_time_s": m["sim_time_s"],
        "effective_delay": m["effective_delay"],
        "engine": m["engine"],
        "predictors": predictors,
    }


def run_job(job) -> dict:
    """A ``plan.RunJob`` run in lockstep and summarised; a run that raises, or whose plugin raised, gives its
    error instead."""
    sc = scenario_mod.load(job.path, list(job.overrides))
    try:
        res = lockstep.run(sc)
    except Exception as exc:  # noqa: BLE001 - one method failing mid-run is reported, the others still measured
        return {"seed": sc.seed, "error": f"{type(exc).__name__}: {str(exc).strip()}".replace("\n", " ")}
    if res.metrics.get("plugin_error"):  # a plugin that raised mid-run: its method's error, as any exception
        return {"seed": sc.seed, "error": res.metrics["plugin_error"]["message"]}
    return summarise(res.metrics)
