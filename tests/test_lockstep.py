"""The lockstep runner end to end: determinism, metrics, verdicts and exit codes."""

import json
import re

import numpy as np
import pytest

from delaylab import scenario
from delaylab.cli import main
from delaylab.results.summary import summary
from delaylab.runners import lockstep

SHORT = ["duration_s=4", "metrics.transient_s=2"]


def run(paper_yaml, *extra):
    return lockstep.run(scenario.load(paper_yaml, [*SHORT, *extra]))


def test_same_seed_is_bit_identical(paper_yaml):
    a, b = run(paper_yaml), run(paper_yaml)
    assert a.timeseries.keys() == b.timeseries.keys()
    for k in a.timeseries:
        np.testing.assert_array_equal(a.timeseries[k], b.timeseries[k])


def test_other_seed_gives_other_results(paper_yaml):
    a, b = run(paper_yaml, "seed=1"), run(paper_yaml, "seed=2")
    assert not np.array_equal(a.timeseries["effective_delay"], b.timeseries["effective_delay"])
    assert not np.array_equal(a.timeseries["q"], b.timeseries["q"])


def test_zero_delay_prediction_error_goes_to_zero(paper_yaml):
    r = run(paper_yaml, "network.measurement.delay={kind: constant, value: 0}", "duration_s=8", "metrics.transient_s=5")
    assert r.metrics["verdict"] == "ok"
    assert abs(r.timeseries["q"][0] - r.timeseries["q_hat_pid"][0]).max() > 0.1
    assert r.metrics["prediction_rms"] < 1e-5
    assert r.metrics["convergence_time_s"] < 3.0
    assert r.metrics["effective_delay"]["max"] == pytest.approx(0.0, abs=1e-12)


def test_constant_delay_is_seen_as_effective_delay(paper_yaml):
    r = run(paper_yaml, "network.measurement.delay={kind: constant, value: 0.02}")
    d = r.metrics["effective_delay"]
    assert d["p50"] == pytest.approx(0.02, abs=1.5e-3) and d["max"] == pytest.approx(0.02, abs=1.5e-3)


def test_delivered_delays_are_in_the_timeseries(paper_yaml):
    r = run(paper_yaml)
    ts, stats = r.timeseries, r.metrics["channels"]["measurement"]
    assert len(ts["shim_t_measurement"]) == len(ts["shim_delay_measurement"]) == stats["delivered"] > 3000
    assert 0.0 <= ts["shim_delay_measurement"].min() and ts["shim_delay_measurement"].max() <= 0.5
    assert stats["delay"]["mean"] == pytest.approx(ts["shim_delay_measurement"].mean())
    assert np.all(np.diff(ts["shim_t_measurement"]) >= 0)


def test_divergence_is_a_verdict_not_a_traceback(paper_yaml):
    r = run(paper_yaml, "network.measurement.delay={kind: constant, value: 0.3}")
    m = r.metrics
    assert m["verdict"] == "diverged"
    assert 0 < m["diverged_at_s"] < 4
    assert len(r.timeseries["t"]) == m["steps"] < 4000
    json.dumps(m, allow_nan=False)
    # What left the limit, checked against the rows: the first watched value over it at that step.
    quantity, joint, value = re.match(r"(\w+) joint (\d) = (\S+) rad", m["diverged_quantity"]).groups()
    k = int(np.searchsorted(r.timeseries["t"], m["diverged_at_s"] - 1e-9))
    row = r.timeseries[quantity][k]
    assert abs(row[int(joint) - 1]) > 100 and float(value) == pytest.approx(row[int(joint) - 1], rel=1e-5)
    shown = summary(m)
    assert f"what left its limit at t = {m['diverged_at_s']:.3f} s: {m['diverged_quantity']}" in shown
    assert "`delaylab analyze SCENARIO`" in shown and "docs/FINDINGS.md" in shown


def test_shadow_sees_the_same_measurements(paper_yaml):
    r = run(paper_yaml, "shadows=[{kind: pid, name: twin}]")
    np.testing.assert_array_equal(r.timeseries["q_hat_twin"], r.timeseries["q_hat_pid"])
    assert r.metrics["shadow"]["twin"]["prediction_rms"] == r.metrics["prediction_rms"]


def test_diverging_shadow_is_retired_without_stopping_the_run(paper_yaml):
    r = run(paper_yaml, "network.measurement.delay={kind: constant, value: 0.03}",
            "shadows=[{kind: high_gain, name: hg, K_prime: 80}]")
    assert r.metrics["verdict"] == "ok"
    assert r.metrics["shadow"]["hg"]["diverged_at_s"] is not None
    assert np.isnan(r.timeseries["q_hat_hg"][-1]).all()


