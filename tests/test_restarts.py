"""Processes of a `delaylab up` run killed: who takes over, what is counted, what is said.

* a restarted cloud is obeyed from its first command, even with a watchdog too slow to notice the outage,
  and its predictors start from fresh measurements;
* the channels' counters and the messages lost before the shim add up over every incarnation of a process:
  per channel, sent + duplicated = delivered + lost + in flight;
* a robot that dies is named in `failure` and in the log; the children of a killed `up` stop, and its guard
  writes the partial run's metrics.json.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_realtime import robot_time, wait_for

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"


def up(out: Path, sets: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(out), "--quiet",
                             "--no-recording", *(f"--set={s}" for s in sets)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def status(out: Path, stem: str) -> dict:
    try:
        return json.loads((out / f"{stem}.json").read_text())
    except (OSError, ValueError):
        return {}




def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return (Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z") if Path(f"/proc/{pid}").exists() else False


def kill_at(out: Path, role: str, t: float, sets: list[str]) -> tuple[dict, str, float]:
    """Run `up`, SIGKILL ``role`` once the robot's clock passes ``t``; (metrics, up's stderr, run time killed)."""
    run = up(out, sets)
    try:
        wait_for(lambda: robot_time(out) > t, 60, f"the robot to reach t = {t} s")
        os.kill(status(out, role)["pid"], signal.SIGKILL)
        killed_at = time.time() - status(out, "robot")["epoch_unix_s"]
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    return json.loads((out / "metrics.json").read_text()), err, killed_at


def check_identity(m: dict) -> None:
    """Per channel, every copy is delivered, lost or still in flight."""
    for name, c in m["channels"].items():
        assert c["sent"] + c["duplicated"] == c["delivered"] + c["lost"] + c["in_flight"], (name, c)


def obeyed_from(robot, new) -> np.ndarray:
    """The robot's steps from the first at which it applied a command of the restarted cloud ``new`` (its rows),
    which must be within 0.3 s of that cloud's first tick; and every command there must be one ``new`` sent."""
    sent = {tuple(tau) for tau in new["tau_cmd"]}
    t0 = float(new["t"][0])
    first = next(i for i, (t, tau) in enumerate(zip(robot["t"], robot["tau_cmd"])) if t > t0 and tuple(tau) in sent)
    assert robot["t"][first] - t0 < 0.3, (t0, robot["t"][first])
    after = robot["t"] >= robot["t"][first]
    assert all(tuple(tau) in sent for tau in robot["tau_cmd"][after])
    return after


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_restarted_cloud_is_obeyed_at_once_and_predicts_from_fresh_measurements(tmp_path):
    """A 30 s watchdog never notices the outage: the robot must still take the new cloud's commands, numbered
    from 0 again, from its first one (they come from a later incarnation)."""
    out = tmp_path / "rt"
    # The scenario's guess for t = 0 is far from the arm, so a cloud that started from it would show.
    m, err, _ = kill_at(out, "cloud", 2.0, ["duration_s=20", "metrics.transient_s=2", "robot.watchdog.timeout_s=30",
                                            "metrics.max_safe_fraction=0.5", "predictor.q_hat0=[0.5, -0.5]"])
    assert m["realtime"]["restarts"] == {"cloud": 1} and m["partial"] is False, err[-3000:]
    assert m["robot"]["watchdog_entries"] == 0
    robot = np.load(out / "robot.npz")
    new = np.load(out / "cloud-1.npz")
    # Its commands reached the robot from the first: the robot took nearly every one it was given (numbered from
    # 0 again, they would all be stale to a robot ordering by seq alone, until a watchdog that never trips here).
    assert m["robot"]["stale_commands"] < 50, m["robot"]
    # Soon after it started, and from then on, every step's command is one of the new cloud's (a torque none
    # other computed).  "Soon": a loaded machine stalls a fresh process's first ticks (68 ms measured).
    after = obeyed_from(robot, new)
    assert after.sum() > 5000
    # Predictors from a fresh measurement, not the scenario's q_hat0.
    q_at = robot["q"][np.searchsorted(robot["t"], new["t"][:50])]
    # The arm is away from the guess at each of those ticks (in one joint at least: the trajectory crosses 0.5
    # in joint 0), so a cloud that started from the guess would fail the next check.
    assert np.abs(q_at - [0.5, -0.5]).max(axis=1).min() > 0.1
    # Within 0.05 rad of the arm over its first 50 ticks, against the guess's 0.5 rad (measured 0.002-0.010 rad:
    # the prediction error of the first ticks, which a loaded machine's stall of a fresh process raises).
    assert np.abs(new["q_hat_pid"][:50] - q_at).max() < 0.05
    check_identity(m)
    assert m["realtime"]["lost_before_shim"]["command"] >= 0
    deaths = m["realtime"]["deaths"]
    assert [d["process"] for d in deaths] == ["cloud"] and deaths[0]["how"] == "was killed by SIGKILL"
    assert "cloud was killed by SIGKILL mid-run: restarting it" in err


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
@pytest.mark.parametrize("role", ["shim", "cloud"])
def test_counters_add_up_over_every_incarnation(tmp_path, role):
    out = tmp_path / "rt"
    m, err, killed_at = kill_at(out, role, 2.0, ["duration_s=16", "metrics.transient_s=2",
                                                 "metrics.max_safe_fraction=0.8"])
    assert m["realtime"]["restarts"] == {role: 1} and m["partial"] is False, err[-3000:]
    check_identity(m)
    lost = m["realtime"]["lost_before_shim"]
    robot_published = status(out, "robot")["counters"]["published"]
    cloud_ticks = sum(len(np.load(path)["t"]) for path in out.glob("cloud*.npz"))
    # The robot's joint states: every one published went into a channel or was lost before a shim took it;
    # a killed shim may die holding the few it had taken in and not yet put into its channel (seen: 1).
    held_by_the_dead = robot_published - (m["channels"]["measurement"]["sent"] + lost["measurement"])
    assert 0 <= held_by_the_dead <= (5 if role == "shim" else 0), held_by_the_dead
    # The cloud's commands: likewise, and a killed cloud published at least its rows on disk; the last few may
    # reach the shim after it closed its books (it stops with the cloud, at the end of the run).
    assert m["channels"]["command"]["sent"] + lost["command"] >= cloud_ticks - 5
    assert lost["measurement"] >= 0 and lost["command"] >= 0
    if role == "shim":
        # What is lost before the shim is what was published while none ran (1 kHz each way, from the kill to
        # the new shim's first arrival), not everything the dead one had handled.
        assert "channels" not in status(out, "shim")  # killed: its counters come from its last checkpoint
        dead, new = np.load(out / "shim.npz"), np.load(out / "shim-1.npz")
        for c, name in enumerate(("measurement", "command")):
            outage = float(new["t_in"][new["channel"] == c].min()) - killed_at
            assert abs(lost[name] - 1000 * outage) < 250, (name, lost, outage)
            # A slow obvious reference for the dead shim's deliveries: its rows on disk.  Both lag its death: the
            # checkpoint by up to 0.1 s, the rows by what its books thread had not written: more when loaded or
            # slow (measured: 929 rows of the 2 s it lived, and 377 behind its checkpoint, on a slow VM).
            checkpoint = json.loads((out / "shim.counts.json").read_text())
            published = checkpoint["published"]["joint_state" if c == 0 else "torque"]
            rows = int(np.sum(dead["channel"] == c))
            assert rows > 500 and abs(published - rows) <= max(500, 0.3 * rows), (name, published, rows)
    else:
        assert lost["command"] < 250, lost  # a dead cloud's last checkpoint is at most 0.1 s old


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_dead_robot_is_named(tmp_path):
    out = tmp_path / "rt"
    run = up(out, ["duration_s=10", "metrics.transient_s=1"])
    try:
        wait_for(lambda: robot_time(out) > 2.0, 60, "the robot to reach t = 2 s")
        os.kill(status(out, "robot")["pid"], signal.SIGKILL)
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and m["realtime"]["failure"].startswith("robot was killed by SIGKILL")
    assert "robot was killed by SIGKILL" in err


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_children_of_a_killed_up_stop_and_its_guard_collects(tmp_path):
    out = tmp_path / "rt"
    run = up(out, ["duration_s=60", "metrics.transient_s=1"])
    try:
        wait_for(lambda: robot_time(out) > 1.5, 60, "the robot to reach t = 1.5 s")
        pids = {role: status(out, role)["pid"] for role in ("robot", "shim", "cloud")}
        argv = Path(f"/proc/{pids['robot']}/cmdline").read_bytes().split(b"\0")
        key_file = Path(argv[argv.index(b"--key-file") + 1].decode())
        assert key_file.exists() and (key_file.parent.stat().st_mode & 0o077) == 0  # the run's, private
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        wait_for(lambda: not any(alive(p) for p in pids.values()), 10, "the children to stop")
        wait_for(lambda: (out / "metrics.json").exists(), 60, "the guard's metrics.json")
    finally:
        if run.poll() is None:
            run.kill()
    for role in ("robot", "shim", "cloud"):
        assert status(out, role)["stopped_by"] == "SIGTERM", role  # their parent-death signal: a clean stop
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and "died before the run ended" in m["realtime"]["failure"]
    assert 1.5 < m["sim_time_s"] < 30
    assert not key_file.parent.exists()  # the guard removed the run's key


@pytest.mark.usefixtures("realtime_kernels")
def test_a_shim_or_cloud_that_ends_with_the_run_is_not_restarted(tmp_path):
    """`up` restarts a shim or cloud that exits mid-run; one that exits 0 once every robot's run has reached its
    end by its own epoch has ended its run, even while a robot process is still writing its files."""
    from delaylab import scenario
    from delaylab.runners.realtime import _runs_over, run_durations

    fleet = run_durations(scenario.load(REPO / "scenarios" / "fleet4.yaml", ["duration_s=10", "metrics.transient_s=5"]))
    assert not _runs_over(tmp_path, fleet)  # no robot has written its status yet
    now = time.time()
    for i, rid in enumerate(("arm0", "arm1", "arm2", "arm3")):
        (tmp_path / rid).mkdir()
        (tmp_path / rid / "robot.json").write_text(json.dumps({"epoch_unix_s": now - 10.5 + 0.1 * i}))
    assert _runs_over(tmp_path, fleet)
    (tmp_path / "arm2" / "robot.json").write_text(json.dumps({"epoch_unix_s": now - 9.5}))  # 0.5 s to go
    assert not _runs_over(tmp_path, fleet)
    (tmp_path / "arm2" / "robot.json").write_text(json.dumps({"epoch_unix_s": None}))  # not started
    assert not _runs_over(tmp_path, fleet)
    one = run_durations(scenario.load(PAPER, ["duration_s=10", "metrics.transient_s=5"]))
    (tmp_path / "robot.json").write_text(json.dumps({"epoch_unix_s": now - 11.0}))
    assert _runs_over(tmp_path, one)
