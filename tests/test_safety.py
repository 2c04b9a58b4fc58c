"""The verdict and the safe mode: a run whose robot spent too long in safe mode is not ok (metrics.max_safe_fraction)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delaylab import scenario
from delaylab.results import fleet
from delaylab.results.metrics import verdict
from delaylab.runners import lockstep

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
SHORT = ["duration_s=3", "metrics.transient_s=1"]
CUT = "network.command.loss={kind: bernoulli, p: 1}"  # no command ever reaches the robot


def judged(fraction, bound=0.05, diverged_at=None) -> str:
    return verdict({"diverged_at_s": diverged_at, "tracking_rms": 0.1, "prediction_rms": 0.1, "expectations": [],
                    "safety": {"safe_mode_fraction": fraction, "max_safe_fraction": bound}})


def test_the_bound_is_inclusive_and_comes_after_divergence():
    assert judged(0.05) == "ok" and judged(0.0500001) == "unsafe" and judged(None) == "ok"
    assert judged(1.0, bound=1.0) == "ok" and judged(0.0, bound=0.0) == "ok"
    assert judged(0.9, diverged_at=1.0) == "diverged"
    assert fleet.fleet_metrics(scenario.load(PAPER), {"a": {"verdict": "ok"}, "b": {"verdict": "unsafe"}})[
        "verdict"] == "unsafe"


@pytest.mark.parametrize("engine", ["python", "compiled"])
@pytest.mark.parametrize("cut", [CUT, "network.command.delay={kind: constant, value: 0.15}"])
def test_lockstep_run_without_commands_is_unsafe(engine, cut):
    """Commands lost, or each older than the 0.1 s watchdog timeout when it arrives: safe from t = 0.1 s on."""
    sc = scenario.load(PAPER, [*SHORT, cut, f"lockstep.engine={engine}"])
    m = lockstep.run(sc).metrics
    t = np.arange(3000) * sc.physics.dt
    safe_steps = np.sum(t - 0.0 > sc.robot.watchdog.timeout_s + 1e-12)  # a reference: every step past the timeout
    s = m["safety"]
    assert s["safe_mode_s"] == pytest.approx(safe_steps * sc.physics.dt)
    assert s["safe_mode_fraction"] == pytest.approx(safe_steps / 3000)
    assert m["verdict"] == "unsafe" and s["max_safe_fraction"] == 0.05
    if cut == CUT:
        assert s["commands_undelivered"] == s["commands_sent"] == 3000
    else:
        assert s["commands_undelivered"] == 150 and s["commands_sent"] == 3000  # the last 0.15 s in flight


def test_a_healthy_lockstep_run_is_ok_and_the_bound_is_the_scenarios():
    m = lockstep.run(scenario.load(PAPER, SHORT)).metrics
    assert m["verdict"] == "ok" and m["safety"]["safe_mode_s"] == 0 and m["safety"]["commands_undelivered"] == 0
    loose = lockstep.run(scenario.load(PAPER, [*SHORT, CUT, "metrics.max_safe_fraction=1"])).metrics
    assert loose["verdict"] == "ok"


def test_run_exits_1_when_unsafe(tmp_path):
    res = subprocess.run([sys.executable, "-m", "delaylab", "run", str(PAPER), "--out", str(tmp_path), "--quiet",
                          "--no-recording", *(f"--set={s}" for s in [*SHORT, CUT])],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr[-2000:]
    assert json.loads((tmp_path / "metrics.json").read_text())["verdict"] == "unsafe"


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_up_exits_1_when_unsafe(tmp_path):
    """Real time: the robot is safe all run long; `up` says so and exits 1."""
    out = tmp_path / "rt"
    res = subprocess.run([sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(out), "--quiet",
                          "--no-recording", *(f"--set={s}" for s in [*SHORT, CUT])],
                         capture_output=True, text=True, timeout=300)
    m = json.loads((out / "metrics.json").read_text())
    assert res.returncode == 1 and m["verdict"] == "unsafe" and m["partial"] is False, res.stderr[-2000:]
    s = m["safety"]
    # Every command the cloud sent, one per tick it made (1,643-3,242 measured: a saturated 2-core VM's cloud,
    # below the real-time robot and shim, skips ticks), was undelivered.
    ticks = len(np.load(out / "cloud.npz")["t"])
    assert s["safe_mode_fraction"] > 0.9 and s["commands_undelivered"] == s["commands_sent"] == ticks > 1000
