"""Real-time runs: robot, shim and cloud as processes over Zenoh on loopback, started by `delaylab up`."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from delaylab import scenario
from delaylab.runners import lockstep
from delaylab.runners.collect import hold, interpolate
from delaylab.runners.realtime import run_up
from delaylab.runtime.process import claim_stem
from delaylab.runtime.rows import RowLog, read_rows
from delaylab.scenario.cloud import DelayedOutputSpec
from delaylab.scenario.realtime import RealtimeSpec

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
TEN_SECONDS = ["duration_s=10", "metrics.transient_s=5"]


def cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text`` (read from /proc, no psutil)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def up_command(out: Path, sets: list[str], *extra: str) -> list[str]:
    return [sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(out), "--quiet",
            *(f"--set={s}" for s in sets), *extra]


def robot_time(out: Path) -> float:
    """Latest step time the running robot has written (its crash-safe rows), or -1."""
    try:
        t = read_rows(out / "robot.rows")["t"]
    except (OSError, ValueError, KeyError):
        return -1.0
    return float(t[-1]) if len(t) else -1.0


def wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def entities(rrd: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {str(chunk.entity_path) for chunk in RrdReader(rrd).stream().collect().stream().to_chunks()
            if not chunk.is_static}


def test_row_log_survives_a_torn_write(tmp_path):
    rows = RowLog(tmp_path / "x.rows", [("t", 0), ("q", 2)], flush_every=1)
    for i in range(3):
        rows.add(i * 0.1, np.array([i, -i]))
    rows.close()
    with open(tmp_path / "x.rows", "ab") as f:
        f.write(b"\x00" * 13)  # what a SIGKILL in the middle of a write leaves
    got = read_rows(tmp_path / "x.rows")
    np.testing.assert_array_equal(got["t"], [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(got["q"], [[0, 0], [1, -1], [2, -2]])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_IDLE and CPU affinity are Linux's")
def test_idle_poller_spins_in_sched_idle_and_stops_when_orphaned_or_told():
    cpu = min(os.sched_getaffinity(0))
    cmd = [sys.executable, "-m", "delaylab.runtime.idle_poll", "--cpu", str(cpu), "--parent"]
    orphan = subprocess.run([*cmd, "0"], capture_output=True, text=True, timeout=10)  # no process has pid 0
    assert orphan.returncode == 0 and f"CPU {cpu} (SCHED_IDLE)" in orphan.stdout
    told = subprocess.Popen([*cmd, str(os.getpid())], stdout=subprocess.PIPE, text=True)
    try:
        assert "SCHED_IDLE" in told.stdout.readline()
        assert told.poll() is None and os.sched_getscheduler(told.pid) == os.SCHED_IDLE
        assert os.sched_getaffinity(told.pid) == {cpu}
        told.send_signal(signal.SIGTERM)
        assert told.wait(timeout=5) == 0
    finally:
        if told.poll() is None:
            told.kill()
    bad = subprocess.run([*cmd[:4], "4096", "--parent", "0"], capture_output=True, text=True, timeout=10)
    assert bad.returncode == 2 and "--cpu 4096: not one of this process's CPUs" in bad.stderr


def test_claim_stem_numbers_restarts(tmp_path):
    assert [claim_stem(tmp_path, "cloud") for _ in range(3)] == ["cloud", "cloud-1", "cloud-2"]


def test_hold_and_interpolate_leave_gaps_empty():
    t_src = np.array([0.0, 1.0, 2.0, 5.0])
    v = np.array([[0.0], [10.0], [20.0], [50.0]])
    t = np.array([-0.5, 0.5, 2.0, 2.5, 4.0, 5.5, 7.0])
    held = hold(t_src, v, t, max_age=1.0)[:, 0]
    np.testing.assert_array_equal(held, [np.nan, 0, 20, 20, np.nan, 50, np.nan])
    lerp = interpolate(t_src, v, t, max_gap=1.0)[:, 0]
    np.testing.assert_array_equal(lerp, [np.nan, 5, 20, 20, np.nan, 50, np.nan])


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_up_tracks_like_lockstep_and_leaves_nothing_behind(tmp_path):
    """10 s of scenarios/paper.yaml through the three processes, against the lockstep run of the same scenario.

    Tolerances: tracking error RMS within 15 % (its maximum within 10 %): over 10 s it is the slow decay
    (Ku = 0.1) of the initial offset, which a millisecond of transport cannot change, but a cloud late at the
    start (its first ticks stalled) adds to it (measured within 1 % on a quick VM, 7.5 % on a slow one).
    Prediction error (~3e-5 rad, set by how old the held sample is) within 8x: real time adds ~0.2 ms of
    transport (the shim to the cloud, and the shim's lateness) to every measurement's age, the cloud ticks with
    jitter, and the seeded per-message delays land on other instants (measured 0.9-1.2x, quiet or beside a CPU
    hog, once 2.6x beside one, on a quick VM; 4.6x on a slow one, where mj_step itself took 1.5-2x longer).
    """
    out = tmp_path / "rt"
    res = subprocess.run(up_command(out, TEN_SECONDS), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    # With a delayed-output shadow beside the scenario's: the error of not predicting at all (48x the PID's).
    sc = scenario.load(PAPER, TEN_SECONDS)
    held = DelayedOutputSpec(kind="delayed_output", name="held")
    lock = lockstep.run(sc.model_copy(update={"shadows": [*sc.shadows, held]})).metrics
    assert m["verdict"] == "ok" and m["partial"] is False
    assert m["tracking_rms"] == pytest.approx(lock["tracking_rms"], rel=0.15)
    assert m["tracking_max"] == pytest.approx(lock["tracking_max"], rel=0.1)
    cloud = np.load(out / "cloud.npz")
    ticks = len(cloud["t"])
    # Where the machine kept real time (the robot's ticks within 5 ms at p99, the cloud's at 90 % of its
    # rate), the prediction error is within 8x lockstep's.  Where it could not (a VM whose host stalls it:
    # robot tick lateness p99 35 ms and the cloud at 6,700 ticks of 11,000, in one CI run), the held samples
    # are older and the error grows with them (9.1x there): the run is judged on predicting at all, at most a
    # third of the delayed output's error.
    kept_time = m["realtime"]["robot_tick_lateness_s"]["p99"] < 0.005 and ticks >= 9000
    bound = 8 * lock["prediction_rms"] if kept_time else lock["shadow"]["held"]["prediction_rms"] / 3
    assert m["prediction_rms"] <= bound, (m["prediction_rms"], lock["prediction_rms"], kept_time)
    assert m["shadow"]["high_gain_3"]["prediction_rms"] == pytest.approx(
        lock["shadow"]["high_gain_3"]["prediction_rms"], rel=0.2)
    # The held sample is older by the transport and the shim's lateness only (~0.2 ms a message on a quiet
    # machine); on average 5.7 and 6.6 ms older on a saturated 2-core VM, where the freshest samples (those drawn
    # the shortest delays) waited for the robot-to-shim hop (p99 32 ms there) and the cloud, at a priority below
    # the robot's and shim's, ticked at 400 Hz.
    assert 0 <= m["effective_delay"]["mean"] - lock["effective_delay"]["mean"] < 0.02
    # A process starved for over the 0.1 s timeout (a loaded 2-core machine can stall one) trips the watchdog:
    # measured 0 on a quiet machine, up to 0.38 s beside a CPU hog.
    assert m["robot"]["watchdog_safe_s"] < 0.6
    # The link drops rather than queues when congested (fresh beats complete): allow 1 % lost on the way.
    # A late cloud skips ticks instead of bunching them: it sends one command per tick it made (1 kHz over the run and
    # its 1 s grace on a quiet machine; 4,000-6,400 ticks on a saturated 2-core VM (its priority is below the
    # real-time robot's and shim's)).
    lost = m["realtime"]["lost_before_shim"]
    assert m["channels"]["measurement"]["sent"] >= 9900 and 0 <= lost["measurement"] <= 100
    # Each command is in the channel, lost on the way, or reached the shim after its books closed (`up` stops the
    # cloud first for that: measured 0 such in 6 runs).
    after_end = sum(p["drops"].get("after_end", 0) for p in m["realtime"]["processes"]["shim"])
    assert m["channels"]["command"]["sent"] + lost["command"] + after_end == ticks > 3000
    assert 0 <= lost["command"] <= 0.01 * ticks and after_end <= 1
    assert m["receiver"]["accepted"] > 100 and m["receiver"]["rejected"] == 0
    # The robot's and the cloud's loops both run in SCHED_FIFO where the machine allows it, or neither.
    rt = m["realtime"]
    assert (rt["robot_sched_fifo_priority"], rt["cloud_sched_fifo_priority"]) in [(50, 40), (0, 0)]

    # The shim counted each joint state's delay from the robot's stamp (t_send = t_sample), which is before it
    # reached the shim: the link in is inside the emulated delay (realtime.shim_delay_from: send).
    shim = np.load(out / "shim.npz")
    meas = shim["channel"] == 0
    t_from, t_in, t_sample = shim["t_from"][meas], shim["t_in"][meas], shim["t_sample"][meas]
    assert len(t_from) > 9000 and (t_from >= t_sample).all() and (t_from <= t_in).all()
    # (t_from is the arrival only where the robot's stamp was not before it: wall-clock slewing against the robot's
    # monotonic clock could do that to a few.)
    assert np.mean(t_from == t_sample) > 0.95 and np.median(t_in - t_from) > 0
    # At each tick the cloud holds the freshest sample the shim had delivered by then: its age is the one the
    # shim's deliveries give, plus the hop from the shim (measured 0.23 ms on average, beside a saturated VM too).
    order = np.argsort(shim["t_out"][meas])
    delivered, freshest = shim["t_out"][meas][order], np.maximum.accumulate(t_sample[order])
    judged = (cloud["t"] > 5) & (cloud["t"] <= 10) & np.isfinite(cloud["y_t_sample"])
    k = np.searchsorted(delivered, cloud["t"][judged], side="right") - 1
    assert (k >= 0).all()
    extra = freshest[k] - cloud["y_t_sample"][judged]  # how much older the held sample is than the freshest delivered
    assert (extra >= -1e-9).mean() > 0.99 and np.mean(extra) < 0.001, (np.mean(extra), np.percentile(extra, 99))
    ts = np.load(out / "timeseries.npz")
    assert len(ts["t"]) == 10000
    # The cloud's series start at its first tick, a few ms after the robot's clock on a quiet machine.  A
    # loaded one (CI) has left them empty past 5 ms: a start-up stall (README, "Startup stalls beside other
    # load") delays the first ticks, or spaces them over the 50 ms the merge bridges.  Allow the watchdog's
    # 0.3 s budget for it.  After it, a late cloud may still skip ticks (the design: it skips rather than
    # bunches them), and a stall longer than the merge bridges leaves rows empty (seen: 2 rows, in a clean
    # clone's CI run on a quiet 2-core VM); they stay under 1 % of the run.
    ticking = np.isfinite(ts["q_hat_pid"]).all(axis=1) & np.isfinite(ts["tau_cmd"]).all(axis=1)
    assert ticking[:300].any(), "no cloud tick in the first 0.3 s"
    gaps = np.flatnonzero(~ticking[300:])
    assert len(gaps) <= 0.01 * len(ticking), (
        f"the cloud's series have {len(gaps)} empty rows after 0.3 s, from row {300 + gaps[0]}")
    for role in ("robot", "shim", "cloud"):
        assert (out / f"{role}.npz").exists() and not (out / f"{role}.rows").exists()
    assert {"/joint/joint1/q", "/torque/joint1/applied"} <= entities(out / "robot.rrd")
    merged = entities(out / "recording.rrd")
    assert {"/joint/joint1/q", "/torque/joint2/applied"} <= merged  # from the robot
    assert {"/joint/joint1/q_hat/pid", "/torque/joint1/commanded", "/delay/effective"} <= merged  # from the cloud
    assert "/shim/measurement/delay" in merged
    assert processes_mentioning(str(out)) == []


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
@pytest.mark.parametrize("role, module", [("cloud", "cloud_node"), ("shim", "delaylab.network.shim")])
def test_killed_mid_run_robot_goes_safe_and_resumes(tmp_path, role, module):
    """SIGKILL the cloud (or the shim) at t = 3 s: `up` restarts it, the robot's watchdog covers the outage.

    The outage is seconds of a 24 s run in safe mode, more than the default metrics.max_safe_fraction (5 %):
    the bound is raised here, so the run is judged on what follows (tests/test_safety.py holds the default).
    24 s: a restarted cloud took up to 9.3 s to start on a saturated 2-core VM (3.6 s of CPU at normal priority,
    beside the real-time robot and shim), and the arm's drift takes seconds more to undo.
    The cloud resyncs after the gap (cloud.resync_gap_s): integrating across a shim's 3.2-3.9 s outage, the
    paper's predictor diverged in 2 of 9 runs here (docs/FINDINGS.md).
    """
    out = tmp_path / "rt"
    sets = ["duration_s=24", "metrics.transient_s=5", "metrics.max_safe_fraction=0.6", "cloud.resync_gap_s=0.1"]
    up = subprocess.Popen(up_command(out, sets, "--no-recording"),
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: robot_time(out) > 3.0, 40, "the robot to reach t = 3 s")
        [victim] = [p for p in processes_mentioning(str(out))
                    if f"-m {module} ".encode() in Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ")]
        os.kill(victim, signal.SIGKILL)
        _, err = up.communicate(timeout=60)
    finally:
        if up.poll() is None:
            up.kill()
    assert up.returncode == 0, err[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["realtime"]["restarts"] == {role: 1} and m["partial"] is False
    sc = scenario.load(PAPER)
    timeout, dt = sc.robot.watchdog.timeout_s, sc.physics.dt

    robot = np.load(out / "robot.npz")
    t = robot["t"]
    safe = robot["safe"] > 0
    edges = np.diff(safe.astype(int), prepend=0, append=0)
    runs = list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1))  # safe intervals [first, last]
    assert m["robot"]["watchdog_entries"] == len(runs)
    assert m["robot"]["watchdog_safe_s"] == pytest.approx(safe.sum() * dt)
    assert m["safety"]["safe_mode_s"] == m["robot"]["watchdog_safe_s"] > 0.2
    assert (robot["tau"][safe] == 0).all()  # watchdog.action zero
    start, end = max(runs, key=lambda r: r[1] - r[0])  # the outage
    # Any other entry is a process starved for over the timeout: a loaded 2-core machine can stall one ~0.1 s,
    # and a saturated one stalled the shim's receiving for 0.48 s once (the robot safe for 0.6 s).
    assert all(b - a < 1.0 / dt for a, b in runs if a != start)
    # Safe one timeout after the last command taken (commands change every tick) ...
    changes = np.nonzero((np.diff(robot["tau_cmd"][: start + 1], axis=0) != 0).any(axis=1))[0]
    last_command = t[changes[-1] + 1]
    assert t[start] == pytest.approx(last_command + timeout, abs=3 * dt)
    # ... which is when the killed process stopped (its file lacks at most its last 100 unflushed rows) ...
    killed, restarted = np.load(out / f"{role}.npz"), np.load(out / f"{role}-1.npz")
    if role == "cloud":
        killed_last, back = float(killed["t"][-1]), float(restarted["t"][0])
    else:
        killed_last, back = float(killed["t_out"][-1]), float(restarted["t_out"][restarted["channel"] == 1][0])
    assert 0 <= last_command - killed_last < 0.25
    # ... until the restarted process's first command reaches the robot (transport time, more when loaded).
    assert t[end] == pytest.approx(back, abs=0.1)
    assert 0.2 < (end - start + 1) * dt < 12.0  # the outage: a process start (2-9.3 s measured), a session, the epoch

    ts = np.load(out / "timeseries.npz")
    after = t > back + 2.0
    assert np.abs(ts["tau"][after]).max() > 0
    # The cloud's prediction is back inside the convergence band on fresh measurements by the run's last 2 s,
    # at least 6 s after the outage. How long that takes grows with the outage: 2 s after it, the error was
    # 1e-4-4e-4 rad after 2-3 s outages on an idle machine, and 0.011 rad, decaying, after a loaded one's
    # longer outage (the predictor (11)-(17) integrates the commanded torques the safe robot did not apply).
    late = t > t[-1] - 2.0
    assert back < t[-1] - 6.0
    prediction_error = np.abs(ts["q"] - ts["q_hat_pid"])
    assert np.nanmax(prediction_error[late]) < sc.metrics.convergence_band
    # ... and tracking recovers from the drift of the outage: the last second's error under the peak after the
    # restart (under 0.8x of it with the machine to itself in a 10 s run).
    err = np.abs(ts["q_desired"] - ts["q"]).max(axis=1)
    assert err[t > t[-1] - 1.0].max() < 0.9 * err[t > back].max()
    assert processes_mentioning(str(out)) == []


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_ctrl_c_stops_everything_and_keeps_a_partial_run(tmp_path):
    """Also with the idle pollers (realtime.idle_poll): one per CPU, in SCHED_IDLE, gone with the rest."""
    out = tmp_path / "rt"
    up = subprocess.Popen(up_command(out, ["duration_s=60", "realtime.idle_poll=true"]), stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    pollers = "delaylab.runtime.idle_poll --cpu"
    try:
        wait_for(lambda: robot_time(out) > 1.5, 40, "the robot to reach t = 1.5 s")
        assert len(processes_mentioning(str(out))) >= 4  # up, robot, shim, cloud
        polling = [pid for pid in processes_mentioning(pollers) if f"--parent {up.pid}" in cmdline(pid)]
        assert len(polling) == len(os.sched_getaffinity(0))
        assert all(os.sched_getscheduler(pid) == os.SCHED_IDLE for pid in polling)
        assert sorted(next(iter(os.sched_getaffinity(pid))) for pid in polling) == sorted(os.sched_getaffinity(0))
        started = time.monotonic()
        up.send_signal(signal.SIGINT)
        _, err = up.communicate(timeout=30)
        stop_s = time.monotonic() - started
    finally:
        if up.poll() is None:
            up.kill()
    assert up.returncode == 1, err[-3000:]
    assert stop_s < RealtimeSpec().stop_grace_s  # every process stopped on SIGTERM, none had to be killed
    assert processes_mentioning(str(out)) == []
    assert not any(f"--parent {up.pid}" in cmdline(pid) for pid in processes_mentioning(pollers))
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and m["realtime"]["interrupted"] is True
    assert m["realtime"]["idle_pollers"] == len(os.sched_getaffinity(0))
    for role in ("robot", "shim", "cloud"):
        status = json.loads((out / f"{role}.json").read_text())
        assert status["stopped_by"] == "SIGTERM"
        assert len(np.load(out / f"{role}.npz")["t" if role != "shim" else "t_out"]) > 0
    robot = np.load(out / "robot.npz")
    assert 1.5 < robot["t"][-1] < 30 and len(np.load(out / "timeseries.npz")["t"]) == len(robot["t"])
    assert {"/joint/joint1/q", "/joint/joint1/q_hat/pid"} <= entities(out / "recording.rrd")


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make certificates")
def test_tls_run_through_a_router(tmp_path):
    """`up` in router mode over mutually authenticated TLS, with a CA and certificates made here."""
    certs = tmp_path / "certs"
    subprocess.run([sys.executable, "-m", "delaylab", "certs", str(certs)], check=True, capture_output=True,
                   timeout=60)
    config = tmp_path / "mtls.json5"
    config.write_text(json.dumps({
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tls": {
            "root_ca_certificate": str(certs / "ca.pem"),
            "listen_private_key": str(certs / "router.key"),
            "listen_certificate": str(certs / "router.pem"),
            # `up` gives every process the one zenoh config: here they share the cloud's certificate.
            "connect_private_key": str(certs / "cloud.key"),
            "connect_certificate": str(certs / "cloud.pem"),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }}},
    }))
    # 0.3 s in safe mode allowed (10 % of the run), as asserted below: a loaded machine's start-up stall.
    sets = ["duration_s=3", "metrics.transient_s=1", "metrics.max_safe_fraction=0.1"]
    sc = scenario.load(PAPER, sets)
    rt = RealtimeSpec(transport="router", protocol="tls", zenoh_config=str(config))
    code, m = run_up(sc, rt, str(PAPER), sets, tmp_path / "rt", recording=False, quiet=True)
    assert code == 0 and m["partial"] is False
    assert m["realtime"]["transport"] == "router/tls"
    assert m["channels"]["measurement"]["delivered"] > 2500 and m["robot"]["watchdog_safe_s"] < 0.3
    assert "tls/localhost" in " ".join(json.loads((tmp_path / "rt" / "robot.json").read_text())["connect"])
