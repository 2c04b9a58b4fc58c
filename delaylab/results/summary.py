"""What a run prints: a table of its errors, delays and expectations, for one robot or a fleet."""

from __future__ import annotations


def fmt(x, unit: str = "") -> str:
    """A number as the summaries show it (4 significant digits), '-' for none."""
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}{unit}"
    return f"{x}{unit}"


def summary(m: dict) -> str:
    """The summary of one robot's run (lockstep or real time)."""
    if "robots" in m:
        return fleet_summary(m)
    d = m["effective_delay"]
    lines = [
        f"scenario {m['scenario']}  seed {m['seed']}  verdict {m['verdict'].upper()}"
        + (f" at t = {m['diverged_at_s']:.3f} s" if m["diverged_at_s"] is not None else ""),
        f"  {_window(m):28s}{'rms':>12s}{'max':>12s}",
        f"  {'tracking error [rad]':28s}{fmt(m['tracking_rms']):>12s}{fmt(m['tracking_max']):>12s}",
        f"  {'prediction error [rad]':28s}{fmt(m['prediction_rms']):>12s}{fmt(m['prediction_max']):>12s}",
        f"  {'prediction error [rad/s]':28s}{fmt(m['prediction_velocity_rms']):>12s}",
        f"  convergence time {fmt(m['convergence_time_s'], ' s')}   effective delay mean {fmt(d['mean'], ' s')}"
        f" p99 {fmt(d['p99'], ' s')} max {fmt(d['max'], ' s')}",
    ]
    lines += ended_early(m)
    if m["shadow"]:
        lines.append("  shadow predictors (fed the same measurements, not in the loop): prediction error [rad]")
    for name, s in m["shadow"].items():
        lines.append(
            f"  shadow {name:21s}{fmt(s['prediction_rms']):>12s}{fmt(s['prediction_max']):>12s}"
            f"   conv {fmt(s['convergence_time_s'], ' s')}"
            + (f"   diverged at {s['diverged_at_s']:.3f} s" if s["diverged_at_s"] is not None else "")
        )
    for f in m.get("faults", ()):
        lines.append(fault_line(f))
    for e in m["expectations"]:
        bound = " and ".join(x for x in (e["min"] is not None and f">= {e['min']}",
                                         e["max"] is not None and f"<= {e['max']}") if x)
        lines.append(f"  expect {e['metric']} {bound}: {fmt(e['value'])}  {'ok' if e['ok'] else 'FAILED'}")
    lines.append(f"  {m['steps']} steps, {m['sim_time_s']:.3f} s simulated in {m['wall_time_s']:.3f} s wall"
                 f" (real-time factor {fmt(m['real_time_factor'])}"
                 + (f", {m['engine']} engine)" if "engine" in m else ")"))
    if "realtime" in m:
        lines.append(realtime_line(m))
    return "\n".join(lines)


def ended_early(m: dict) -> list[str]:
    """Why a run ended before its duration, and what to look at next."""
    if m.get("plugin_error"):
        return [f"  {m['plugin_error']['message']}",
                "  the run stopped there: the rows before that step are written"]
    if m["diverged_at_s"] is None:
        return []
    what = m.get("diverged_quantity")
    return ([f"  what left its limit at t = {m['diverged_at_s']:.3f} s: {what}"] if what else []) + [
        "  next: `delaylab analyze SCENARIO` gives the in-loop predictor's delay margin against the delays the run"
        " met;", "  docs/FINDINGS.md shows why a delay held for long diverges where one drawn per message does not"]


def _window(m: dict) -> str:
    """The window the errors are measured over, from the end of the transient (metrics.transient_s)."""
    window = m.get("error_window_s")
    return f"after the {window[0]:g} s transient" if window else ""


def fault_line(f: dict) -> str:
    """One fault of the run: when, the time in safe mode until recovery, the recovery time and its band."""
    when = f"{f['at_s']:g}-{f['until_s']:g} s" if f["until_s"] not in (None, f["at_s"]) else f"{f['at_s']:g} s"
    what = f["kind"] + (f" ({f['process']} {f['offset_s']:+g} s)" if f["kind"] == "clock_offset" else "")
    rec = f"recovered {fmt(f['recovery_s'], ' s')} after" if f["recovered"] else "not recovered by the end"
    lost = [f"{n} {c}" for c, n in (f.get("lost") or {}).items() if n]
    return (f"  fault {what} at {when}: safe {fmt(f['safe_s'], ' s')}, {rec} (band {fmt(f['band'])} rad)"
            + (f", lost {', '.join(lost)}" if lost else ""))


