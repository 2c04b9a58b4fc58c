"""Sweeps: one lockstep scenario over a grid of field values and seeds, in parallel.

Runs go through the batch runner (``batch.run``): a local process pool by default, or an
existing Dask distributed cluster when a scheduler address is given, so the same command
scales from a laptop to a cluster.  Every finished run is appended to ``results.jsonl`` at
once, so an interrupted sweep resumes without redoing finished runs; at the end
``results.csv`` holds one row per run with every metric, and figures of the chosen metrics
are drawn: a line over a one-axis grid, heat maps over the first two axes of a larger one.
"""

from __future__ import annotations

import csv
import difflib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from delaylab import scenario as scenario_mod
from delaylab.runners import lockstep
from delaylab.scenario import Scenario, ScenarioError
from delaylab.scenario.values import read_value, yaml_error
from delaylab.studies import batch

DEFAULT_HEATMAP_METRICS = ("tracking_rms", "prediction_rms", "diverged")

# Black and white text contrast equally (WCAG 2 contrast ratio) with a colour of this relative luminance:
# (L + 0.05) / 0.05 = 1.05 / (L + 0.05).
EQUAL_CONTRAST_LUMINANCE = math.sqrt(1.05 * 0.05) - 0.05


@dataclass(frozen=True)
class Sweep:
    """What a sweep gives: every run's row in plan order, and the figures it wrote."""

    rows: list[dict]
    figures: list[Path]


def parse_grid(items: list[str]) -> list[tuple[str, list]]:
    """['a.b=1,2,3'] or ['a.b=[1, 2, 3]'] -> [('a.b', [1, 2, 3])]; each value is read as YAML 1.2 reads it
    (delaylab.scenario.values: ``4:6`` is a string, not base-60 246).  The bracketed form takes values that
    hold commas themselves: ``net.delay=[{kind: constant, value: 0.03}, {kind: constant, value: 0.06}]``."""
    grid = []
    for item in items:
        if "=" not in item:
            raise ScenarioError(f"--grid {item!r}: expected field=v1,v2,... or field=[v1, v2, ...]")
        key, raw = (part.strip() for part in item.split("=", 1))
        try:
            if raw.startswith("["):
                values = read_value(raw)
            else:
                values = [read_value(v) for v in raw.split(",") if v.strip()]
        except yaml.YAMLError as exc:
            raise ScenarioError(f"--grid {key}: {raw!r} is not a list of YAML values ({yaml_error(exc)}); write "
                                f"{key}=1,2,3 or {key}='[1, 2, 3]'") from None
        if not key or not isinstance(values, list) or not values:
            raise ScenarioError(f"--grid {item!r}: needs a field and at least one value")
        grid.append((key, values))
    return grid


def plan(grid: list[tuple[str, list]], seeds: list[int]) -> list[dict]:
    """Every combination of grid values and seeds, as {'params': {...}, 'seed': s, 'key': str}."""
    runs = []
    keys = [k for k, _ in grid]
    for combo in itertools.product(*(v for _, v in grid)):
        params = dict(zip(keys, combo))
        for seed in seeds:
            key = json.dumps({"params": params, "seed": seed}, sort_keys=True)
            runs.append({"params": params, "seed": seed, "key": key})
    return runs


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, list):
            if all(isinstance(x, (int, float, type(None))) for x in v):
                out.update({f"{name}.{i}": x for i, x in enumerate(v)})
        else:
            out[name] = v
    return out


def run_row(data: dict, source_dir: str, run: dict) -> dict:
    """One lockstep run in a worker: its seed and grid values, then its flattened metrics (picklable, JSON-safe)."""
    sc = scenario_mod.from_dict(data, _overrides(run), source_dir)
    m = lockstep.run(sc).metrics
    flat = flatten({k: v for k, v in m.items() if k != "expectations"})
    flat["diverged"] = 1.0 if m["verdict"] == "diverged" else 0.0
    return {"seed": run["seed"], **{f"param.{k}": v for k, v in run["params"].items()}, **flat}


def _overrides(run: dict) -> list[str]:
    return [f"{k}={json.dumps(v)}" for k, v in run["params"].items()] + [f"seed={run['seed']}"]


def metric_names(row: dict) -> list[str]:
    """The metrics a run's row holds that a figure can draw: every measured column but the text ones."""
    return [k for k, v in row.items()
            if k not in ("key", "seed") and not k.startswith("param.") and not isinstance(v, str)]


