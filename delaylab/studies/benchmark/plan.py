"""Which runs the benchmark makes: every method in the loop per network and seed, and one shadow run per network
and seed with the paper's PID in the loop and every method as a shadow.  Each method is probed first: a built-in
one that cannot run in this build is skipped with the reason, an added one that cannot is bad input."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from delaylab import scenario as scenario_mod
from delaylab.runners import lockstep
from delaylab.scenario import Scenario, ScenarioError
from delaylab.studies.benchmark.definitions import (
    NETWORKS,
    PROBE_S,
    QUICK_NETWORKS,
    QUICK_SEEDS,
    SHADOW_RUN_LOOP,
    Method,
)


@dataclass(frozen=True)
class RunJob:
    """One lockstep run: the scenario file with overrides."""

    key: tuple  # ("loop", method, network, seed) or ("shadow", network, seed)
    path: str
    overrides: tuple[str, ...]


@dataclass(frozen=True)
class Plan:
    scenario: str  # the scenario file as given
    overrides: tuple[str, ...]  # --set on it, before each network's and method's fields
    base: Scenario
    seeds: tuple[int, ...]
    quick: bool
    methods: tuple[Method, ...]  # those measured, in order
    skipped: dict  # built-in method -> why it cannot run in this build
    networks: tuple[str, ...]
    jobs: tuple[RunJob, ...]
    warm_up: Scenario  # the first network's shadow run of the built-in methods: what the pool's workers fork with


def spec_of(method: Method, base: Scenario) -> dict:
    """The method's predictor fields with its name (the scenario's own predictor for ``spec=None``)."""
    spec = base.predictor.model_dump(mode="json") if method.spec is None else dict(method.spec)
    return {**spec, "name": method.name}


def loop_overrides(method: Method, base: Scenario) -> tuple[str, ...]:
    """The method in the loop, no shadows (they would not change the loop, only cost time)."""
    return (f"predictor={json.dumps(spec_of(method, base))}", "shadows=[]")


def shadow_overrides(methods, base: Scenario) -> tuple[str, ...]:
    """The scenario's PID in the loop (renamed), every method a shadow on its measurements."""
    return (f"predictor.name={SHADOW_RUN_LOOP}", f"shadows={json.dumps([spec_of(m, base) for m in methods])}")


def probe(path: str, overrides) -> None:
    """A short run of the scenario: raises what the run raises, and a plugin's exception (which a run reports
    as its verdict, plugin_error) as a RuntimeError with its message."""
    sc = scenario_mod.load(path, [*overrides, f"duration_s={PROBE_S!r}", "metrics.transient_s=0"])
    raised = lockstep.run(sc).metrics.get("plugin_error")
    if raised:
        raise RuntimeError(raised["message"])


def runnable(path: str, base: Scenario, methods, overrides=()) -> tuple[list[Method], dict]:
    """The methods that run in the loop and as a shadow; why each built-in one that does not fails.

    A built-in method may be unfinished in this build (any exception skips it, with its message); an added
    one that fails is a ScenarioError naming it.
    """
    ok, skipped = [], {}
    for m in methods:
        try:
            probe(path, (*overrides, *loop_overrides(m, base)))
            probe(path, (*overrides, *shadow_overrides([m], base)))
        except Exception as exc:  # noqa: BLE001 - every failure of a method is reported, not raised
            if not m.builtin:
                if isinstance(exc, ScenarioError):
                    raise ScenarioError(f"--add {m.name}: {exc}") from None
                raise ScenarioError(f"--add {m.name}: the run fails: {type(exc).__name__}: {exc}") from None
            skipped[m.name] = f"{type(exc).__name__}: {str(exc).strip()}".replace("\n", " ")
        else:
            ok.append(m)
    return ok, skipped


def make(path: str, methods, seeds: int, quick: bool, overrides: tuple[str, ...] = ()) -> Plan:
    """Load the scenario with ``overrides`` (--set), probe the methods and list every run (seeds: the scenario's
    seed onwards)."""
    if not Path(path).is_file():
        raise ScenarioError(f"--scenario {path}: no such file")
    base = scenario_mod.load(path, list(overrides))
    if base.predictor.kind != "pid":
        raise ScenarioError(f"{path}: predictor.kind must be 'pid' (the paper's predictor), "
                            f"got {base.predictor.kind!r}")
    networks = QUICK_NETWORKS if quick else tuple(NETWORKS)
    n_seeds = min(seeds, QUICK_SEEDS) if quick else seeds
    seed_list = tuple(base.seed + i for i in range(n_seeds))
    for net in networks:  # a network this build's schema rejects is an error here, before any run
        scenario_mod.load(path, [*overrides, *NETWORKS[net].overrides])
    ok, skipped = runnable(path, base, methods, overrides)
    if not ok:
        raise ScenarioError("no method runs in this build: " + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    jobs = []
    for net in networks:
        for seed in seed_list:
            at = (*overrides, *NETWORKS[net].overrides, f"seed={seed}")
            jobs.append(RunJob(("shadow", net, seed), path, (*at, *shadow_overrides(ok, base))))
            jobs += [RunJob(("loop", m.name, net, seed), path, (*at, *loop_overrides(m, base))) for m in ok]
    # An added class runs on the python engine; the built-in ones compile, and the warm-up compiles them once.
    warm = scenario_mod.load(path, [*overrides, *NETWORKS[networks[0]].overrides,
                                    *shadow_overrides([m for m in ok if m.builtin], base)])
    return Plan(scenario=path, overrides=tuple(overrides), base=base, seeds=seed_list, quick=quick,
                methods=tuple(ok), skipped=skipped, networks=networks, jobs=tuple(jobs), warm_up=warm)
