"""delaylab's Python API: load a scenario, run it, sweep it, with what the command line does and nothing printed.

    import delaylab
    sc = delaylab.load_scenario("scenarios/paper.yaml", ["duration_s=30"])
    result = delaylab.run(sc)
    result.metrics["tracking_rms"], result.timeseries["q"]
    rows = delaylab.sweep("scenarios/paper.yaml", {"predictor.alpha": [4, 6]}, seeds=2)

Bad input raises :class:`delaylab.ScenarioError`, whose message is the command line's (it names the field).
The API is documented in docs/API.md.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from delaylab import scenario as scenario_mod
from delaylab.core.extras import require
from delaylab.results.fleet import fleet_metrics
from delaylab.runners import lockstep
from delaylab.runners.run import run_and_write
from delaylab.scenario import Scenario, ScenarioError
from delaylab.studies import sweep as sweep_mod


@dataclass
class RunResult:
    """One lockstep run: ``metrics`` as in metrics.json, ``timeseries`` as in timeseries.npz.

    A fleet's result has the fleet's metrics, an empty ``timeseries`` and each robot's result in ``robots``.
    ``files`` are what was written (none without ``out``).
    """

    metrics: dict
    timeseries: dict[str, np.ndarray]
    robots: dict[str, RunResult] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)

    def to_pandas(self):
        """The per-step series as a pandas DataFrame indexed by t [s], one column per joint of each vector
        (``q_0``, ``q_1``, ...).  The shim's per-delivery series (``shim_*``, their own times) are left out.
        Needs pandas (the ``pandas`` extra: ``pip install 'delaylab[pandas]'``)."""
        require("pandas", "RunResult.to_pandas", "pandas")
        import pandas as pd

        ts = self.timeseries
        if not ts:
            raise ValueError("a fleet's result has no series of its own: use result.robots[robot_id].to_pandas()")
        t = ts["t"]
        columns = {}
        for key, values in ts.items():
            if key == "t" or key.startswith("shim_") or len(values) != len(t):
                continue
            values = np.asarray(values)
            if values.ndim == 1:
                columns[key] = values
            else:
                columns.update({f"{key}_{j}": values[:, j] for j in range(values.shape[1])})
        return pd.DataFrame(columns, index=pd.Index(t, name="t"))


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """The validated scenario in ``path`` (on top of its ``base:``), with ``--set`` style overrides applied."""
    return scenario_mod.load(path, list(overrides))


def _scenario(scenario_or_path, overrides: Sequence[str]) -> Scenario:
    if isinstance(scenario_or_path, Scenario):
        if not overrides:
            return scenario_or_path
        data = scenario_or_path.model_dump(mode="json", exclude={"source_dir"})
        return scenario_mod.from_dict(data, list(overrides), scenario_or_path.source_dir)
    return load_scenario(scenario_or_path, overrides)


def run(scenario_or_path: Scenario | str | Path, overrides: Sequence[str] = (), out: str | Path | None = None,
        recording: bool = False) -> RunResult:
    """Run a scenario in lockstep, as ``delaylab run``; write its files into ``out`` if given.

    ``recording`` writes ``out/recording.rrd`` too (it needs ``out``).
    """
    sc = _scenario(scenario_or_path, overrides)
    if recording and out is None:
        raise ScenarioError("recording: a recording is written into out; give out=FOLDER")
    if out is None:
        if sc.fleet:
            runs = {m.robot.id: lockstep.run(m) for m in scenario_mod.fleet_members(sc)}
            return RunResult(fleet_metrics(sc, {rid: r.metrics for rid, r in runs.items()}), {},
                             {rid: RunResult(r.metrics, r.timeseries) for rid, r in runs.items()})
        r = lockstep.run(sc)
        return RunResult(r.metrics, r.timeseries)
    metrics, wrote, runs = run_and_write(sc, Path(out), recording=recording)
    if sc.fleet:
        return RunResult(metrics, {}, {rid: RunResult(r.metrics, r.timeseries) for rid, r in runs.items()}, wrote)
    (only,) = runs.values()
    return RunResult(metrics, only.timeseries, files=wrote)


def sweep(scenario_or_path: Scenario | str | Path, grid: Mapping[str, Iterable] | Sequence[str], seeds: int = 1,
          overrides: Sequence[str] = (), out: str | Path | None = None, jobs: int = 0,
          scheduler: str | None = None) -> list[dict]:
    """Run a scenario over a grid of field values and seeds, as ``delaylab sweep``: the rows of results.csv.

    ``grid`` maps a field to its values (``{"predictor.alpha": [4, 6]}``), or is a list of ``field=v1,v2``
    strings as ``--grid`` takes.  Runs go to a local process pool (``jobs``, 0: one per core), or to a Dask
    scheduler's address.  ``out`` keeps results.jsonl, results.csv and the figures (a rerun resumes).
    """
    items = list(grid.items()) if isinstance(grid, Mapping) else list(grid)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(out) if out is not None else Path(tmp)
        return sweep_mod.run_sweep(scenario_or_path, items, seeds=seeds, out=folder, overrides=list(overrides),
                                   jobs=jobs, scheduler=scheduler, progress=False).rows
