"""`delaylab analyze`: where a scenario's predictors stop working under a constant delay.

Linearises each predictor's error dynamics (model-free PID predictor, eqs. 11-17;
high-gain predictor, eq. 85) and reports the delay margin, the largest constant
delay for which the characteristic quasi-polynomial keeps all its roots in the
left half-plane, with the crossover frequency where a root first reaches the
imaginary axis.  For the in-loop PID predictor it also reports the margin of the
loop closed through the controller (56) along each inertia mode of M(q0), and the
paper's own sufficient conditions (28)-(32), (58)-(62) for the scenario's delay bound.
With ``--design`` (``propose``) it also proposes PID-predictor gains that maximise the in-loop margin
(``delaylab.studies.design``) and prints the ``--set`` overrides that apply them.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from numpy.polynomial import Polynomial as P

from delaylab import scenario
from delaylab.results.exits import EXIT_BAD_INPUT
from delaylab.scenario import Scenario, build
from delaylab.studies import conditions, design


def delay_bound(spec) -> float | None:
    """The largest delay a measurement delay process can produce, where it has one."""
    d = spec.delay
    if d.kind == "constant":
        return d.value
    if d.kind in ("uniform", "held", "random_walk"):
        return d.high
    return None


def _margin(result: dict) -> dict:
    h = result["h"]
    return {"delay_margin_s": None if math.isinf(h) else h, "crossover_rad_s": result["w_c"]}


def predictor_margins(spec, dof: int) -> list[dict]:
    """One row per distinct gain of the predictor, S1 (the true motion) taken as exogenous."""
    if spec.kind == "pid":
        K = np.broadcast_to(np.asarray(spec.Ka, float), dof) + np.broadcast_to(np.asarray(spec.Kb, float), dof)
        return [{"gain": f"K = {k:g}", **_margin(conditions.pid_delay_margin(k, spec.alpha, spec.beta))}
                for k in sorted(set(K.tolist()))]
    if spec.kind == "high_gain":
        rows = []
        for kp in sorted(set(np.broadcast_to(np.asarray(spec.K_prime, float), dof).tolist())):
            if spec.injection == "full_state":
                rows.append({"gain": f"K' = {kp:g}", "delay_margin_s": conditions.high_gain_delay_margin(kp),
                             "crossover_rad_s": kp})
            else:
                s = P([0.0, 1.0])
                rows.append({"gain": f"K' = {kp:g}", **_margin(conditions.delay_margin(2 * kp * s + kp**2, s**2))})
        return rows
    return []


# Why a kind of predictor has no margin here (docs/ANALYSIS.md).
NOT_ANALYSED = {
    "kalman": "its gain is the Kalman filter's, recomputed every step from process_noise and measurement_noise: "
              "no fixed linear error dynamics to take a margin of",
    "smith": "it feeds no delayed error back (it replays the commands through the model), so it has no delay "
             "margin of its own: its error is the model's",
    "delayed_output": "it holds the last measurement and feeds nothing back: no margin",
    "custom": "a user's class: delaylab does not know its dynamics",
}

UNKNOWN_CONDITION = ("?: (32) and (62) ask K0 > ||N_d||_inf + ||dN_d/dt||_inf, a bound on the arm's unmodelled "
                     "dynamics N_d that only a run gives (`delaylab report` estimates it from its runs): not decided "
                     "here")


def _loop_context(sc: Scenario):
    """(dof, inertia modes of M(q0), Ku per joint or None for a controller other than (56), controller alpha)."""
    plant = build.make_plant(sc)
    dof = plant.dof
    q0 = build.joint_vector(sc.robot.q0, dof, "robot.q0")
    mus = conditions.inertia_modes(plant.inertia(q0))
    c = sc.controller
    if getattr(c, "kind", "tracking") != "tracking" or not hasattr(c, "Kc"):
        return dof, mus, None, None
    Ku = np.broadcast_to(np.asarray(c.Kc, float), dof) + np.broadcast_to(np.asarray(c.Kd, float), dof)
    return dof, mus, Ku, float(c.alpha)


def _pid_K(spec, dof: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(spec.Ka, float), dof) + np.broadcast_to(np.asarray(spec.Kb, float), dof)


def analyze(sc: Scenario) -> dict:
    dof, mus, Ku, alpha_u = _loop_context(sc)
    env = sc.robot.environment_force
    out = {"scenario": sc.name, "predictors": []}
    for spec, role in [(sc.predictor, "in loop"), *((s, "shadow") for s in sc.shadows)]:
        entry = {"name": spec.name, "kind": spec.kind, "role": role, "margins": predictor_margins(spec, dof)}
        if not entry["margins"]:
            entry["not_analysed"] = NOT_ANALYSED.get(spec.kind, f"no linearisation of {spec.kind!r} here")
        if spec.kind == "pid" and role == "in loop" and Ku is not None and np.all(Ku == Ku[0]):
            K = float(np.max(_pid_K(spec, dof)))
            # The controller's own alpha in s (53): the paper's single alpha only while both are equal.
            entry["closed_loop"] = [
                {"inertia_mode_1_per_kg_m2": mu, **_margin(conditions.pid_closed_loop_margin(
                    K, spec.alpha, spec.beta, mu=mu, Ku=float(Ku[0]), alpha_u=alpha_u, damping=env.damping,
                    stiffness=env.sine))}
                for mu in mus
            ]
        out["predictors"].append(entry)
    tau0 = delay_bound(sc.network.measurement)
    out["delay_bound_s"] = tau0
    p = sc.predictor
    if p.kind == "pid" and tau0 is not None:
        Kb, K0 = np.asarray(p.Kb, float), np.asarray(p.K0, float)
        out["theorem1"] = conditions.theorem1(p.alpha, p.beta, tau0, Kb, K0)
        if Ku is not None:
            out["theorem2"] = conditions.theorem2(p.alpha, p.beta, tau0, Kb, np.asarray(sc.controller.Kd, float),
                                                  Ku, K0)
    out["verdict"] = verdict(out)
    return out


def verdict(a: dict) -> str:
    """One line: the in-loop predictor's smallest margin (in the loop where it is known) against the bound."""
    e = a["predictors"][0]
    if "not_analysed" in e:
        return f"none: the in-loop predictor {e['name']} ({e['kind']}) is not analysed (above)"
    found = [(c["delay_margin_s"], f"with controller (56), mode 1/m = {_g(c['inertia_mode_1_per_kg_m2'])}")
             for c in e.get("closed_loop", [])] or [(m["delay_margin_s"], "the predictor alone") for m in e["margins"]]
    finite = [(h, where) for h, where in found if h is not None]
    tau0 = a["delay_bound_s"]
    if not finite:
        return f"delay margin: none (stable for any constant delay) for {e['name']}: stable under the bound"
    h, where = min(finite)
    if tau0 is None:
        return (f"delay margin {_ms(h).strip()} ({e['name']}, {where}); the measurement delay process has no "
                f"bound to compare it with")
    if h < tau0:
        return (f"delay margin {_ms(h).strip()} ({e['name']}, {where}) < the scenario's bound {_g(tau0)} s: "
                f"not guaranteed stable (a delay held above the margin diverges: docs/FINDINGS.md)")
    return (f"delay margin {_ms(h).strip()} ({e['name']}, {where}) >= the scenario's bound {_g(tau0)} s: stable "
            f"for every constant delay up to it (linearised)")