def _listing(names: list[str]) -> str:
    """``names`` with the per-index columns of one list shown once: ``tracking_rms_per_joint.0..1``."""
    shown, indices = [], {}
    for name in names:
        stem, _, last = name.rpartition(".")
        if stem and last.isdigit():
            if stem not in indices:
                shown.append(stem)
            indices.setdefault(stem, []).append(last)
        else:
            shown.append(name)
    return ", ".join(f"{n}.{indices[n][0]}..{indices[n][-1]}" if n in indices else n for n in shown)


def check_metrics(metrics, row: dict) -> None:
    """Refuse a ``--metrics`` entry that is not a number in a run's row, naming the ones that are."""
    names = metric_names(row)
    for metric in metrics:
        if metric in names:
            continue
        if metric in row:
            problem = f"{metric!r} is not a measured number (the first run has {row[metric]!r})"
        else:
            near = difflib.get_close_matches(metric, names, n=3)
            problem = f"no metric {metric!r} in a run's results" + (f"; did you mean {', '.join(near)}?"
                                                                       if near else "")
        raise ScenarioError(f"--metrics: {problem}\n  a run's metrics: {_listing(names)}\n  the first run is "
                            "kept in results.jsonl: the corrected command resumes from it")


def run_sweep(scenario: str | Path | Scenario, grid_items: list, *, seeds: int, out: Path, overrides=(),
              jobs: int = 0, scheduler: str | None = None, progress: bool = True,
              heatmap_metrics=DEFAULT_HEATMAP_METRICS) -> Sweep:
    """Run (or resume) the sweep and draw ``heatmap_metrics``: every run's row, in plan order, and the figures.

    ``scenario``: a scenario file or a loaded Scenario; ``grid_items``: ``field=v1,v2`` strings (``--grid``) or
    ``(field, [values])`` pairs.
    """
    if seeds < 1:
        raise ScenarioError(f"--seeds: at least 1, got {seeds}")
    if jobs < 0:
        raise ScenarioError(f"--jobs: at least 0 (0 = one per core), got {jobs}")
    if isinstance(scenario, Scenario):
        base = scenario_mod.from_dict(scenario.model_dump(mode="json", exclude={"source_dir"}), list(overrides),
                                      scenario.source_dir)
    else:
        base = scenario_mod.load(scenario, list(overrides))
    grid = [(k, list(v)) for k, v in (i for i in grid_items if not isinstance(i, str))] + \
        parse_grid([i for i in grid_items if isinstance(i, str)])
    runs = plan(grid, [base.seed + i for i in range(seeds)])
    data = base.model_dump(mode="json", exclude={"source_dir"})
    for r in runs:  # fail fast on a bad grid value, before any worker starts
        try:
            scenario_mod.from_dict(data, _overrides(r), base.source_dir)
        except ScenarioError as exc:
            axes = ", ".join(f"{k}={v!r}" for k, v in r["params"].items())
            raise ScenarioError(f"--grid: the run with {axes} is not a valid scenario: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    todo = [batch.Job(r["key"], (data, base.source_dir, r)) for r in runs]
    engine, log = batch.Engine(jobs, scheduler), out / "results.jsonl"
    metrics = list(heatmap_metrics)
    if metrics:
        # The metric names depend on the scenario (its shadows, its joints): the first run's row gives them,
        # so a misspelt metric stops the sweep after one run instead of after all of them.
        check_metrics(metrics, batch.run(run_row, todo[:1], engine, warm_up=base, log=log)[0])
    results = batch.run(run_row, todo, engine, warm_up=base, progress=batch.Bar(base.name) if progress else None,
                        log=log)
    rows = [{"key": r["key"], **res} for r, res in zip(runs, results)]
    write_csv(out / "results.csv", rows)
    return Sweep(rows, figures(out, rows, grid, metrics))


def figures(out: Path, rows: list[dict], grid: list[tuple[str, list]], metrics) -> list[Path]:
    """A line of each metric over a one-axis grid; heat maps over the first two axes of a larger one."""
    if not metrics:
        return []
    if len(grid) == 1:
        return lines(out, rows, grid[0], metrics)
    return heatmaps(out, rows, grid[0], grid[1], metrics, averaged=[k for k, _ in grid[2:]])


def write_csv(path: Path, rows: list[dict]) -> None:
    columns = []
    for row in rows:
        columns.extend(k for k in row if k not in columns and k != "key")
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def cell_values(rows: list[dict], params: dict, metric: str) -> list[float]:
    """The finite values of a metric over the runs whose grid values include ``params``."""
    vals = [r.get(metric) for r in rows if all(r.get(f"param.{k}") == v for k, v in params.items())]
    return [float(v) for v in vals if isinstance(v, (int, float)) and math.isfinite(v)]


def grid_means(rows: list[dict], ax: tuple[str, list], ay: tuple[str, list], metric: str):
    """Mean of a metric per (x, y) cell over seeds; NaN where no run gave a number."""
    (kx, vx), (ky, vy) = ax, ay
    table = np.full((len(vy), len(vx)), np.nan)
    for i, y in enumerate(vy):
        for j, x in enumerate(vx):
            vals = cell_values(rows, {kx: x, ky: y}, metric)
            if vals:
                table[i, j] = sum(vals) / len(vals)
    return table


def axis_stats(rows: list[dict], axis: tuple[str, list], metric: str) -> np.ndarray:
    """(mean, min, max) of a metric over seeds at each value of one axis, shape (3, n); NaN where none."""
    key, values = axis
    stats = np.full((3, len(values)), np.nan)
    for j, v in enumerate(values):
        vals = cell_values(rows, {key: v}, metric)
        if vals:
            stats[:, j] = sum(vals) / len(vals), min(vals), max(vals)
    return stats


def relative_luminance(rgb) -> float:
    """WCAG 2 relative luminance of an sRGB colour (components in 0-1; alpha ignored)."""
    def linear(c: float) -> float:
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(float(c)) for c in rgb[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def label_colour(rgb) -> str:
    """Black or white text, whichever contrasts more with a cell of colour ``rgb``."""
    return "black" if relative_luminance(rgb) > EQUAL_CONTRAST_LUMINANCE else "white"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _file(out: Path, kind: str, metric: str) -> Path:
    return out / f"{kind}_{metric.replace('.', '_')}.png"


def heatmap_figure(table: np.ndarray, ax: tuple[str, list], ay: tuple[str, list], title: str):
    """A heat map of ``table`` (rows: ``ay``'s values, columns: ``ax``'s), each cell labelled with its value."""
    plt = _pyplot()
    fig, axis = plt.subplots(figsize=(5.5, 4.2), dpi=90)
    im = axis.imshow(table, origin="lower", aspect="auto", cmap="viridis")
    axis.set_xticks(range(len(ax[1])), [str(v) for v in ax[1]])
    axis.set_yticks(range(len(ay[1])), [str(v) for v in ay[1]])
    axis.set_xlabel(ax[0])
    axis.set_ylabel(ay[0])
    axis.set_title(title)
    for (i, j), v in np.ndenumerate(table):
        # A cell with no number is not drawn: its label sits on the axes' background.
        cell = im.cmap(im.norm(v)) if np.isfinite(v) else axis.get_facecolor()
        axis.text(j, i, f"{v:.3g}" if np.isfinite(v) else "-", ha="center", va="center", fontsize=7,
                  color=label_colour(cell))
    fig.colorbar(im, ax=axis)
    fig.tight_layout()
    return fig


def heatmaps(out: Path, rows, ax, ay, metrics, averaged=()) -> list[Path]:
    """``heatmap_<metric>.png`` per metric: its mean over seeds (and the ``averaged`` axes) per (x, y) cell."""
    plt = _pyplot()
    over = ", ".join(["seeds", *averaged])
    paths = []
    for metric in metrics:
        fig = heatmap_figure(grid_means(rows, ax, ay, metric), ax, ay, f"{metric} (mean over {over})")
        path = _file(out, "heatmap", metric)
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def lines(out: Path, rows, axis: tuple[str, list], metrics) -> list[Path]:
    """``line_<metric>.png`` per metric: its mean over seeds at each value of the one axis, min-max shaded."""
    plt = _pyplot()
    key, values = axis
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    order = sorted(range(len(values)), key=lambda j: values[j]) if numeric else list(range(len(values)))
    x = [values[j] for j in order] if numeric else order
    paths = []
    for metric in metrics:
        mean, lo, hi = axis_stats(rows, axis, metric)[:, order]
        fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=90)
        ax.fill_between(x, lo, hi, alpha=0.25, label="min-max over seeds")
        ax.plot(x, mean, marker="o", label="mean over seeds")
        if not numeric:
            ax.set_xticks(x, [str(values[j]) for j in order])
        ax.set_xlabel(key)
        ax.set_ylabel(metric)
        ax.set_title(f"{metric} over {key}")
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = _file(out, "line", metric)
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths
