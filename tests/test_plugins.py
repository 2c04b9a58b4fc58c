"""A user's own predictor and controller, named by a scenario: loaded, checked, and run where a built-in runs."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import delaylab
from delaylab.cli import main
from delaylab.runners import lockstep

HERE = Path(__file__).resolve().parent
SHORT = ["duration_s=3", "metrics.transient_s=1"]


def shadow(cls, **params):
    return f"shadows=[{{kind: custom, name: mine, class: 'plugin_cases:{cls}', params: {json.dumps(params)}}}]"


def test_a_shadow_of_ones_own_sees_every_measurement_the_cloud_takes(paper_yaml):
    r = lockstep.run(delaylab.load_scenario(paper_yaml, [*SHORT, shadow("HoldLast")]))
    mine = next(p for p in r.cloud.predictors if p.name == "mine")
    corrections = [c for c in mine.calls if c[0] == "correct"]
    assert len(corrections) == r.metrics["receiver"]["accepted"]
    assert [c[0] for c in mine.calls[:2]] == ["reset", "advance_to"]
    # Its q_hat is the held measurement at every step after the first correction.
    ts = r.timeseries
    rows = np.isfinite(ts["y"]).all(axis=1)
    np.testing.assert_array_equal(ts["q_hat_mine"][rows], ts["y"][rows])
    assert r.metrics["engine"] == "python"


def test_params_are_validated_by_the_class_and_passed(paper_yaml):
    r = lockstep.run(delaylab.load_scenario(paper_yaml, [*SHORT, shadow("WithParams", gain=2.0)]))
    rows = np.isfinite(r.timeseries["y"]).all(axis=1)
    np.testing.assert_allclose(r.timeseries["q_hat_mine"][rows], 2.0 * r.timeseries["y"][rows])
    with pytest.raises(delaylab.ScenarioError, match=r"shadows\.0\.params\.gain: Input should be less than"):
        lockstep.run(delaylab.load_scenario(paper_yaml, [*SHORT, shadow("WithParams", gain=3.0)]))


def test_a_class_that_asks_for_the_model_gets_the_clouds(paper_yaml):
    sc = delaylab.load_scenario(paper_yaml, [*SHORT, shadow("WantsModel")])
    from delaylab.scenario import build

    cloud = build.make_cloud(sc, 2)
    assert type(cloud.shadows[-1].model).__name__ == "TwoLinkArm"


@pytest.mark.parametrize("sets, needle", [
    ([shadow("Missing")], "shadows.0.class: 'plugin_cases' has no class 'Missing'"),
    (["shadows=[{kind: custom, name: x, class: 'no_such_module:X'}]"], "shadows.0.class: cannot import 'no_such_module'"),
    ([shadow("NoCorrect")], "shadows.0.class: plugin_cases:NoCorrect has no correct"),
    ([shadow("HoldLast", colour="red")], "shadows.0.params: plugin_cases:HoldLast refused them"),
    (["controller={kind: custom, class: 'plugin_cases:Nothing'}"], "controller.class: 'plugin_cases' has no class"),
    (["predictor={kind: custom, name: x, class: 'not a path'}"], "predictor.class"),
])
def test_bad_plugins_exit_2_naming_the_field(paper_yaml, tmp_path, capsys, sets, needle):
    code = main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", *(f"--set={s}" for s in [*SHORT, *sets])])
    assert code == 2 and needle in capsys.readouterr().err


def test_compiled_refuses_a_plugin_and_auto_says_python(paper_yaml):
    with pytest.raises(delaylab.ScenarioError, match="lockstep.engine: compiled cannot run this scenario: predictors mine"):
        lockstep.run(delaylab.load_scenario(paper_yaml, [*SHORT, shadow("HoldLast"), "lockstep.engine=compiled"]))


def test_a_controller_of_ones_own_drives_the_loop(paper_yaml):
    r = lockstep.run(delaylab.load_scenario(paper_yaml, [*SHORT, "controller={kind: custom, class: 'plugin_cases:Zero'}"]))
    assert np.all(r.timeseries["tau_cmd"] == 0.0)


def test_plugins_in_a_fleet_and_a_sweep(tmp_path, root):
    fleet = root / "scenarios" / "fleet4.yaml"
    r = delaylab.run(fleet, [*SHORT, shadow("HoldLast")])
    assert all(m["shadow"]["mine"]["prediction_rms"] is not None for m in r.metrics["robots"].values())
    rows = delaylab.sweep(root / "scenarios" / "paper.yaml", {"predictor.alpha": [4, 6]},
                          overrides=[*SHORT, shadow("HoldLast")], jobs=2)
    assert len(rows) == 2 and all(row["shadow.mine.prediction_rms"] > 0 for row in rows)


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_plugin_in_real_time(tmp_path, paper_yaml):
    """`delaylab up` with a user's shadow: the cloud process imports it and reports it like a built-in."""
    env = dict(os.environ, PYTHONPATH=str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "rt"
    res = subprocess.run([sys.executable, "-m", "delaylab", "up", str(paper_yaml), "--out", str(out), "--quiet",
                          "--no-recording", "--set=duration_s=3", "--set=metrics.transient_s=1",
                          f"--set={shadow('HoldLast')}"], env=env, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["shadow"]["mine"]["prediction_rms"] is not None


def test_a_plugin_in_a_sweep_on_a_dask_cluster(tmp_path, root, monkeypatch):
    """Dask's worker processes import the user's class as the local pool's do (it must be importable there)."""
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("PYTHONPATH", str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    grid = {"predictor.alpha": [4, 6]}
    overrides = [*SHORT, shadow("HoldLast")]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = delaylab.sweep(root / "scenarios" / "paper.yaml", grid, overrides=overrides,
                              scheduler=cluster.scheduler_address, out=tmp_path / "dask")
    local = delaylab.sweep(root / "scenarios" / "paper.yaml", grid, overrides=overrides, jobs=1, out=tmp_path / "local")
    assert [r["shadow.mine.prediction_rms"] for r in rows] == [r["shadow.mine.prediction_rms"] for r in local]
    assert all(r["shadow.mine.prediction_rms"] > 0 for r in rows)


@pytest.mark.parametrize("sets, pattern", [
    # correct runs at the first tick with a new measurement from 1.5 s on
    ([shadow("FailsLater")], r"delaylab: predictor 'mine' \(`plugin_cases:FailsLater`\) raised ValueError at "
                             r"t = (1\.5\d\d) s in `correct`: y has 2 joints, expected 7$"),
    (["controller={kind: custom, class: 'plugin_cases:ControllerFailsLater'}"],
     r"delaylab: controller \(`plugin_cases:ControllerFailsLater`\) raised KeyError at t = (0\.500) s in "
     r"`command`: 'gain'$"),
])
def test_a_plugin_that_raises_mid_run_is_named_and_the_rows_before_are_written(paper_yaml, tmp_path, capsys, sets,
                                                                              pattern):
    code = main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", "--quiet",
                 *(f"--set={s}" for s in [*SHORT, *sets])])
    err = capsys.readouterr().err.strip()
    found = re.fullmatch(pattern, err)
    assert code == 1 and found, err
    t_fail = float(found.group(1))
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["verdict"] == "plugin_error" and f"delaylab: {m['plugin_error']['message']}" == err
    ts = np.load(tmp_path / "timeseries.npz")
    # Every step before the one it raised in (1 ms steps), and none after.
    assert len(ts["t"]) == round(t_fail / 1e-3) and ts["t"][-1] < t_fail
    assert np.isfinite(ts["q"]).all()


def test_a_plugin_that_raises_at_reset_exits_1_with_its_name(paper_yaml, tmp_path, capsys):
    code = main(["run", str(paper_yaml), "--out", str(tmp_path / "o"), "--no-recording",
                 *(f"--set={s}" for s in [*SHORT, shadow("FailsAtReset")])])
    err = capsys.readouterr().err
    assert code == 1 and "predictor 'mine' (`plugin_cases:FailsAtReset`) raised RuntimeError at t = 0.000 s in " \
                         "`reset`: no calibration file (before the first step: nothing written)" in err
