"""Fleets: one scenario per robot, scenario bases, and a lockstep fleet run against its robots run alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from delaylab import scenario
from delaylab.cli import main
from delaylab.results import fleet
from delaylab.runners import lockstep
from delaylab.scenario import ScenarioError

REPO = Path(__file__).resolve().parents[1]
FLEET4 = REPO / "scenarios" / "fleet4.yaml"
PAPER = REPO / "scenarios" / "paper.yaml"
SHORT = ["duration_s=3", "metrics.transient_s=1"]


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_members_take_id_seed_and_their_own_changes():
    sc = scenario.load(FLEET4)
    members = scenario.fleet_members(sc)
    assert [m.robot.id for m in members] == ["arm0", "arm1", "arm2", "arm3"]
    assert [m.seed for m in members] == [sc.seed + i for i in range(4)]
    assert all(not m.fleet for m in members)
    assert members[0].network.measurement.delay.high == 0.2 and members[1].network.measurement.delay.high == 0.1
    assert members[2].network.measurement.delay.kind == "lognormal"  # `set` replaces: the preset's delay, not paper's
    assert members[2].network.command.loss.kind == "gilbert_elliott"
    assert members[3].robot.q0 == [-0.1, 0.2] and members[0].robot.q0 == sc.robot.q0
    # Nothing else differs from the base scenario.
    base = sc.model_dump(exclude={"fleet", "seed", "robot", "network"})
    assert members[0].model_dump(exclude={"fleet", "seed", "robot", "network"}) == base
    assert members[0].network.command == sc.network.command
    assert members[0].resolve(members[0].physics.model) == sc.resolve(sc.physics.model)
    assert members[0].resolve(members[0].physics.model).is_file()


def test_without_a_fleet_the_scenario_is_its_only_member():
    sc = scenario.load(PAPER)
    assert scenario.fleet_members(sc) == [sc]


@pytest.mark.parametrize(
    "fleet_yaml,needle",
    [
        ("[{id: a}, {id: a}]", "robot ids must be unique, repeated: ['a']"),
        ("[{id: 'a/b'}]", "fleet.0.id: String should match pattern"),
        ("[{id: a, set: {realtime.spin_s: 0}}]", "'realtime.spin_s' cannot differ between robots"),
        ("[{id: a, set: {cloud.rate_hz: 500}}]", "'cloud.rate_hz' cannot differ between robots"),
        ("[{id: a, set: {robot.id: b}}]", "'robot.id' cannot differ between robots"),
        ("[{id: a, seed: -1}]", "fleet.0.seed: Input should be greater than or equal to 0"),
        ("[{id: a}, {id: b, set: {predictor.Kb: 0}}]", "fleet.1.set: predictor.Kb"),
        ("[{id: a, set: {shadows.3.K_prime: 1}}]", "fleet.0.set: shadows.3.K_prime: shadows.3 is not an index of a list of 1"),
        ("[{id: a, set: {robot: {q0: [0.1, 0.1]}}}]", "fleet.0.set: changes robot.id, which the fleet shares"),
        ("[{id: a, set: {cloud: {rate_hz: 500}}}]", "fleet.0.set: changes cloud.rate_hz, which the fleet shares"),
        ("[{id: a, set: {seed: 9}}]", "'seed' cannot differ between robots"),
    ],
)
def test_bad_fleets_name_the_entry(tmp_path, fleet_yaml, needle):
    path = write(tmp_path / "f.yaml", f"base: paper.yaml\nfleet: {fleet_yaml}\n")
    (tmp_path / "paper.yaml").write_text(PAPER.read_text().replace("../models", str(REPO / "models")))
    with pytest.raises(ScenarioError) as err:
        scenario.fleet_members(scenario.load(path))
    assert needle in str(err.value)


def test_base_merges_sections_field_by_field(tmp_path):
    write(tmp_path / "a.yaml", "seed: 3\npredictor: {kind: pid, Ka: 10, alpha: 2}\nshadows: [{kind: high_gain, name: h}]\n")
    write(tmp_path / "b.yaml", "base: a.yaml\npredictor: {alpha: 4}\nshadows: []\n")
    sc = scenario.load(tmp_path / "b.yaml", ["seed=5"])
    assert (sc.seed, sc.predictor.Ka, sc.predictor.alpha, sc.shadows) == (5, 10.0, 4.0, [])


def test_bad_bases(tmp_path):
    write(tmp_path / "loop.yaml", "base: loop.yaml\n")
    write(tmp_path / "far.yaml", "base: ../paper.yaml\n")
    write(tmp_path / "gone.yaml", "base: nowhere.yaml\n")
    for name, needle in [("loop", "includes itself"), ("far", "same folder"), ("gone", "cannot read scenario")]:
        with pytest.raises(ScenarioError, match=needle):
            scenario.load(tmp_path / f"{name}.yaml")


def test_fleet_metrics_take_the_worst_robot():
    sc = scenario.load(FLEET4)
    per = {"arm0": {"verdict": "ok", "tracking_rms": 0.02, "prediction_rms": 1e-5, "convergence_time_s": 2.0},
           "arm1": {"verdict": "diverged", "tracking_rms": 0.03, "prediction_rms": 1e-6, "convergence_time_s": None},
           "arm2": {"verdict": "expectations_failed", "tracking_rms": 0.01, "prediction_rms": 3e-5,
                    "convergence_time_s": 1.0}}
    m = fleet.fleet_metrics(sc, per)
    assert m["verdict"] == "diverged"
    assert m["worst"]["tracking_rms"] == {"value": 0.03, "robot": "arm1"}
    assert m["worst"]["prediction_rms"] == {"value": 3e-5, "robot": "arm2"}
    assert m["worst"]["convergence_time_s"] == {"value": None, "robot": None}  # arm1 never converged
    assert fleet.fleet_metrics(sc, {"arm0": per["arm0"]})["verdict"] == "ok"


def test_lockstep_fleet_is_its_robots_run_alone(tmp_path):
    """`delaylab run` of a fleet writes each robot's results, identical to that robot's scenario run by itself."""
    out = tmp_path / "f"
    code = main(["run", str(FLEET4), "--out", str(out), "--quiet", *(f"--set={s}" for s in SHORT)])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert list(m["robots"]) == ["arm0", "arm1", "arm2", "arm3"] and m["verdict"] == "ok"
    # arm2 by hand: fleet4.yaml without its fleet, as one robot, with arm2's entry written out as overrides.
    arm2 = ["fleet=[]", "robot.id=arm2", "seed=3",  # the scenario's seed 1 + arm2's index 2
            "network.measurement={preset: wifi}", "network.command={preset: wifi}"]
    alone = tmp_path / "arm2_alone"
    assert main(["run", str(FLEET4), "--out", str(alone), "--quiet", "--no-recording",
                 *(f"--set={s}" for s in [*SHORT, *arm2])]) == 0
    mine = json.loads((out / "arm2" / "metrics.json").read_text())
    ref = json.loads((alone / "metrics.json").read_text())
    assert m["robots"]["arm2"]["tracking_rms"] == ref["tracking_rms"]
    assert m["robots"]["arm2"]["robot_id"] == "arm2" and m["robots"]["arm2"]["seed"] == 3
    wall = ("wall_time_s", "real_time_factor")
    assert {k: v for k, v in mine.items() if k not in wall} == {k: v for k, v in ref.items() if k not in wall}
    with np.load(out / "arm2" / "timeseries.npz") as z, np.load(alone / "timeseries.npz") as r:
        assert z.files == r.files
        for key in z.files:
            np.testing.assert_array_equal(z[key], r[key], err_msg=key)
    # Each robot has its own delay process: the seeds differ, so do the delays.
    with np.load(out / "arm0" / "timeseries.npz") as a, np.load(out / "arm1" / "timeseries.npz") as b:
        assert not np.array_equal(a["effective_delay"], b["effective_delay"])
    assert (out / "recording.rrd").is_file()


def test_fleet_recording_holds_every_robot_under_its_prefix(tmp_path):
    from rerun.chunk import RrdReader

    from tests.test_recording import scalars

    out = tmp_path / "f"
    assert main(["run", str(FLEET4), "--out", str(out), "--quiet", *(f"--set={s}" for s in SHORT)]) == 0
    [entry] = RrdReader(out / "recording.rrd").recordings()
    store = RrdReader(out / "recording.rrd").stream().collect()
    for rid in ("arm0", "arm3"):
        with np.load(out / rid / "timeseries.npz") as z:
            t, v = scalars(store, f"/robots/{rid}/joint/joint1/q")
            np.testing.assert_allclose(t, z["t"], atol=1e-9)
            np.testing.assert_array_equal(v, z["q"][:, 0])
            t, v = scalars(store, f"/robots/{rid}/joint/joint2/q_hat/pid")
            np.testing.assert_array_equal(v, z["q_hat_pid"][:, 1])


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_up_serves_a_fleet_from_one_cloud(tmp_path):
    """Two of scenarios/fleet4.yaml's robots in real time: two robot processes, one shim, one cloud; each tracks.

    This checks the fleet's plumbing, not its performance (docs/FLEETS.md has the figures for all four). All
    four robots' six processes took 1.9 of this 2-core VM's cores (threads' CPU over 5 s) on a slow day, with
    robot tick lateness p99 10-40 ms and arm0 (0-0.2 s delay at 250 Hz, the least margin) diverging in 4 of 6
    runs. Two robots (arm0, the widest random delay, and arm3, a constant delay and its own start) took 1.6
    cores, tick lateness p99 0.2-0.5 ms, tracking RMS as lockstep's in 3 of 3 runs. Per robot: tracking RMS
    under 3x its own lockstep run's (measured 0.95-1.10x of four beside a CPU hog; a robot that gets no
    commands drifts to 4.4x (arm0) and 7.2x (arm3)); no divergence; at most 20 % of the run in safe mode; the
    measurements reached the cloud; its own delay process, cloud process and namespace.
    """
    import subprocess
    import sys

    import yaml

    from tests.test_realtime import entities, processes_mentioning

    served = ["arm0", "arm3"]
    entries = [e for e in yaml.safe_load(FLEET4.read_text())["fleet"] if e["id"] in served]
    # A loaded machine can stall a robot for a few tenths of a second, so the bound is 20 % here, not 5 %.
    sets = ["duration_s=10", "metrics.transient_s=5", "metrics.max_safe_fraction=0.2", f"fleet={json.dumps(entries)}"]
    out = tmp_path / "rt"
    res = subprocess.run([sys.executable, "-m", "delaylab", "up", str(FLEET4), "--out", str(out), "--quiet",
                          *(f"--set={s}" for s in sets)], capture_output=True, text=True, timeout=180)
    m = json.loads((out / "metrics.json").read_text())
    assert res.returncode == 0, (res.stderr[-3000:], m.get("verdict"), m.get("failure"),
                                 {r: (v.get("verdict"), v.get("safety")) for r, v in m.get("robots", {}).items()})
    assert m["verdict"] == "ok" and m["partial"] is False and list(m["robots"]) == served
    cloud = json.loads((out / "cloud.json").read_text())
    assert cloud["robots"] == served
    for member in scenario.fleet_members(scenario.load(FLEET4, sets)):
        rid = member.robot.id
        r = m["robots"][rid]
        lock = lockstep.run(member).metrics
        assert r["robot_id"] == rid and r["verdict"] == "ok", rid
        assert r["tracking_rms"] < 3 * lock["tracking_rms"], rid
        assert r["receiver"]["accepted"] > 0.25 * lock["receiver"]["accepted"] and r["receiver"]["rejected"] == 0, rid
        assert r["robot"]["watchdog_safe_s"] <= 0.2 * member.duration_s, rid
        # One cloud process served it, in its own namespace: its status sits in the robot's folder.
        status = json.loads((out / rid / "cloud.json").read_text())
        assert status["pid"] == cloud["pid"] and status["robot_id"] == rid
        assert json.loads((out / rid / "robot.json").read_text())["robot_id"] == rid
    # Each robot's own delay process: arm3's steady 30 ms link, arm0's 0-0.2 s (median 0.1 s drawn; the p99 of
    # what the shim measures carries the machine's stalls).
    delays = {rid: m["robots"][rid]["realtime"]["shim_delay"]["measurement"] for rid in m["robots"]}
    assert delays["arm3"]["p50"] == pytest.approx(0.03, abs=0.002)
    assert delays["arm0"]["p50"] == pytest.approx(0.10, abs=0.015)
    merged = entities(out / "recording.rrd")
    for rid in m["robots"]:
        assert {f"/robots/{rid}/joint/joint1/q", f"/robots/{rid}/joint/joint1/q_hat/pid",
                f"/robots/{rid}/shim/measurement/delay"} <= merged
    assert processes_mentioning(str(out)) == []
    # The by-hand tools on the fleet's folder: collect merges it again; clear removes only a run's files.
    again = subprocess.run([sys.executable, "-m", "delaylab.realtime", "collect", str(FLEET4), "--out", str(out),
                            "--quiet", *(f"--set={s}" for s in sets)], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    m2 = json.loads((out / "metrics.json").read_text())
    assert {r: x["tracking_rms"] for r, x in m2["robots"].items()} == {r: x["tracking_rms"]
                                                                      for r, x in m["robots"].items()}
    (out / "notes").mkdir()
    (out / "notes" / "metrics.json").write_text("{}")
    subprocess.run([sys.executable, "-m", "delaylab.realtime", "clear", "--out", str(out)], check=True, timeout=60)
    assert not list(out.glob("*.json")) and not list(out.glob("arm*/*.npz")) and not list(out.glob("arm*/*.json"))
    assert (out / "notes" / "metrics.json").exists()


@pytest.mark.usefixtures("realtime_kernels")
def test_fleet_processes_refuse_unknown_robots(tmp_path):
    import subprocess
    import sys

    for module, extra, needle in [("robot_node", [], "name it with --robot"),
                                  ("cloud_node", ["--robot", "arm9"], "--robot arm9: not a robot of this scenario")]:
        res = subprocess.run([sys.executable, "-m", module, str(FLEET4), "--out", str(tmp_path), *extra],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and needle in res.stderr, res.stderr


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_shim_and_cloud_give_up_on_a_robot_that_never_starts(tmp_path):
    """Two robots in the fleet, one started: the shim and the cloud serve it, give up on the other, exit 1."""
    import subprocess
    import sys

    from delaylab.runners.realtime import endpoints, free_port
    from delaylab.runtime.auth import write_key
    from delaylab.scenario.realtime import RealtimeSpec

    sets = ["duration_s=2", "metrics.transient_s=1", "realtime.startup_timeout_s=3",
            "fleet=[{id: arm0}, {id: ghost}]"]
    names = ["robot", "shim", "cloud"]
    flags = endpoints(RealtimeSpec(), {n: free_port() for n in names}, names)
    common = [str(FLEET4), "--out", str(tmp_path), "--quiet", "--no-recording", *(f"--set={s}" for s in sets),
              "--key-file", str(write_key(tmp_path / "run.key"))]
    modules = {"robot": ["robot_node", "--robot", "arm0"], "shim": ["delaylab.shim"], "cloud": ["cloud_node"]}
    procs = {n: subprocess.Popen([sys.executable, "-m", modules[n][0], *common, *flags[n], *modules[n][1:]],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for n in names}
    try:
        codes = {n: p.wait(timeout=60) for n, p in procs.items()}
    finally:
        for p in procs.values():
            p.kill()
    assert codes == {"robot": 0, "shim": 1, "cloud": 1}, {n: p.stderr.read()[-500:] for n, p in procs.items()}
    for role in ("shim", "cloud"):
        ghost = json.loads((tmp_path / "ghost" / f"{role}.json").read_text())
        served = json.loads((tmp_path / "arm0" / f"{role}.json").read_text())
        assert ghost["error"] == "no epoch" and ghost["completed"] is False, role
        assert served.get("error") is None and served["completed"] is True, role
    assert "no epoch from robot ghost" in procs["cloud"].stderr.read() + procs["shim"].stderr.read()
