"""Faults as scenario data (``faults:``): each kind in lockstep against an obvious reference, the recovery metric
by hand, the schema's refusals, and `delaylab up` executing a cloud restart and a partition."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cloud_node.node import CloudNode
from delaylab import scenario
from delaylab.cli import main
from delaylab.network.channel import Channel
from delaylab.results.metrics import fault_metrics, recovery_time
from delaylab.runners import lockstep
from tests.test_restarts import check_identity, obeyed_from

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
SHORT = ["duration_s=5", "metrics.transient_s=1", "metrics.max_safe_fraction=1", "lockstep.engine=python"]


def run(faults: str, *sets: str):
    sc = scenario.load(PAPER, [*SHORT, f"faults={faults}", *sets])
    return sc, lockstep.run(sc)


def sends(ts: dict, channel: str) -> tuple[np.ndarray, np.ndarray]:
    """(send time, delay) of every delivered copy of ``channel``, from its delivery log."""
    arrival, delay = ts[f"shim_t_{channel}"], ts[f"shim_delay_{channel}"]
    return arrival - delay, delay


def test_a_partition_delivers_nothing_sent_inside_it():
    sc, res = run("[{kind: partition, at_s: 2, until_s: 3}]")
    m, ts = res.metrics, res.timeseries
    dt = sc.physics.dt
    for channel in ("measurement", "command"):
        t_send, _ = sends(ts, channel)
        assert not ((t_send >= 2 - 1e-9) & (t_send < 3 - 1e-9)).any(), channel
    # Every copy sent inside is lost: 1000 joint states (one per step) and 1000 commands (one per tick).
    t = ts["t"]
    meas_sent = np.concatenate([[0.0], t + dt])
    assert m["channels"]["measurement"]["faults_lost"] == {"0": int(((meas_sent >= 2) & (meas_sent < 3)).sum())}
    assert m["channels"]["command"]["faults_lost"] == {"0": int(((t >= 2) & (t < 3)).sum())} == {"0": 1000}
    check_identity(m)
    (f,) = m["faults"]
    # The watchdog trips 0.1 s into the outage: safe for (at least) the rest of it.
    assert f["kind"] == "partition" and f["safe_s"] >= 0.9 - 1e-9 and f["recovered"], f
    assert m["engine"] == "python"


def test_a_delay_spike_adds_its_delay_to_every_copy_sent_inside_it():
    base = lockstep.run(scenario.load(PAPER, SHORT)).timeseries
    sc, res = run("[{kind: delay_spike, at_s: 2, until_s: 3, extra_s: 0.2, channels: [measurement]}]")
    ts = res.timeseries
    # The same seed draws the same delays: each copy's delay is the unfaulted run's, plus 0.2 s inside.
    ref = dict(zip(np.round(sends(base, "measurement")[0] / sc.physics.dt).astype(int).tolist(),
                   sends(base, "measurement")[1].tolist()))
    t_send, delay = sends(ts, "measurement")
    inside = (t_send >= 2 - 1e-9) & (t_send < 3 - 1e-9)
    assert inside.sum() > 900
    expected = np.array([ref[k] for k in np.round(t_send / sc.physics.dt).astype(int).tolist()]) + 0.2 * inside
    assert np.allclose(delay, expected, rtol=0, atol=1e-9)
    assert np.array_equal(sends(ts, "command")[1], sends(base, "command")[1])  # the other channel is untouched
    check_identity(res.metrics)


def test_a_restarted_cloud_is_obeyed_from_its_first_command_and_starts_from_a_fresh_measurement():
    # A 30 s watchdog never trips: the robot must take the new cloud's commands (seq 0 again) by their source.
    _, res = run("[{kind: cloud_restart, at_s: 2}]", "robot.watchdog.timeout_s=30")
    ts = res.timeseries
    t = ts["t"]
    k = int(np.searchsorted(t, 2.0 - 1e-9))
    # No command delay in paper.yaml: every step applies the command its cloud tick sent, the new cloud's from
    # its first (zero torque, until it has a measurement).
    assert np.array_equal(ts["tau"][k:], ts["tau_cmd"][k:])
    assert ts["tau_cmd"][k - 1].any() and not ts["tau_cmd"][k].any()
    # Its predictors wait for a measurement (nothing held, q_hat 0), then start from the first one it holds.
    held = np.isfinite(ts["y_t_sample"])
    first = k + int(np.argmax(held[k:]))
    assert first > k and not held[k:first].any()
    assert ts["y_t_sample"][first] > 2.0 - 0.5  # delivered after the restart, sent within the delay before
    assert not ts["q_hat_pid"][k:first].any()
    assert np.abs(ts["q_hat_pid"][first] - ts["y"][first]).max() < 1e-3
    assert res.metrics["robot"]["stale_commands"] == 0
    assert res.metrics["faults"][0]["kind"] == "cloud_restart" and res.metrics["faults"][0]["until_s"] == 2.0


def test_a_cloud_down_for_a_while_sends_nothing_and_the_robot_goes_safe():
    _, res = run("[{kind: cloud_restart, at_s: 2, down_s: 0.5}]")
    ts = res.timeseries
    down = (ts["t"] >= 2) & (ts["t"] < 2.5)
    assert np.isnan(ts["tau_cmd"][down]).all() and np.isnan(ts["q_hat_pid"][down]).all()
    f = res.metrics["faults"][0]
    assert f["until_s"] == 2.5 and f["safe_s"] >= 0.4 - 1e-9, f


def test_a_shim_restart_loses_every_copy_in_flight():
    base = lockstep.run(scenario.load(PAPER, SHORT)).timeseries
    sc, res = run("[{kind: shim_restart, at_s: 2}]")
    m, ts = res.metrics, res.timeseries
    dt = sc.physics.dt
    # The unfaulted run's copies sent before 2 s and arriving after it are the ones the dying shim held.
    t_send, delay = sends(base, "measurement")
    in_flight = (t_send < 2) & (t_send + delay > 2 + 1e-9)
    assert in_flight.sum() > 100  # uniform 0-0.5 s delays at 1 kHz: ~250 in flight
    assert m["channels"]["measurement"]["faults_lost"] == {"0": int(in_flight.sum())}
    assert m["channels"]["command"]["faults_lost"] == {"0": 0}  # no command delay: nothing is in flight
    kept = np.round(t_send[~in_flight] / dt).astype(int)
    assert np.array_equal(np.sort(np.round(sends(ts, "measurement")[0] / dt).astype(int)), np.sort(kept))
    check_identity(m)


def test_a_cloud_clock_offset_puts_the_ages_it_computes_off_by_exactly_the_offset(monkeypatch):
    seen = []
    tick = CloudNode.tick

    def recording_tick(self, now, inbox):
        out = tick(self, now, inbox)
        held = self.receiver.held
        seen.append(np.nan if held is None else now - held.t_sample)
        return out

    monkeypatch.setattr(CloudNode, "tick", recording_tick)
    _, res = run("[{kind: clock_offset, process: cloud, offset_s: 0.05, at_s: 2, until_s: 3}]")
    ts = res.timeseries
    true_age = ts["t"] - ts["y_t_sample"]  # one cloud tick per step (rate 1 kHz)
    off = np.where((ts["t"] >= 2) & (ts["t"] < 3), 0.05, 0.0)
    ok = np.isfinite(true_age)
    assert np.allclose(np.array(seen)[ok] - true_age[ok], off[ok], rtol=0, atol=1e-9)
    assert res.metrics["faults"][0]["process"] == "cloud"


def test_a_robot_clock_offset_puts_its_stamps_off(monkeypatch):
    stamps = []
    send = Channel.send

    def recording_send(self, msg, t_send):
        if hasattr(msg, "applied"):  # a joint state
            stamps.append((t_send, msg.t_sample))
        return send(self, msg, t_send)

    monkeypatch.setattr(Channel, "send", recording_send)
    run("[{kind: clock_offset, process: robot, offset_s: -0.02, at_s: 2, until_s: 3}]")
    t_true, t_stamp = np.array(stamps).T
    # The sample of step k is taken at t_k + dt, stamped by the clock as it read at t_k.
    dt = 0.001
    off = np.where((t_true - dt >= 2 - 1e-9) & (t_true - dt < 3 - 1e-9), -0.02, 0.0)
    assert np.allclose(t_stamp - t_true, off, rtol=0, atol=1e-9) and (off != 0).sum() == 1000


def test_predictors_restart_from_the_first_measurement_after_a_gap_longer_than_resync_gap_s():
    """A 4 s outage (the shim down, as a restart under `up` takes 3-4 s): the robot goes safe, and the paper's PID
    predictor, integrating across the gap (the default), diverges (measured at 7.07 s).  With
    cloud.resync_gap_s = 0.1 s (the watchdog's timeout) every predictor starts again from the first sample after
    the gap: q_hat = y, qd_hat = 0 at its sample time, advanced to the tick by the model under zero torque."""
    outage = ["duration_s=14", "metrics.transient_s=5", "faults=[{kind: shim_restart, at_s: 3.0, down_s: 4.0}]"]
    unsynced = lockstep.run(scenario.load(PAPER, [*SHORT, *outage])).metrics
    assert unsynced["verdict"] == "diverged" and 7.0 < unsynced["diverged_at_s"] < 7.2
    sc = scenario.load(PAPER, [*SHORT, *outage, "cloud.resync_gap_s=0.1"])
    res = lockstep.run(sc)
    m, ts = res.metrics, res.timeseries
    assert m["verdict"] == "ok" and m["robot"]["watchdog_safe_s"] > 3.5
    # The first tick holding a sample from after the gap: the in-loop predictor starts from it.
    t, y_t = ts["t"], ts["y_t_sample"]
    k = np.flatnonzero(y_t > 7.0)[0]
    held_before = y_t[k - 1]
    assert y_t[k] - held_before > 3.9
    dt = t[k] - y_t[k]
    q_hat, y = ts["q_hat_pid"][k], ts["y"][k]
    assert np.abs(q_hat - y).max() < 5.0 * dt  # from y, with qd = 0, over the sample's age (< 0.5 s)
    assert np.abs(ts["q_hat_pid"][k - 1] - ts["y"][k - 1]).max() > 0.1  # before it: seconds of unapplied torques
    assert m["prediction_rms"] < 0.2


def test_recovery_time_by_hand():
    t = np.arange(0, 10, 0.5)  # 20 rows, 0.5 s apart
    err = np.array([1, 1, 5, 5, 5, 1, 5, 1, 1, 1, 1, 5, 1, 1, 1, 1, 1, np.nan, 1, 1], float)
    # From 3 s (row 6): inside from row 7 (3.5 s) to row 10 (5 s): 1.5 s of rows; rows 12-16 (6-8 s): 2 s.
    assert recovery_time(t, err, 3.0, 2.0, 1.5) == 0.5
    assert recovery_time(t, err, 3.0, 2.0, 2.0) == 3.0
    assert recovery_time(t, err, 3.0, 2.0, 2.5) is None  # NaN at 8.5 s breaks the last run
    assert recovery_time(t, err, 3.0, 10.0, 1.0) == 0.0


def test_fault_metrics_by_hand():
    sc = scenario.load(PAPER, ["duration_s=10", "metrics.transient_s=1", "metrics.recovery.band_window_s=1",
                               "metrics.recovery.band_factor=2", "metrics.recovery.hold_s=0.5",
                               "faults=[{kind: partition, at_s: 4, until_s: 5}]"])
    t = np.arange(0, 10, 0.01)
    e = np.where(t < 4, 0.001, 0.0)  # 1 mrad before the fault: the band is 2 mrad
    e = np.where((t >= 4) & (t < 6.2), 0.05, e)  # out until 6.2 s
    e = np.where(t >= 6.2, 0.0015, e)
    q = np.zeros((len(t), 2))
    safe = ((t >= 4.1) & (t < 5.3)).astype(float)
    ts = {"t": t, "q": q, "qd": q, "q_hat_pid": q - e[:, None] * [1, -1], "qd_hat_pid": q, "watchdog_safe": safe}
    (f,) = fault_metrics(sc, ts, "pid", {"channels": {}})
    assert f["band"] == pytest.approx(0.002)
    assert f["recovery_s"] == pytest.approx(1.2) and f["recovered"]
    # Safe from 4.1 to 5.3 s, all of it before the recovery at 6.2 s: 120 steps of dt = 1 ms.
    assert f["safe_s"] == pytest.approx(120 * sc.physics.dt)


@pytest.mark.parametrize("fault, field", [
    ("{kind: outage, at_s: 1}", "faults.0"),
    ("{kind: partition, at_s: 3, until_s: 2}", "faults.0.until_s"),
    ("{kind: delay_spike, at_s: 1, until_s: 2, extra_s: .inf}", "faults.0.extra_s"),
    ("{kind: clock_offset, process: shim, offset_s: 0.1, at_s: 1}", "faults.0.process"),
    ("{kind: cloud_restart, at_s: .nan}", "faults.0.at_s"),
    ("{kind: shim_restart, at_s: 99}", "faults.0.at_s"),
])
def test_bad_faults_exit_2_naming_the_field(fault, field, capsys, tmp_path):
    assert main(["run", str(PAPER), "--no-recording", "--out", str(tmp_path), f"--set=faults=[{fault}]"]) == 2
    assert field in capsys.readouterr().err


def test_faults_run_on_the_python_engine(capsys, tmp_path):
    sc = scenario.load(PAPER, ["faults=[{kind: cloud_restart, at_s: 1}]"])
    assert lockstep.choose_engine(sc) == "python"
    assert main(["run", str(PAPER), "--no-recording", "--out", str(tmp_path), "--set=lockstep.engine=compiled",
                 "--set=faults=[{kind: cloud_restart, at_s: 1}]"]) == 2
    assert "lockstep.engine" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_up_partitions_the_shims_channels_and_kills_and_restarts_the_cloud(tmp_path):
    """The partition first, while the first cloud commands: the restarted cloud's start took 2.5-9.3 s on this
    2-core VM (imports and kernels, 1.8-3.6 s of CPU at normal priority beside the real-time robot and shim), so
    a partition after the restart could find no command to lose. 20 s: the new cloud has over 15 s to start and
    still commands for over a second."""
    out = tmp_path / "rt"
    faults = "[{kind: partition, at_s: 2, until_s: 2.5}, {kind: cloud_restart, at_s: 3.5}]"
    res = subprocess.run([sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(out), "--quiet",
                          "--no-recording", "--set=duration_s=20", "--set=metrics.transient_s=1",
                          "--set=metrics.max_safe_fraction=1", f"--set=faults={faults}"],
                         capture_output=True, text=True, timeout=180, check=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is False, res.stderr[-3000:]
    (kill,) = m["realtime"]["fault_kills"]
    assert kill["kind"] == "cloud_restart" and kill["how"] == "cloud was killed by SIGKILL"
    # `up` kills at normal priority, beside the real-time processes: up to 114 ms late measured on a loaded VM.
    assert 0 <= kill["killed_at_s"] - 3.5 < 0.3 and kill["restarted_at_s"] >= kill["killed_at_s"]
    assert m["realtime"]["restarts"] == {} and (out / "cloud-1.npz").exists()
    # Soon after the new cloud started, and from then on, its commands are the robot's ("soon": a loaded
    # machine stalls a fresh process's first ticks, 68 ms measured).
    robot, new = np.load(out / "robot.npz"), np.load(out / "cloud-1.npz")
    assert len(new["t"]) > 0, "the restarted cloud never ticked"
    after = obeyed_from(robot, new)
    assert after.sum() > 1000
    # The shim delivered nothing sent in the partition, and counted what it lost there.
    shim = np.load(out / "shim.npz")
    inside = (shim["t_from"] >= 2) & (shim["t_from"] < 2.5)
    assert not inside.any()
    # Exactly what was sent in it: the robot's 500 steps, and the commands of the cloud's ticks there (a cloud
    # at a priority below the real-time robot's and shim's on 2 cores ticked 246-486 times in those 0.5 s).
    lost = {c: m["channels"][c]["faults_lost"]["0"] for c in ("measurement", "command")}
    cloud = np.load(out / "cloud.npz")
    sent = {c: int(((t >= 2) & (t < 2.5)).sum()) for c, t in (("measurement", robot["t"]), ("command", cloud["t"]))}
    assert lost == sent and sent["measurement"] == 500 and sent["command"] > 100, (lost, sent)
    kinds = [f["kind"] for f in m["faults"]]
    assert kinds == ["partition", "cloud_restart"] and m["faults"][0]["safe_s"] > 0.3, m["faults"]


def test_a_shim_down_for_a_while_loses_what_it_held_and_what_was_sent_meanwhile_and_starts_a_new_queue():
    class Steps:
        """A delay of 0.3 s for every tenth message, else 0.01 s (so that FIFO holds the next ones behind it)."""

        def sample_many(self, t):
            return np.where(np.round(t * 100).astype(int) % 10 == 0, 0.3, 0.01)

    t = np.arange(300) * 0.01  # 0 to 2.99 s
    ch = Channel(Steps(), "fifo", faults=[("shim_restart", 1.0, 1.5, 0.0)])
    for x in t:
        ch.send(float(x), float(x))
    out = ch.deliver(100.0)
    # The slow obvious reference: FIFO arrivals message by message (a copy waits behind the one before it, lost or
    # not), and an empty queue in the new shim.
    kept, last, restarted = [], -np.inf, False
    for x in t:
        if 1.0 <= x < 1.5:
            continue  # sent while no shim ran
        if x >= 1.5 and not restarted:
            last, restarted = -np.inf, True
        last = arrival = max(x + (0.3 if round(x * 100) % 10 == 0 else 0.01), last)
        if x < 1.0 and arrival > 1.0:
            continue  # in the dying shim's queue
        kept.append(x)
    assert 0.81 not in kept and 0.79 in kept and 1.5 in kept
    assert out == kept
    lost = len(t) - len(kept)
    assert ch.faults_lost.tolist() == [lost] and ch.lost == lost and ch.stats()["faults_lost"] == {"0": lost}
    assert ch.sent == ch.delivered + ch.lost + ch.in_flight
