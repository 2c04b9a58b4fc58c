"""`delaylab benchmark`: the --quick subset re-measured and its verdicts checked against what the full run showed;
--add and --set end to end on short runs; the best rule, the outcomes and the wording on hand-made numbers.

The quick run is re-measured here (never read from docs/): a change to a predictor, the loop or the network
that moves a verdict below fails.
"""

import argparse
import json
import textwrap
from types import SimpleNamespace

import pytest

from delaylab.scenario import ScenarioError
from delaylab.studies import benchmark
from delaylab.studies.benchmark import added, evaluate, plan, render
from delaylab.studies.benchmark.definitions import BUILTIN_METHODS, QUICK_NETWORKS, QUICK_SEEDS, SHADOW_RUN_LOOP, Method


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="delaylab benchmark")
    benchmark.add_arguments(parser)
    return parser.parse_args(argv)


PLUGIN = '''
import numpy as np


class HoldLast:
    """The freshest sample, held: a plain-Python predictor of the protocol (docs/PLUGINS.md)."""

    def __init__(self, name, dof, gain=1.0):
        self.name, self.gain = name, gain
        self.q_hat, self.qd_hat = np.zeros(dof), np.zeros(dof)

    def reset(self, t0, q_hat0, qd_hat0):
        self.q_hat, self.qd_hat = np.array(q_hat0, float), np.array(qd_hat0, float)

    def advance_to(self, t, u):
        pass

    def correct(self, t, t_sample, y):
        self.q_hat = self.gain * np.asarray(y, float)


class Broken(HoldLast):
    def correct(self, t, t_sample, y):
        raise RuntimeError("broken on purpose")
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "bench_plugin.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))  # forked workers inherit it
    return "bench_plugin"


# ---------------------------------------------------------------- the command line


def test_every_option_has_help_with_its_default():
    parser = argparse.ArgumentParser()
    benchmark.add_arguments(parser)
    for action in parser._actions:
        if action.dest != "help":
            assert action.help and "default" in action.help, action.dest


def test_add_reads_a_class_with_json_params_and_a_yaml_mapping():
    m = added.parse_add('mine=pkg.mod:Cls:{"alpha": 0.3, "n": [1, 2]}')
    assert (m.name, m.builtin) == ("mine", False)
    assert m.spec == {"kind": "custom", "class": "pkg.mod:Cls", "params": {"alpha": 0.3, "n": [1, 2]}}
    assert added.parse_add("b=pkg.mod:Cls").spec == {"kind": "custom", "class": "pkg.mod:Cls", "params": {}}
    assert added.parse_add("hg5={kind: high_gain, K_prime: 5, name: ignored}").spec == {"kind": "high_gain",
                                                                                        "K_prime": 5}
    assert added.parse_add('c={class: "pkg.mod:Cls"}').spec == {"kind": "custom", "class": "pkg.mod:Cls"}


@pytest.mark.parametrize("text", ["nothing", "=pkg.mod:Cls", "bad name=pkg.mod:Cls", f"{SHADOW_RUN_LOOP}=a.b:C",
                                  "x=notaclass", "x=pkg.mod:Cls:{not json}", "x=pkg.mod:Cls:[1]", "x={a: [}"])
def test_add_refuses_malformed_values(text):
    with pytest.raises(ScenarioError, match="--add"):
        added.parse_add(text)


def test_add_refuses_a_taken_name():
    with pytest.raises(ScenarioError, match="taken"):
        added.with_added(BUILTIN_METHODS, [added.parse_add("smith_cv=a.b:C")])


def test_bad_numbers_of_seeds_or_jobs_are_bad_input(tmp_path):
    for argv in (["--seeds", "0"], ["--jobs", "-1"]):
        with pytest.raises(ScenarioError):
            benchmark.main(parse([*argv, "--out", str(tmp_path)]))


def test_a_failing_builtin_is_skipped_with_its_message_and_a_failing_added_one_is_bad_input(paper_yaml, plugin):
    from delaylab import scenario

    base = scenario.load(paper_yaml)
    broken = Method("broken", {"kind": "kalman", "process_noise": -1.0}, "invalid on purpose")
    ok, skipped = plan.runnable(str(paper_yaml), base, [BUILTIN_METHODS[2], broken])
    assert [m.name for m in ok] == ["delayed_output"] and "process_noise" in skipped["broken"]
    for spec, match in ((f"{plugin}:Broken", "broken on purpose"), ("no_such_module_x:C", "cannot import"),
                        (f"{plugin}:HoldLast:" + '{"nope": 1}', "refused")):
        with pytest.raises(ScenarioError, match=match):
            plan.runnable(str(paper_yaml), base, [added.parse_add(f"mine={spec}")])


def test_added_plugin_runs_in_the_loop_and_as_a_shadow_end_to_end(tmp_path, plugin):
    """Short runs (--set): the plugin gets its row on every network, in both roles, like the built-in methods."""
    out = tmp_path / "bench"
    args = parse(["--quick", "--seeds", "1", "--set", "duration_s=3", "--set", "metrics.transient_s=1",
                  "--add", f"hold={plugin}:HoldLast:" + '{"gain": 1.0}', "--add", "hg5={kind: high_gain, K_prime: 5}",
                  "--out", str(out)])
    assert benchmark.main(args) == 0
    data = json.loads((out / "benchmark.json").read_text())
    assert data["duration_s"] == 3 and data["seeds"] == [1] and sorted(data["networks"]) == sorted(QUICK_NETWORKS)
    assert {"hold", "hg5"} <= set(data["methods"]) and not data["methods"]["hold"]["builtin"]
    for net in QUICK_NETWORKS:
        for name in ("hold", "hg5"):
            cell = data["results"][net][name]
            assert [s["seed"] for s in cell["loop"]["seeds"]] == [1] and cell["loop"]["error"] == 0
            assert cell["shadow"]["error"] == 0
    uniform = data["results"]["uniform"]["hold"]
    assert uniform["loop"]["ok"] == uniform["shadow"]["ok"] == 1 and uniform["shadow"]["prediction"]["mean"] > 0
    text = (out / "BENCHMARK.md").read_text()
    assert "--set 'duration_s=3'" in text and all(f"| `{net}` | `hold` |" in text for net in QUICK_NETWORKS)
    assert all((out / "figures" / f).is_file() for f in data["figures"]) and len(data["figures"]) == 3


# ---------------------------------------------------------------- evaluation and wording on hand-made numbers

NETS = ("uniform", "held")


def loop_run(seed, name, tracking, prediction=1e-5, diverged=None):
    return {"seed": seed, "in_loop": name, "diverged_at_s": diverged, "tracking_rms": tracking, "sim_time_s": 60.0,
            "effective_delay": {"mean": 0.03, "p99": 0.06, "max": 0.1}, "engine": "compiled",
            "predictors": {name: {"prediction_rms": prediction, "convergence_time_s": 1.0, "diverged_at_s": diverged}}}


def shadow_run(seed, predictions: dict, loop_diverged=None):
    preds = {SHADOW_RUN_LOOP: {"prediction_rms": predictions.get("pid"), "convergence_time_s": 1.0,
                               "diverged_at_s": loop_diverged}}
    preds.update({m: {"prediction_rms": p, "convergence_time_s": 1.0,
                      "diverged_at_s": loop_diverged if m == "pid" else None} for m, p in predictions.items()})
    return {"seed": seed, "in_loop": SHADOW_RUN_LOOP, "diverged_at_s": loop_diverged, "tracking_rms": 0.011,
            "sim_time_s": 60.0 if loop_diverged is None else loop_diverged,
            "effective_delay": {"mean": 0.03, "p99": 0.06, "max": 0.1}, "engine": "compiled", "predictors": preds}


def hand_made(tracking: dict, predictions: dict, diverged=(), loop_diverged=None, error=None) -> evaluate.Benchmark:
    """Two networks, two seeds, three methods; ``tracking``/``predictions``: method -> per-seed values (the same on
    both networks); ``diverged``: (method, seed) pairs that diverge in the loop; ``loop_diverged``: when the shadow
    runs' PID loop diverges on `held` (None: never); ``error``: a (method, seed) whose loop run raises."""
    methods = tuple(Method(n, None, n) for n in tracking)
    seeds = (1, 2)
    results = {}
    for net in NETS:
        for i, s in enumerate(seeds):
            for m in tracking:
                gone = 3.0 if (m, s) in diverged else None
                results[("loop", m, net, s)] = ({"seed": s, "error": "RuntimeError: x"} if (m, s) == error else
                                               loop_run(s, m, tracking[m][i], predictions[m][i], gone))
            results[("shadow", net, s)] = shadow_run(s, {m: predictions[m][i] for m in tracking},
                                                     loop_diverged if net == "held" else None)
    the_plan = SimpleNamespace(scenario="x.yaml", overrides=(), seeds=seeds, quick=False, methods=methods, skipped={},
                               networks=NETS, base=SimpleNamespace(duration_s=60.0, metrics=SimpleNamespace(
                                   transient_s=20.0, convergence_band=0.01)))
    return evaluate.evaluate(the_plan, results)


TRACK = {"pid": [0.0111, 0.0112], "smith_cv": [0.0114, 0.0110], "delayed_output": [0.013, 0.013]}
PRED = {"pid": [2e-5, 2e-5], "smith_cv": [6e-6, 5e-6], "delayed_output": [5e-4, 5e-4]}


def test_best_is_the_lowest_mean_among_methods_ok_in_every_seed():
    bm = hand_made(TRACK, PRED)
    b = bm.best_loop["uniform"]
    assert (b.method, b.runner_up, b.wins, b.seeds) == ("pid", "smith_cv", 1, 2)  # mean 0.01115 < 0.0112; seed 1 only
    assert b.candidates == ("pid", "smith_cv", "delayed_output")
    s = bm.best_shadow["uniform"]
    assert (s.method, s.runner_up, s.wins) == ("smith_cv", "pid", 2)
    # pid diverging in one seed takes it out, whatever its numbers
    bm = hand_made(TRACK, PRED, diverged={("pid", 2)})
    assert bm.best_loop["uniform"].method == "smith_cv" and "pid" not in bm.best_loop["uniform"].candidates
    assert bm.loop["uniform"]["pid"].count("diverged") == 1 and bm.loop["uniform"]["pid"].ok_values("tracking") == [
        0.0111]
    # nobody ok in every seed: no best
    bm = hand_made(TRACK, PRED, diverged={(m, 1) for m in TRACK})
    assert bm.best_loop["uniform"].method is None and bm.best_loop["uniform"].candidates == ()


def test_a_diverging_shadow_loop_cuts_every_other_shadow_and_leaves_no_best():
    bm = hand_made(TRACK, PRED, loop_diverged=1.5)
    held = bm.shadow["held"]
    assert held["pid"].count("diverged") == 2 and held["smith_cv"].count("cut") == 2
    assert bm.best_shadow["held"].method is None and bm.best_shadow["uniform"].method == "smith_cv"
    assert evaluate.shadow_copy_agrees(bm) == {"uniform": True, "held": True}


def test_a_run_that_raises_is_an_error_cell_and_listed():
    bm = hand_made(TRACK, PRED, error=("smith_cv", 1))
    assert bm.loop["uniform"]["smith_cv"].count("error") == 1 and len(bm.errors) == 2
    assert "smith_cv" not in bm.best_loop["uniform"].candidates
    assert "error 1/2" in render.outcome(bm.loop["uniform"]["smith_cv"])


def test_wording_follows_the_numbers():
    text = render.render(hand_made(TRACK, PRED), {m: {} for m in TRACK})
    assert "- **uniform**: in the loop `pid` tracks best, 0.0112 [0.0111, 0.0112] rad against `smith_cv`'s " \
           "0.0112 [0.011, 0.0114] (0.448 % higher; lower in 1/2 seeds); within 1 % of it: `smith_cv`; as a shadow `smith_cv` predicts best, " \
           "5.5e-06 [5e-06, 6e-06] rad against `pid`'s 2e-05 [2e-05, 2e-05] (3.64 x higher; lower in 2/2 seeds)." \
           in text
    assert "Best in the loop: `pid` on 2 of 2 networks (uniform, held)." in text
    assert "`pid` in the loop diverged on no network." in text
    flipped = {"pid": TRACK["smith_cv"], "smith_cv": TRACK["pid"], "delayed_output": TRACK["delayed_output"]}
    text = render.render(hand_made(flipped, PRED, loop_diverged=1.5), {m: {} for m in TRACK})
    assert "in the loop `smith_cv` tracks best" in text and "Best in the loop: `smith_cv` on 2 of 2" in text
    assert "as a shadow nothing compares: the paper's PID loop of the shadow runs diverged in 2/2 seeds (at 1.5 " \
           "[1.5, 1.5] s), ending them before the transient ended" in text
    assert "Best as a shadow: `smith_cv` on 1 of 2 networks (uniform); none on 1 (held)." in text
    text = render.render(hand_made(TRACK, PRED, diverged={("pid", 1), ("pid", 2)}), {m: {} for m in TRACK})
    assert "`pid` in the loop diverged on uniform (2/2 seeds), held (2/2 seeds)." in text
    assert "the paper's PID did not run every seed without diverging (2/2 diverged)" in text


# ---------------------------------------------------------------- the quick subset, re-measured


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark")
    assert benchmark.main(parse(["--quick", "--out", str(out)])) == 0
    return json.loads((out / "benchmark.json").read_text()), (out / "BENCHMARK.md").read_text()


@pytest.mark.slow
def test_quick_measures_its_subset_at_full_length(quick):
    data, text = quick
    assert data["quick"] and data["seeds"] == list(range(1, QUICK_SEEDS + 1)) and data["duration_s"] == 60
    assert sorted(data["networks"]) == sorted(QUICK_NETWORKS)
    assert not data["errors"] and "--quick" in text


# The assertions below are the full run's verdicts (docs/BENCHMARK.md, seeds 1-10) on the quick subset, each with a
# margin that the full run clears widely; the observed values (seeds 1-2 / all 10 seeds) are in the comments.
GOOD = ("pid", "smith_cv", "smith_ca", "smith_mb", "kalman_mf", "kalman_mb")


def seeds_of(data, net, method, role) -> list[dict]:
    return data["results"][net][method][role]["seeds"]


def mean_of(data, net, method, role, field) -> float:
    return data["results"][net][method][role][field]["mean"]


@pytest.mark.slow
@pytest.mark.parametrize("net", ["uniform", "uniform_command_delay"])
def test_quick_in_the_loop_the_predicting_methods_track_alike_and_the_delayed_output_worse(quick, net):
    """pid, smith_* and kalman_* run every seed and track within 5 % of the best mean (observed: within 1.7 % / 1.3 %);
    the delayed output tracks more than 10 % above it (observed 18-20 % / 17-19 %); the high-gain predictor (K' = 3)
    loses the reference, tracking RMS above 1 rad (observed >= 11.8 rad), or diverges."""
    data, _ = quick
    for m in GOOD:
        assert data["results"][net][m]["loop"]["ok"] == QUICK_SEEDS, (net, m)
    best = min(mean_of(data, net, m, "loop", "tracking") for m in GOOD)
    assert data["best"][net]["loop"]["method"] in GOOD
    for m in GOOD:
        assert mean_of(data, net, m, "loop", "tracking") <= 1.05 * best, (net, m)
    assert mean_of(data, net, "delayed_output", "loop", "tracking") > 1.10 * best
    assert all(s["status"] == "diverged" or s["tracking"] > 1.0 for s in seeds_of(data, net, "high_gain_3", "loop"))


@pytest.mark.slow
def test_quick_the_high_gain_loop_diverges_only_with_the_command_delay(quick):
    """uniform: it never crosses the divergence limit (it tracks at 11.8-12.0 rad); with the command delay it
    diverges in every seed (observed at 32.7, 32.9 s / 25.3-45.6 s, of a 60 s run)."""
    data, _ = quick
    assert data["results"]["uniform"]["high_gain_3"]["loop"]["diverged"] == 0
    assert data["results"]["uniform_command_delay"]["high_gain_3"]["loop"]["diverged"] == QUICK_SEEDS
    for net in ("uniform", "uniform_command_delay"):
        assert all(data["results"][net][m]["loop"]["diverged"] == 0 for m in GOOD + ("delayed_output",))


@pytest.mark.slow
@pytest.mark.parametrize("net", ["uniform", "uniform_command_delay"])
def test_quick_as_shadows_the_kalman_filter_predicts_best_by_a_wide_margin(quick, net):
    """kalman_mf has the lowest prediction RMS, every other method at least 3x its RMS in every seed (observed at
    least 8.1x / 7.3x); smith_cv below half the paper's PID in every seed (observed 2.8x / 2.7x at least); the
    delayed output at least 10x the PID's (observed 23x at least)."""
    data, _ = quick
    assert data["best"][net]["shadow"]["method"] == "kalman_mf"
    pred = {m: [s["prediction"] for s in seeds_of(data, net, m, "shadow")] for m in data["methods"]}
    assert all(data["results"][net][m]["shadow"]["ok"] == QUICK_SEEDS for m in pred)
    for i in range(QUICK_SEEDS):
        assert min(v[i] for m, v in pred.items() if m != "kalman_mf") >= 3 * pred["kalman_mf"][i], (net, i)
        assert pred["smith_cv"][i] < pred["pid"][i] / 2 and pred["delayed_output"][i] > 10 * pred["pid"][i]


@pytest.mark.slow
def test_quick_held_delay_the_paper_pid_diverges_and_the_model_based_methods_track(quick):
    """held: the paper's PID diverges in the loop in every seed within 5 s (observed 1.44, 1.75 s / 1.05-2.59 s), the
    high-gain predictor within the 20 s transient (observed 5.8-6.7 s / 5.2-8.7 s); smith_mb and kalman_mb run every
    seed, tracking below 0.02 rad (observed at most 0.0115 / 0.0116 rad), and one of them tracks best.  The shadow runs'
    PID loop diverges in every seed, so no shadow is compared."""
    data, text = quick
    held = data["results"]["held"]
    assert all(s["status"] == "diverged" and s["diverged_at"] < 5.0 for s in held["pid"]["loop"]["seeds"])
    assert all(s["status"] == "diverged" and s["diverged_at"] < 20.0 for s in held["high_gain_3"]["loop"]["seeds"])
    for m in ("smith_mb", "kalman_mb"):
        assert held[m]["loop"]["ok"] == QUICK_SEEDS and held[m]["loop"]["tracking"]["max"] < 0.02
    assert data["best"]["held"]["loop"]["method"] in ("smith_mb", "kalman_mb")
    assert data["networks"]["held"]["shadow_runs_loop"]["diverged"] == QUICK_SEEDS
    assert data["best"]["held"]["shadow"]["method"] is None
    assert all(held[m]["shadow"]["ok"] == 0 for m in data["methods"])
    assert "as a shadow nothing compares: the paper's PID loop of the shadow runs diverged in 2/2 seeds" in text
