"""Summaries of a run: tracking, prediction, delay, verdict.  Pure numpy on the recorded time series."""

from __future__ import annotations

import math

import numpy as np

from delaylab.scenario import Scenario


def _rms(x: np.ndarray):
    """(overall RMS, per-joint RMS) over rows, ignoring rows with NaN; None when nothing is left."""
    x = x[np.isfinite(x).all(axis=1)]
    if len(x) == 0:
        return None, None
    per = np.sqrt(np.mean(x**2, axis=0))
    return float(np.sqrt(np.mean(x**2))), [float(v) for v in per]


def _max(x: np.ndarray):
    x = x[np.isfinite(x).all(axis=1)]
    return float(np.max(np.abs(x))) if len(x) else None


def convergence_time(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    """First time after which max_j |err_j| stays inside the band to the end; None if it ends outside."""
    outside = ~(np.abs(err) <= band).all(axis=1)
    if outside[-1]:
        return None
    if not outside.any():
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    return float(t[last + 1])


def delay_stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": None, "p50": None, "p99": None, "max": None}
    return {"mean": float(np.mean(x)), "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(np.max(x))}


def tracking_error(ts: dict) -> np.ndarray:
    """q_d - q per row and joint."""
    return ts["q_desired"] - ts["q"]


def prediction_error(ts: dict, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(q - q_hat, qd - qd_hat) of predictor ``name`` per row and joint."""
    return ts["q"] - ts[f"q_hat_{name}"], ts["qd"] - ts[f"qd_hat_{name}"]


def prediction_metrics(t, ts, name, window, band) -> dict:
    e1, ev = prediction_error(ts, name)
    rms, per = _rms(e1[window])
    vrms, vper = _rms(ev[window])
    finite = np.isfinite(e1).all(axis=1)
    return {
        "prediction_rms": rms,
        "prediction_rms_per_joint": per,
        "prediction_max": _max(e1[window]),
        "prediction_velocity_rms": vrms,
        "prediction_velocity_rms_per_joint": vper,
        "convergence_time_s": convergence_time(t[finite], e1[finite], band) if finite.any() else None,
    }


def safety(sc: Scenario, counters: dict, sim_time_s: float, lost_before_shim: int = 0) -> dict:
    """How long the robot was in safe mode (its watchdog's count), and the commands that never reached it.

    Undelivered: copies the command channel lost or still held at the end, and (real time) commands published
    that never reached the shim.  None where the counters are missing.
    """
    safe_s = counters.get("robot", {}).get("watchdog_safe_s")
    command = counters.get("channels", {}).get("command", {})
    sent = command.get("sent")
    undelivered = None if sent is None else command.get("lost", 0) + command.get("in_flight", 0) + lost_before_shim
    return {
        "safe_mode_s": safe_s,
        "safe_mode_fraction": None if safe_s is None or sim_time_s <= 0 else safe_s / sim_time_s,
        "max_safe_fraction": sc.metrics.max_safe_fraction,
        "commands_sent": None if sent is None else sent + lost_before_shim,
        "commands_undelivered": undelivered,
    }


def compute_metrics(sc: Scenario, ts: dict, counters: dict, *, in_loop: str, shadows: list[str], retired: dict,
                    diverged_at, wall_time_s, steps, lost_before_shim: int = 0, plugin_error: dict | None = None) -> dict:
    """metrics.json of a run from its time series (``q_hat_<name>`` per predictor) and counters.

    ``retired`` maps a shadow that diverged to the time it was retired; ``lost_before_shim``: commands a
    real-time cloud published that never reached the shim; ``plugin_error``: the user's class that raised
    mid-run and ended it (runners/plugin_errors.py).
    """
    t = ts["t"]
    window = t >= sc.metrics.transient_s
    band = sc.metrics.convergence_band
    track = tracking_error(ts)
    rms, per = _rms(track[window])
    inloop = in_loop
    m = {
        "scenario": sc.name,
        "robot_id": sc.robot.id,
        "seed": sc.seed,
        "verdict": None,  # judged last, from the figures below
        "diverged_at_s": diverged_at,
        **({"plugin_error": plugin_error} if plugin_error else {}),
        "tracking_rms": rms,
        "tracking_rms_per_joint": per,
        "tracking_max": _max(track[window]),
    }
    if diverged_at is not None:
        m["diverged_quantity"] = divergence_cause(ts, inloop, diverged_at, sc.metrics.divergence_limit)
    m.update(prediction_metrics(t, ts, inloop, window, band))
    m["effective_delay"] = delay_stats(ts["effective_delay"])
    m["shadow"] = {}
    for name in shadows:
        s = prediction_metrics(t, ts, name, window, band)
        s["diverged_at_s"] = retired.get(name)
        m["shadow"][name] = s
    m["predictors"] = {"in_loop": inloop, "shadows": list(shadows)}
    m.update(counters)
    m["sim_time_s"] = float(t[-1] + sc.physics.dt) if len(t) else 0.0
    m["error_window_s"] = [float(sc.metrics.transient_s), m["sim_time_s"]]  # the errors' window [s]
    m["wall_time_s"] = wall_time_s
    m["steps"] = int(steps)
    m["real_time_factor"] = m["sim_time_s"] / wall_time_s if wall_time_s > 0 else None
    m["safety"] = safety(sc, counters, m["sim_time_s"], lost_before_shim)
    if sc.faults:
        m["faults"] = fault_metrics(sc, ts, in_loop, counters)
    m["expectations"] = check_expectations(sc, m)
    m["verdict"] = verdict(m)
    return m


DIVERGENCE_WATCHED = (("q", "rad"), ("qd", "rad/s"), ("q_hat_{}", "rad"), ("qd_hat_{}", "rad/s"))


def divergence_cause(ts: dict, in_loop: str, t_at: float, limit: float) -> str | None:
    """What left the divergence limit at ``t_at`` (results/divergence.py's rule): the first of the arm's q, qd
    and the in-loop prediction that is over ``limit`` or not finite there, as ``"qd joint 2 = 153.2 rad/s, over
    metrics.divergence_limit = 100"``;
    None when the rows do not show it (a real-time run's robot may have judged a sample between rows)."""
    t = ts["t"]
    k = min(int(np.searchsorted(t, t_at - 1e-9)), len(t) - 1)
    if k < 0:
        return None
    for key, unit in DIVERGENCE_WATCHED:
        name = key.format(in_loop)
        if name not in ts:
            continue
        row = np.asarray(ts[name][k], dtype=float)
        over = np.flatnonzero(~(np.abs(row) <= limit))
        if len(over):
            j = int(over[0])
            return f"{name} joint {j + 1} = {row[j]:.6g} {unit}, over metrics.divergence_limit = {limit:g}"
    return None


def recovery_time(t: np.ndarray, err: np.ndarray, start: float, band: float, hold: float) -> float | None:
    """The first time >= ``start`` from which ``err`` (one value per row; NaN counts as outside) stays <= ``band``
    over at least ``hold`` seconds of rows, minus ``start``; None when it never does before the rows end."""
    inside = err <= band
    first = int(np.searchsorted(t, start, side="left"))
    if first >= len(t):
        return None
    inside = inside[first:]
    tt = t[first:]
    # The runs of rows inside the band: each run's first and last row.
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    ok = tt[ends] - tt[starts] >= hold - 1e-9
    if not ok.any():
        return None
    return float(tt[starts[np.argmax(ok)]] - start)


# The band's window ends this long before the fault: a process killed by SIGKILL loses its last unflushed rows
# (some 30-40 ms), and collect holds its last prediction across them, which is an error no fault made [s].
BAND_GUARD_S = 0.1


def fault_band(sc: Scenario, t: np.ndarray, err: np.ndarray, at: float) -> float:
    """The band a fault's recovery is judged by (metrics.recovery): the fixed band, else band_factor times the
    largest error of the band_window_s ending BAND_GUARD_S before the fault; metrics.convergence_band when that
    window has no row."""
    rec = sc.metrics.recovery
    if rec.band is not None:
        return rec.band
    window = (t >= at - BAND_GUARD_S - rec.band_window_s) & (t < at - BAND_GUARD_S) & np.isfinite(err)
    return float(rec.band_factor * err[window].max()) if window.any() else sc.metrics.convergence_band


def fault_metrics(sc: Scenario, ts: dict, in_loop: str, counters: dict) -> list[dict]:
    """Per scenario fault: when, its band, the time in safe mode from its start until recovery, and its recovery
    time (from its end, or its start for a clock offset to the end of the run), the copies the channels lost to
    it (None where no channel counted them)."""
    t = ts["t"]
    e1, _ = prediction_error(ts, in_loop)
    err = np.abs(e1).max(axis=1) if len(t) else np.zeros(0)
    err = np.where(np.isfinite(e1).all(axis=1), err, np.nan) if len(t) else err
    safe = ts.get("watchdog_safe")
    dt = sc.physics.dt
    end = float(t[-1] + dt) if len(t) else 0.0
    out = []
    for i, f in enumerate(sc.faults):
        until = f.until_s
        band = fault_band(sc, t, err, f.at_s)
        rec = recovery_time(t, err, f.at_s if until is None else until, band, sc.metrics.recovery.hold_s)
        recovered_at = None if rec is None else (f.at_s if until is None else until) + rec
        stop = end if recovered_at is None else recovered_at
        safe_s = None
        if safe is not None:
            rows = (t >= f.at_s) & (t < stop)
            safe_s = float(np.sum(np.asarray(safe)[rows] > 0) * dt)
        lost = {}
        for name in ("measurement", "command"):
            n = (counters.get("channels", {}).get(name, {}).get("faults_lost") or {}).get(str(i))
            lost[name] = None if n is None else int(n)
        entry = {"kind": f.kind, "at_s": f.at_s, "until_s": until, "band": band, "safe_s": safe_s,
                 "recovery_s": rec, "recovered": rec is not None, "lost": lost}
        if f.kind == "clock_offset":
            entry.update(process=f.process, offset_s=f.offset_s)
        out.append(entry)
    return out


def verdict(m: dict) -> str:
    """plugin_error (a user's class raised mid-run), else diverged, else unsafe (in safe mode for more than metrics.max_safe_fraction of the run), else no_data (no
    finite post-transient row to judge the run by), else expectations_failed, else ok."""
    if m.get("plugin_error"):
        return "plugin_error"
    if m["diverged_at_s"] is not None:
        return "diverged"
    fraction = m["safety"]["safe_mode_fraction"]
    if fraction is not None and fraction > m["safety"]["max_safe_fraction"]:
        return "unsafe"
    if m["tracking_rms"] is None or m["prediction_rms"] is None:
        return "no_data"
    if not all(e["ok"] for e in m["expectations"]):
        return "expectations_failed"
    return "ok"


def lookup(metrics: dict, path: str):
    node = metrics
    for part in path.split("."):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]  # faults.0.recovery_s
            continue
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def check_expectations(sc: Scenario, metrics: dict) -> list[dict]:
    out = []
    for path, bound in sc.expectations.items():
        value = lookup(metrics, path)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if ok and bound.min is not None:
            ok = value >= bound.min
        if ok and bound.max is not None:
            ok = value <= bound.max
        out.append({"metric": path, "value": value, "min": bound.min, "max": bound.max, "ok": bool(ok)})
    return out
