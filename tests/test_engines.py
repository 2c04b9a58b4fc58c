"""The two lockstep engines against each other: the python engine (the nodes' own ticks through live channels)
and the compiled rollout (the same kernels from one compiled loop, the delivery schedule computed ahead).

MuJoCo's rollout_test.py pattern, with a stronger bar: every series and every metric of a compiled run must
equal the python run's bit for bit, on every variant below, because both engines run the same kernels.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from delaylab import scenario
from delaylab.runners import lockstep
from delaylab.scenario import ScenarioError

pytest.importorskip("numba")

SHORT = ["duration_s=6", "metrics.transient_s=3"]

# Each exercises a path of the port: the channels' orderings and impairments, the watchdog, the receiver's
# policies and duplicate detection, cloud and publish rates, initialisation, every predictor kind, the
# history's trimming and stale lookups, diverging runs and retired shadows, other trajectories.
VARIANTS = {
    "paper": [],
    "fifo_diverges": ["network.measurement.ordering=fifo"],
    "wifi_both_ways": ["network.measurement.preset=wifi", "network.command.preset=wifi"],
    "loss_and_duplicates": ["network.measurement.duplicate=0.3", "network.measurement.loss={kind: bernoulli, p: 0.2}"],
    "command_delay_duplicates": ["network.command.delay={kind: uniform, low: 0.0, high: 0.2}",
                                 "network.command.duplicate=0.2"],
    "watchdog_damping": ["network.command.delay={kind: constant, value: 0.15}", "robot.watchdog.timeout_s=0.1",
                         "robot.watchdog.action=damping", "robot.watchdog.damping=0.5"],
    "arrival_receiver": ["cloud.receiver=arrival"],
    "resync_after_gaps": ["cloud.resync_gap_s=0.004", "network.measurement.loss={kind: bernoulli, p: 0.5}"],
    "first_measurement": ["cloud.initialise=first_measurement",
                          "network.measurement.delay={kind: constant, value: 0.05}"],
    "slower_cloud_and_publisher": ["robot.publish_every=3", "cloud.rate_hz=500"],
    "high_gain_in_loop": ["predictor={kind: high_gain, name: hg, K_prime: 3.0, injection: position, f: model_free}"],
    "shadows_retired": ["shadows=[{kind: high_gain, name: hg200, K_prime: 200.0}, {kind: delayed_output, name: raw},"
                        " {kind: pid, name: pid2, Ka: 10, Kb: 1, K0: 0.2, alpha: 2, beta: 3}]"],
    "held_delay_diverges": ["network.measurement.delay={kind: held, low: 0, high: 0.5, period_s: 0.5}"],
    "random_walk_step": ["network.measurement.delay={kind: random_walk}",
                         "trajectory={kind: step, initial: [0, 0], final: [0.3, -0.2], t_step: 1.0, rise_s: 0.5}"],
    "history_trimmed": ["predictor.history_s=0.6", "duration_s=12"],
    "history_too_short": ["predictor.history_s=0.2", "shadows.0.history_s=0.02", "duration_s=10"],
    "model_based": ["predictor.f=model_based", "shadows.0.f=model_based", "controller.feedforward=true"],
    "feedforward_model_free": ["controller.feedforward=true"],
    "smith_shadows": ["shadows=[{kind: smith, name: cv}, {kind: smith, name: ca, extrapolation: constant_acceleration},"
                      " {kind: smith, name: mb, f: model_based}]",
                      "network.command.delay={kind: uniform, low: 0.0, high: 0.05}"],
    "smith_in_loop": ["predictor={kind: smith, name: s, f: model_based}"],
    "model_based_first_measurement": ["predictor.f=model_based", "cloud.initialise=first_measurement",
                                      "cloud.rate_hz=250", "predictor.integration_dt=0.0015"],
    "model_based_diverges": ["predictor.f=model_based", "predictor.Ka=3e5", "duration_s=3", "metrics.transient_s=1"],
    "huge_gain_full_state": ["shadows=[{kind: high_gain, name: hgx, K_prime: 2e154}]"],
    "long_horizon": ["predictor.history_s=1e4", "shadows.0.history_s=1e7"],
    "chain7": ["@chain7"],
    "chain7_model_free_impaired": ["@chain7", "network.command.delay={kind: uniform, low: 0.0, high: 0.05}",
                                   "network.command.duplicate=0.3", "robot.watchdog.timeout_s=0.02",
                                   "shadows=[{kind: delayed_output, name: raw}, {kind: high_gain, name: hg, K_prime: 2.0}]"],
    "multisine_torque_limits": ["trajectory={kind: multisine, components: [{amplitude: [1.5, 1.0], omega: 3.0},"
                                " {amplitude: [0.3, 0.2], omega: 7.0}]}", "controller.Kc=40", "controller.Kd=40"],
    # The cloud's model from MuJoCo (its own copy of the MJCF, through mj_forward and mj_inverse): the model-based
    # PID predictor, Smith and Kalman, and the feedforward, on arm2 and on the Panda.
    "mujoco_model_based": ["cloud.model=mujoco", "predictor.f=model_based", "shadows.0.f=model_based",
                           "controller.feedforward=true"],
    "mujoco_mismatch_smith_kalman": ["cloud.model=mujoco",
                                     "cloud.model_mismatch={mass_scale: 1.2, bodies: {link2: 0.5}}",
                                     "predictor.f=model_based", "controller.feedforward=true",
                                     "shadows=[{kind: smith, name: smith, f: model_based},"
                                     " {kind: kalman, name: kalman, f: model_based}]"],
    "panda": ["@panda"],
    "panda_model_based_feedforward": ["@panda", "predictor.f=model_based", "controller.feedforward=true"],
    # Gains that drive tau + g(q) past the joints' limits: the recorded tau is what MuJoCo applied after its limit.
    "panda_torque_limited": ["@panda", "controller.Kc=[400, 400, 400, 400, 40, 40, 40]",
                             "controller.Kd=[400, 400, 400, 400, 40, 40, 40]"],
    # Gravity left to the cloud (its model has it; the feedforward carries g(q_d)): the arm leaves the reference.
    "panda_gravity_by_feedforward": ["@panda", "robot.gravity_compensation=false", "predictor.f=model_based",
                                     "controller.feedforward=true"],
    "kalman_shadows": ["shadows=[{kind: kalman, name: kf}, {kind: kalman, name: kfm, f: model_based}]"],
    "kalman_arrival_out_of_order": ["cloud.receiver=arrival", "network.measurement.duplicate=0.2",
                                    "shadows=[{kind: kalman, name: kf, history_s: 0.3},"
                                    " {kind: kalman, name: kfm, f: model_based}]"],
}


def both(paper_yaml, sets):
    """The node-code run and the compiled run; a first entry "@NAME" runs scenarios/NAME.yaml instead of the paper's."""
    path = paper_yaml
    if sets and sets[0].startswith("@"):
        path, sets = paper_yaml.parent / f"{sets[0][1:]}.yaml", sets[1:]
    runs = {e: lockstep.run(scenario.load(path, [*SHORT, *sets, f"lockstep.engine={e}"]))
            for e in ("python", "compiled")}
    return runs["python"], runs["compiled"]