def _g(x: float) -> str:
    return f"{x:.4g}"


def _overrides(sc: Scenario, d: dict, same_kb: bool, controller_alpha: bool = False) -> list[str]:
    """The --set overrides that apply design ``d``'s gains to scenario ``sc``."""
    g = d["gains"]
    if sc.predictor.kind == "pid":
        sets = [f"predictor.Ka={_g(g['Ka'])}", *([] if same_kb and d["kb_kept"] else [f"predictor.Kb={_g(g['Kb'])}"]),
                f"predictor.alpha={_g(g['alpha'])}", f"predictor.beta={_g(g['beta'])}"]
    else:
        sets = [(f"predictor={{kind: pid, name: pid, Ka: {_g(g['Ka'])}, Kb: {_g(g['Kb'])}, "
                 f"alpha: {_g(g['alpha'])}, beta: {_g(g['beta'])}}}")]
    return sets + ([f"controller.alpha={_g(g['alpha'])}"] if controller_alpha else [])


def propose(sc: Scenario, how) -> dict:
    """`analyze --design`: PID-predictor gains maximising the in-loop margin, for a delay bound ``how`` [s]
    or, ``how == "process"``, the delay the scenario's measurement delay process asks to tolerate.

    The loop's context is the scenario's: the inertia modes of M(q0), Ku and the controller's alpha, f_e.
    K0 and Kb are kept (Ka = K - Kb; Kb = K / 2 when Kb is not below K).  A predictor in the loop that is
    not the PID one gets the PID spec's defaults for them, and the overrides replace it whole.
    """
    if how == "process":
        tol = design.tolerated_delay(sc.network.measurement.delay)
    else:
        tol = {"delay_s": float(how), "source": "given"}
    dof, mus, Ku, alpha_u = _loop_context(sc)
    env = sc.robot.environment_force
    p = sc.predictor
    if p.kind != "pid":
        from delaylab.scenario.schema import PidPredictorSpec

        p = PidPredictorSpec(kind="pid")
    kb_all = np.broadcast_to(np.asarray(p.Kb, float), dof)
    decoupled = Ku is not None and bool(np.all(Ku == Ku[0]))
    ctx = {"modes": mus if decoupled else (), "Ku": float(Ku[0]) if decoupled else 0.0, "alpha_u": alpha_u,
           "damping": env.damping, "stiffness": env.sine}
    d = design.design(tol["delay_s"], Kb=float(np.min(kb_all)), **ctx)
    d["tolerated"] = tol
    if not decoupled:
        d["objective"] += (" (the controller is not (56)" if Ku is None else
                           " (Ku differs between joints: the loop does not split into modes") + ")"
    same_kb = bool(np.all(kb_all == kb_all[0]))
    d["overrides"] = _overrides(sc, d, same_kb)
    if decoupled:
        # The paper has one alpha, in (10) and in (53); the scenario's controller.alpha apart is a choice.
        # Tied, the controller's alpha follows the predictor's: a larger margin, paid in tracking (ANALYSIS.md).
        t = design.design(tol["delay_s"], Kb=float(np.min(kb_all)), **{**ctx, "alpha_u": None})
        d["tied_alpha"] = {k: t[k] for k in ("gains", "kb_kept", "margin_s", "reaches_bound", "margins_by_mode",
                                             "on_edge", "k_inf_margin_s", "predictor_alone_margin_s")}
        d["tied_alpha"]["overrides"] = _overrides(sc, t, same_kb, controller_alpha=True)
    K_now = float(np.max(_pid_K(p, dof)))
    d["scenario_gains"] = {"pid_in_loop": sc.predictor.kind == "pid", "K": K_now, "alpha": float(p.alpha),
                           "beta": float(p.beta),
                           "margin_s": design._s(design.loop_margin(K_now, p.alpha, p.beta, **ctx))}
    g = d["gains"]
    d["theorem1"] = conditions.theorem1(g["alpha"], g["beta"], d["tau0_s"], g["Kb"], np.asarray(p.K0, float))
    return d