def test_cli_run_writes_outputs_and_exit_codes(paper_yaml, tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(paper_yaml), "--out", str(out), "--quiet", "--set", "duration_s=3",
                 "--set", "metrics.transient_s=1", "--set", "expectations={tracking_rms: {max: 1.0}}"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in ("verdict", "tracking_rms", "tracking_max", "prediction_rms", "prediction_velocity_rms",
                "convergence_time_s", "effective_delay", "shadow", "sim_time_s", "wall_time_s", "steps"):
        assert key in m
    assert set(m["effective_delay"]) == {"mean", "p50", "p99", "max"}
    ts = np.load(out / "timeseries.npz")
    for key in ("t", "q", "qd", "q_desired", "q_hat_pid", "qd_hat_pid", "y", "effective_delay", "tau"):
        assert ts[key].shape[0] == m["steps"] == 3000
    assert main(["run", str(paper_yaml), "--out", str(out), "--quiet", "--set", "duration_s=3",
                 "--set", "metrics.transient_s=1", "--set", "expectations={tracking_rms: {max: 1.0e-9}}"]) == 1
    assert json.loads((out / "metrics.json").read_text())["verdict"] == "expectations_failed"


def test_watchdog_goes_safe_when_commands_stop_and_resumes(root):
    from delaylab.core.messages import TorqueCommand
    from robot_node.node import RobotNode
    from robot_node.plant import Plant

    plant = Plant(root / "models" / "arm2.xml")
    robot = RobotNode("arm0", plant, watchdog_timeout=0.01, safe_action="damping", safe_damping=2.0)
    robot.start(0.0, [0.0, 0.0], [1.0, 0.0])
    tau = np.array([0.5, 0.5])
    applied = []
    for k in range(60):
        now = k * 1e-3
        inbox = [TorqueCommand("arm0", k, now, now, tau)] if k < 20 or k >= 45 else []
        if k == 45:
            inbox = [TorqueCommand("arm0", 0, now, now, tau)]  # a restarted cloud numbers from 0 again
        qd = robot.plant.qd.copy()
        robot.tick(now, inbox)
        applied.append((robot.safe, robot.tau_applied.copy(), qd))
    assert not applied[25][0] and applied[35][0]
    np.testing.assert_allclose(applied[35][1], -2.0 * applied[35][2], rtol=1e-12)
    assert not applied[50][0] and np.array_equal(applied[50][1], tau)
    assert robot.counters()["watchdog_entries"] == 1


@pytest.mark.parametrize("age", [0.9, 1.1])
def test_the_watchdog_counts_a_commands_age_from_its_stamp(root, age):
    """Commands delayed by 0.9 timeouts are applied and hold the robot only until their stamp is a timeout
    old; commands delayed by 1.1 timeouts are never applied."""
    from delaylab.core.messages import TorqueCommand
    from robot_node.node import RobotNode
    from robot_node.plant import Plant

    timeout, dt = 0.1, 1e-3
    robot = RobotNode("arm0", Plant(root / "models" / "arm2.xml"), watchdog_timeout=timeout)
    robot.start(0.0)
    tau, delay, last_sent = np.array([0.3, -0.2]), age * timeout, 0.2
    sent = np.arange(0.0, last_sent + dt / 2, dt)
    applied, safe = [], []
    for k in range(700):
        now = k * dt
        inbox = [TorqueCommand("arm0", j, t, t, tau) for j, t in enumerate(sent) if abs(t + delay - now) < dt / 2]
        robot.tick(now, inbox)
        applied.append(np.array_equal(robot.tau_applied, tau))
        safe.append(robot.safe)
    applied, safe, t = np.array(applied), np.array(safe), np.arange(700) * dt
    if age < 1:
        # Held from the first arrival until the last command's stamp is a timeout old (0.3 s), not a timeout
        # after its arrival (0.39 s).
        assert applied[(t >= delay + dt) & (t <= last_sent + timeout - dt)].all()
        assert safe[t > last_sent + timeout + dt].all() and not applied[t > last_sent + timeout + dt].any()
    else:
        assert not applied.any() and robot.counters()["stale_commands"] == len(sent)


@pytest.mark.parametrize("action", ["zero", "damping"])
def test_every_applied_torque_is_finite_and_within_its_limit(root, action):
    """The safe actions and the clamp given NaN and inf velocities and commands: nothing non-finite reaches
    MuJoCo's ctrl, and nothing beyond the actuators' limits."""
    from delaylab.core.messages import TorqueCommand
    from robot_node.commands import clamp_entry, new_robot_state, watchdog_entry
    from robot_node.node import RobotNode
    from robot_node.plant import Plant

    plant = Plant(root / "models" / "arm2.xml")
    lo, hi = plant.tau_low, plant.tau_high
    bad = [np.nan, np.inf, -np.inf, 1e300, -1e300]
    state = tuple(new_robot_state(0.01, 2.0 if action == "damping" else 0.0, lo, hi))
    out = np.zeros(2)
    for a in bad:
        for b in bad + [0.5]:
            for entry, args in ((watchdog_entry, (1.0, np.array([a, b]), out)), (clamp_entry, (np.array([a, b]), out))):
                out[:] = 7.0
                entry(state, *args)
                assert np.isfinite(out).all() and (lo <= out).all() and (out <= hi).all(), (entry, a, b, out)
    robot = RobotNode("arm0", plant, watchdog_timeout=0.005, safe_action=action, safe_damping=2.0)
    robot.start(0.0)
    # The velocity the robot's watchdog reads, as a run that has diverged has it (MuJoCo's own stays finite:
    # given a NaN one, mj_step would warn and reset).
    robot._qd = np.array([np.nan, np.inf])
    for k in range(20):
        now = k * 1e-3
        robot.tick(now, [TorqueCommand("arm0", k, now, now, np.array([np.nan if k % 2 else np.inf, 1.0]))])
        assert np.isfinite(robot.tau_applied).all() and np.isfinite(plant.tau_input).all()
        assert (lo <= robot.tau_applied).all() and (robot.tau_applied <= hi).all()
    assert robot.safe and robot.counters()["dropped_commands"] == 20


def test_robot_drops_bad_and_stale_commands(root):
    from delaylab.core.messages import TorqueCommand
    from robot_node.node import RobotNode
    from robot_node.plant import Plant

    robot = RobotNode("arm0", Plant(root / "models" / "arm2.xml"), watchdog_timeout=0.1)
    robot.start(0.0)
    good = np.array([0.1, 0.2])
    robot.tick(0.0, [TorqueCommand("arm0", 5, 0.0, 0.0, good)])
    robot.tick(0.001, [TorqueCommand("arm0", 4, 0.001, 0.001, -good),  # older seq
                       TorqueCommand("arm1", 9, 0.001, 0.001, -good),  # other robot
                       TorqueCommand("arm0", 9, 0.001, 0.001, np.array([np.nan, 0.0])),
                       TorqueCommand("arm0", 9, 0.001, 0.001, np.ones(3)),
                       TorqueCommand("arm0", 9, -0.5, 0.001, -good)])  # older than the timeout
    assert np.array_equal(robot.tau_applied, good)
    assert robot.counters()["dropped_commands"] == 3 and robot.counters()["stale_commands"] == 2
    robot.tick(0.002, [TorqueCommand("arm0", 6, 0.002, 0.002, np.array([50.0, -50.0]))])
    assert np.array_equal(robot.tau_applied, [10.0, -10.0])


def test_cloud_can_start_from_the_first_measurement(paper_yaml):
    r = run(paper_yaml, "cloud.initialise=first_measurement", "network.measurement.delay={kind: constant, value: 0.02}")
    ts = r.timeseries
    first = int(np.argmax(np.isfinite(ts["y_t_sample"])))
    assert first == 20
    np.testing.assert_array_equal(ts["tau_cmd"][:first], 0.0)
    np.testing.assert_allclose(ts["q_hat_pid"][first], ts["q"][0], atol=1e-12)
    assert r.metrics["verdict"] == "ok" and r.metrics["prediction_rms"] < 1e-3


def test_held_measurement_series_is_the_sampled_plant_position(paper_yaml):
    """y[k] is the measurement held at step k: the true q recorded at its sample time, NaN before the first."""
    r = run(paper_yaml)
    ts = r.timeseries
    held = np.isfinite(ts["y_t_sample"])
    assert held.sum() > 3000 and held[-1]
    rows = np.rint(ts["y_t_sample"][held] / 1e-3).astype(int)
    np.testing.assert_array_equal(ts["y"][held], ts["q"][rows])
    assert np.isnan(ts["y"][~held]).all()
    assert np.all(np.diff(ts["y_t_sample"][held]) >= 0)  # the freshest receiver never goes back in sample time


def test_robot_clamp_equals_np_clip(paper_yaml):
    """The actuator clamp (robot_node.commands) against np.clip of tau with its non-finite elements zeroed,
    inside and outside every range."""
    from delaylab.scenario import build
    from robot_node.commands import clamp_entry, new_robot_state

    plant = build.make_plant(scenario.load(paper_yaml, SHORT))
    lo, hi = plant.tau_low, plant.tau_high
    state = tuple(new_robot_state(0.1, 0.0, lo, hi))
    out = np.zeros(plant.dof)
    for tau in ([0.3, -0.2], [10.0, -10.0], [12.0, 0.0], [-1e300, 3.0], [np.inf, -np.inf], [np.nan, 1.0], [1.0, np.nan]):
        tau = np.array(tau)
        clamp_entry(state, tau, out)
        np.testing.assert_array_equal(out, np.clip(np.where(np.isfinite(tau), tau, 0.0), lo, hi))


def test_runs_of_whole_check_blocks_and_the_counts_schedule(paper_yaml):
    """A run of exactly two check blocks completes (the last check has rows to look at) and the impairment
    counts are sampled at the end of every full block of CHECK_EVERY + 1 steps."""
    block = lockstep.CHECK_EVERY + 1
    r = run(paper_yaml, f"duration_s={2 * block * 1e-3}", "metrics.transient_s=0")
    assert r.metrics["steps"] == 2 * block and r.metrics["verdict"] == "ok"
    np.testing.assert_array_equal(r.timeseries["shim_t_measurement_counts"], r.timeseries["t"][[block - 1, 2 * block - 1]])