def same_metric(a, b, path):
    """Floats to 1e-9, everything else (counts, verdicts, times of events, None) exactly, through dicts and lists."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            same_metric(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same_metric(x, y, f"{path}.{i}")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12, nan_ok=True), path
    else:
        assert b == a, path


def sets_of(name):
    return VARIANTS[name]


TIMING = ("wall_time_s", "real_time_factor", "engine")


def assert_identical(a, b):
    """Every series bit for bit (NaN where NaN), every metric exactly, the timing fields aside."""
    assert a.timeseries.keys() == b.timeseries.keys()
    for key in a.timeseries:
        np.testing.assert_array_equal(a.timeseries[key], b.timeseries[key], err_msg=key)
    assert {k: v for k, v in a.metrics.items() if k not in TIMING} == \
        {k: v for k, v in b.metrics.items() if k not in TIMING}


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("name", VARIANTS)
def test_the_engines_are_bit_identical(paper_yaml, name):
    python, compiled = both(paper_yaml, sets_of(name))
    assert python.metrics["engine"] == "python" and compiled.metrics["engine"] == "compiled"
    assert_identical(python, compiled)
    assert compiled.cloud.retired == python.cloud.retired
    for p, q in zip(python.cloud.predictors, compiled.cloud.predictors):
        np.testing.assert_array_equal(p.x, q.x)
        assert p.stale_measurements == q.stale_measurements


def test_interpreted_kernels_give_the_compiled_results(paper_yaml, tmp_path):
    """The kernels are one source for two compilers: run as plain Python (NUMBA_DISABLE_JIT) they give the
    compiled run's every number."""
    sets = ["duration_s=1.5", "metrics.transient_s=0.5", "shadows.0.f=model_based",
            "network.measurement.duplicate=0.2", "network.command.delay={kind: uniform, low: 0, high: 0.05}"]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    cmd = [sys.executable, "-m", "delaylab", "run", str(paper_yaml), "--out", str(tmp_path / "interpreted"),
           "--no-recording", "--quiet", "--set=lockstep.engine=python", *(f"--set={s}" for s in sets)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    compiled = lockstep.run(scenario.load(paper_yaml, [*sets, "lockstep.engine=compiled"]))
    interpreted = json.loads((tmp_path / "interpreted" / "metrics.json").read_text())
    assert {k: v for k, v in interpreted.items() if k not in TIMING} == \
        json.loads(json.dumps({k: v for k, v in compiled.metrics.items() if k not in TIMING}))
    with np.load(tmp_path / "interpreted" / "timeseries.npz") as z:
        for key in z.files:
            np.testing.assert_array_equal(z[key], compiled.timeseries[key], err_msg=key)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the node code's numpy, on the diverging variants
def test_the_variants_reach_the_paths_they_name(paper_yaml):
    """The table above is only worth its names if the runs take those paths (on the node code)."""
    def m(name):
        return both(paper_yaml, sets_of(name))[0].metrics

    assert m("paper")["verdict"] == "ok"
    assert m("fifo_diverges")["verdict"] == "diverged"
    assert m("held_delay_diverges")["verdict"] == "diverged"
    loss = m("loss_and_duplicates")
    assert loss["channels"]["measurement"]["lost"] > 0 and loss["receiver"]["duplicate"] > 0
    assert m("watchdog_damping")["robot"]["watchdog_entries"] > 0
    # Gaps of over 4 ms in the held sample times (half the samples lost) restart the predictors: another run.
    unsynced = both(paper_yaml, [*sets_of("resync_after_gaps"), "cloud.resync_gap_s=null"])[0].metrics
    assert m("resync_after_gaps")["prediction_rms"] != unsynced["prediction_rms"]
    assert m("shadows_retired")["shadow"]["hg200"]["diverged_at_s"] is not None
    assert m("command_delay_duplicates")["robot"]["stale_commands"] > 0
    short = both(paper_yaml, sets_of("history_too_short"))[0]
    assert short.cloud.shadows[0].stale_measurements > 0
    trimmed = both(paper_yaml, sets_of("history_trimmed"))[0].cloud.predictor
    assert trimmed.bank.hist_n[trimmed.index] < 5000  # of 12000 ticks: the history compacted at its capacity
    assert m("model_based_diverges")["verdict"] == "diverged"
    limited = both(paper_yaml, sets_of("panda_torque_limited"))[0].timeseries
    steps = np.isfinite(limited["tau_cmd"]).all(axis=1)
    assert (limited["tau"][steps] != limited["tau_cmd"][steps]).any()


def test_engine_choice_and_refusal(paper_yaml, monkeypatch):
    from delaylab.core import kernels

    assert lockstep.choose_engine(scenario.load(paper_yaml)) == "compiled"
    assert lockstep.choose_engine(scenario.load(paper_yaml, ["lockstep.engine=python"])) == "python"
    # Without numba, auto falls back to the node code and compiled refuses, naming the field.
    # Without a MuJoCo library it can call (a wheel laid out otherwise), the same.
    from delaylab.runners import rollout

    def no_library():
        raise RuntimeError("mujoco 9.9: no libmujoco beside the binding, or no _address")

    monkeypatch.setattr(rollout, "c_library", no_library)
    assert lockstep.choose_engine(scenario.load(paper_yaml)) == "python"
    with pytest.raises(ScenarioError, match="compiled cannot run this scenario: mujoco 9.9: no libmujoco"):
        lockstep.choose_engine(scenario.load(paper_yaml, ["lockstep.engine=compiled"]))
    monkeypatch.undo()
    monkeypatch.setattr(kernels, "compiled", lambda: False)
    monkeypatch.setattr(kernels, "MISSING", "numba does not import (test)")
    assert lockstep.choose_engine(scenario.load(paper_yaml)) == "python"
    with pytest.raises(ScenarioError, match="lockstep.engine: compiled cannot run this scenario: numba does not import"):
        lockstep.run(scenario.load(paper_yaml, [*SHORT, "lockstep.engine=compiled"]))
    with pytest.raises(ScenarioError, match="lockstep.engine"):
        scenario.load(paper_yaml, ["lockstep.engine=fast"])


def test_cli_says_which_engine_ran(paper_yaml, tmp_path):
    res = subprocess.run([sys.executable, "-m", "delaylab", "run", str(paper_yaml), "--out", str(tmp_path),
                          "--set", "duration_s=1", "--set", "metrics.transient_s=0.5"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "compiled engine)" in res.stdout
    assert json.loads((tmp_path / "metrics.json").read_text())["engine"] == "compiled"