def _ms(x) -> str:
    return "   none (stable for any delay)" if x is None else f"{x * 1e3:9.4g} ms"


def _interval(d) -> str:
    """A feasible interval of delta, to 4 significant digits: ``(0.5, 19)``, or ``none``."""
    return "none" if d is None else f"({_g(d[0])}, {_g(d[1])})"


def format_report(a: dict) -> str:
    lines = [f"scenario {a['scenario']}: linearised constant-delay margins"]
    for e in a["predictors"]:
        if "not_analysed" in e:
            lines.append(f"  {e['name']:16s} {e['kind']:15s} {e['role']:8s} not analysed: {e['not_analysed']}")
        for m in e["margins"]:
            wc = m["crossover_rad_s"]
            lines.append(f"  {e['name']:16s} {e['kind']:15s} {e['role']:8s} {m['gain']:12s} margin {_ms(m['delay_margin_s'])}"
                         + (f"  crossover {wc:.4g} rad/s" if wc else ""))
        for c in e.get("closed_loop", []):
            lines.append(f"  {'':16s} with controller (56), mode 1/m = {c['inertia_mode_1_per_kg_m2']:.4g}: "
                         f"margin {_ms(c['delay_margin_s'])}")
    if a["delay_bound_s"] is not None:
        lines.append(f"  measurement delay bound tau0 = {a['delay_bound_s']:g} s")
    unknown = False
    for key in ("theorem1", "theorem2"):
        if key in a:
            lines.append(f"  {key}: {_conds(a[key])}; feasible delta {_interval(a[key]['delta'])}")
            unknown |= any(c["holds"] is None for c in a[key]["conditions"])
    if unknown:
        lines.append(f"  {UNKNOWN_CONDITION}")
    if "design" in a:
        lines.extend(format_design(a["design"]))
    lines.append(f"verdict: {a['verdict']}")
    return "\n".join(lines)


def _conds(result: dict) -> str:
    return ", ".join(f"{c['label']} {'ok' if c['holds'] else ('?' if c['holds'] is None else 'FAILS')}"
                     for c in result["conditions"])