def fleet_summary(m: dict) -> str:
    """One line per robot and a worst-case line."""
    head = f"  {'robot':12s}{'seed':>6s}{'verdict':>22s}{'tracking rms':>14s}{'prediction rms':>16s}" \
           f"{'conv [s]':>10s}{'delay p99 [s]':>15s}"
    lines = [f"scenario {m['scenario']}  fleet of {len(m['robots'])}  verdict {m['verdict'].upper()}", head]
    for rid, r in m["robots"].items():
        delay = (r.get("effective_delay") or {}).get("p99")
        lines.append(f"  {rid:12s}{r.get('seed', '-'):>6}{r['verdict']:>22s}{fmt(r.get('tracking_rms')):>14s}"
                     f"{fmt(r.get('prediction_rms')):>16s}{fmt(r.get('convergence_time_s')):>10s}"
                     f"{fmt(delay):>15s}")
    w = m["worst"]
    lines.append(f"  {'worst':12s}{'':>6s}{'':>22s}{fmt(w['tracking_rms']['value']):>14s}"
                 f"{fmt(w['prediction_rms']['value']):>16s}{fmt(w['convergence_time_s']['value']):>10s}")
    if "realtime" in m:
        rt = m["realtime"]
        lines.append(f"  real time: {'PARTIAL, ' if m['partial'] else ''}restarts {rt.get('restarts') or 'none'}")
    return "\n".join(lines)


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.3g} ms"


def realtime_line(m: dict) -> str:
    """The real-time part of a robot's summary: partial, restarts, tick lateness, the watchdog."""
    rt = m["realtime"]
    lat = rt.get("robot_tick_lateness_s") or {}
    robot = m.get("robot", {})
    kills = f"fault kills {len(rt['fault_kills'])}, " if rt.get("fault_kills") else ""
    return (f"  real time: {'PARTIAL, ' if m.get('partial') else ''}restarts {rt.get('restarts') or 'none'}, {kills}"
            f"robot tick lateness p99 {_ms(lat.get('p99'))}, watchdog entries "
            f"{robot.get('watchdog_entries')} ({_ms(robot.get('watchdog_safe_s'))} safe)")


CHANNEL_COLUMNS = ("sent", "delivered", "lost", "duplicated", "reordered", "in_flight")


def channel_table(stats: dict) -> str:
    """A shim's channels as a table: the counts of each, and the mean and p99 of the delays it delivered."""
    lines = [f"  {'channel':12s}" + "".join(f"{c.replace('_', ' '):>11s}" for c in CHANNEL_COLUMNS)
             + f"{'delay mean':>12s}{'p99':>10s}"]
    for name, s in stats.items():
        d = s.get("delay") or {}
        lines.append(f"  {name:12s}" + "".join(f"{s.get(c, '-')!s:>11s}" for c in CHANNEL_COLUMNS)
                     + f"{_ms(d.get('mean')):>12s}{_ms(d.get('p99')):>10s}")
    return "\n".join(lines)


def counts_text(counts: dict) -> str:
    """Counters as ``accepted 4810, stale 12, duplicate 0, rejected 0``."""
    return ", ".join(f"{k} {v}" for k, v in counts.items())


def overruns_text(overruns: int, periods: int, period_s: float, what: str, then: str) -> str:
    """A loop's overruns, explained: how many of its periods started more than one period late, what the loop
    did then (``then``), and what the share says about the machine."""
    share = overruns / periods if periods else 0.0
    return (f"{overruns} overruns ({share:.2%} of {periods} {what}s started over one period, {1e3 * period_s:g} ms, "
            f"late; {then}): a quiet machine has under 0.1 %, and over about 1 % it is too loaded for this rate "
            f"(docs/REALTIME.md, Scheduling)")