def format_design(d: dict) -> list[str]:
    g, sg, srch, tol = d["gains"], d["scenario_gains"], d["search"], d["tolerated"]
    reach = "reaches" if d["reaches_bound"] else "does NOT reach"
    modes = ", ".join(f"1/m = {m['inertia_mode_1_per_kg_m2']:.4g}: {_ms(m['delay_margin_s']).strip()}"
                      for m in d["margins_by_mode"])
    r = srch["ranges"]
    whose = "the scenario's gains" if sg["pid_in_loop"] else "the PID predictor's default gains"
    lines = [
        f"  design for tau0 = {d['tau0_s']:g} s ({tol['source']}): maximise the {d['objective']}",
        (f"    proposed K = {_g(g['K'])} (Ka = {_g(g['Ka'])}, Kb = {_g(g['Kb'])}{' kept' if d['kb_kept'] else ''}; "
         f"K0 kept), alpha = {_g(g['alpha'])}, beta = {_g(g['beta'])}: margin {_ms(d['margin_s']).strip()}, "
         f"{reach} {d['tau0_s']:g} s"),
        (f"      {modes + '; ' if modes else ''}predictor alone {_ms(d['predictor_alone_margin_s']).strip()}; "
         f"these alpha, beta with K -> inf: {_ms(d['k_inf_margin_s']).strip()}"),
        (f"    {whose} (K = {_g(sg['K'])}, alpha = {_g(sg['alpha'])}, beta = {_g(sg['beta'])}): "
         f"margin {_ms(sg['margin_s']).strip()}"),
    ]
    if not d["reaches_bound"]:
        lines.append(f"    no gains in the search ranges reach {d['tau0_s']:g} s; the best is proposed")
    if d["on_edge"]:
        lines.append("    on the edge of the search ranges: "
                     + ", ".join(f"{k} at its {side} limit" for k, side in d["on_edge"].items()))
    lines.append(f"    theorem1 for tau0 = {d['tau0_s']:g} s: {_conds(d['theorem1'])}; feasible delta "
                 f"{_interval(d['theorem1']['delta'])}")
    lines.append(f"    search: {srch['grid_per_gain']}-point log grid per gain over K [{_g(r['K'][0])}, {_g(r['K'][1])}], "
                 f"alpha [{_g(r['alpha'][0])}, {_g(r['alpha'][1])}], beta [{_g(r['beta'][0])}, {_g(r['beta'][1])}], "
                 f"pattern search from the {srch['starts']} best to {max(srch['final_relative_step']) * 100:.2g} % "
                 f"steps; {srch['evaluations']} evaluations, margin resolution "
                 f"{srch['margin_resolution_s'] * 1e3:.2g} ms")
    lines.append("    apply with: " + _sets(d["overrides"]))
    if "tied_alpha" in d:
        t, tg = d["tied_alpha"], d["tied_alpha"]["gains"]
        lines.append(f"  with the controller's alpha tied to the predictor's (the paper's single alpha, (10) and (53)): "
                     f"K = {_g(tg['K'])}, alpha = {_g(tg['alpha'])}, beta = {_g(tg['beta'])}: margin "
                     f"{_ms(t['margin_s']).strip()}, {'reaches' if t['reaches_bound'] else 'does NOT reach'} "
                     f"{d['tau0_s']:g} s" + (f"; edges: {', '.join(f'{k} {v}' for k, v in t['on_edge'].items())}"
                                             if t["on_edge"] else ""))
        lines.append("    apply with: " + _sets(t["overrides"]))
    return lines


def _sets(overrides) -> str:
    return " ".join(f"--set '{o}'" if " " in o else f"--set {o}" for o in overrides)


def _design_arg(value):
    """``--design``: "process", or a delay bound in seconds (>= 0, finite)."""
    if isinstance(value, str) and value.strip().lower() == "process":
        return "process"
    try:
        tau0 = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"expected a delay bound in seconds or 'process', got {value!r}") from None
    if not (math.isfinite(tau0) and tau0 >= 0.0):
        raise ValueError(f"expected a delay bound >= 0 s, got {value!r}")
    return tau0


def main(args) -> int:
    how = getattr(args, "design", None)
    if how is not None:
        try:
            how = _design_arg(how)
        except ValueError as exc:
            print(f"delaylab: --design: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    sc = scenario.load(args.scenario, getattr(args, "overrides", None) or [])
    a = analyze(sc)
    if how is not None:
        a["design"] = propose(sc, how)
    print(format_report(a))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(a, f, indent=2, default=float)
    return 0
