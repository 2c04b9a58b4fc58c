"""The live recording of `delaylab up` (what the compose demo streams) holds the entities of lockstep's.

One short `up` run and one lockstep run of the same scenario, read back: the same entity paths, every view of the
blueprint with data in each, each process logging what it alone knows, and values that agree with the run's
merged time series.  Then the live logger's parts (callables, arm poses, the spread flush) and the cloud's
prediction trail, without a run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delaylab import scenario
from delaylab.cli import main
from delaylab.edges import telemetry as tl
from delaylab.scenario import build

rr = pytest.importorskip("rerun")
import rerun.blueprint as rrb  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
SHORT = ["duration_s=4", "metrics.transient_s=2"]
# Logged by the live robot only: lockstep's recording leaves the watchdog state out.
REALTIME_ONLY = {"/watchdog_safe"}
# collect interpolates the cloud's rows onto the robot's steps across gaps up to this long (at 1 kHz) [s].
MERGE_GAP_S = 0.05


def store(rrd: Path):
    return RrdReader(rrd).stream().collect()


def entities(rrd: Path, *, temporal_only: bool = False) -> set[str]:
    return {str(c.entity_path) for c in store(rrd).stream().to_chunks() if not (temporal_only and c.is_static)}


def column(rrd_store, entity: str, component: str) -> tuple[np.ndarray, list]:
    """Times [s] and rows of one component of an entity's temporal data, in time order."""
    t, rows = [], []
    for chunk in rrd_store.stream().filter(content=entity).to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        t.append(np.asarray(batch.column(tl.TIMELINE).cast("int64").to_numpy()) * 1e-9)
        rows.extend(batch.column(component).to_pylist())
    t = np.concatenate(t)
    order = np.argsort(t, kind="stable")
    return t[order], [rows[i] for i in order]


def scalars(rrd_store, entity: str) -> tuple[np.ndarray, np.ndarray]:
    t, rows = column(rrd_store, entity, "Scalars:scalars")
    return t, np.array([r[0] for r in rows])


def views(blueprint) -> list:
    def walk(container):
        for item in container.contents:
            if isinstance(item, rrb.View):
                yield item
            else:
                yield from walk(item)

    return list(walk(blueprint.root_container))


def view_entities(view, present: set[str]) -> set[str]:
    """The entities of ``present`` that a view's contents (``$origin``, ``/**``) take in."""
    origin = "/" + str(view.origin).strip("/")
    patterns = [view.contents] if isinstance(view.contents, str) else list(view.contents)
    found = set()
    for pattern in patterns:
        path = "/" + pattern.replace("$origin", origin).strip("/")
        if path.endswith("/**"):
            base = path[:-3]
            found |= {e for e in present if e == base or e.startswith(base + "/")}
        elif path in present:
            found.add(path)
    return found


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(lockstep folder, up folder) of the same 4 s of scenarios/paper.yaml."""
    root = tmp_path_factory.mktemp("live")
    lock, up = root / "lockstep", root / "up"
    assert main(["run", str(PAPER), "--out", str(lock), "--quiet", *(f"--set={s}" for s in SHORT)]) == 0
    cmd = [sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(up), "--quiet", *(f"--set={s}" for s in SHORT)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO)
    # A complete run, whatever its verdict: beside other load a late cloud can leave the robot in safe mode
    # long enough for "unsafe" (exit 1), and the recording is what is tested here.
    assert res.returncode in (0, 1) and (up / "metrics.json").exists(), res.stderr[-3000:]
    assert json.loads((up / "metrics.json").read_text())["partial"] is False
    return lock, up


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_up_records_the_entities_of_lockstep(runs):
    lock, up = runs
    locked, merged = entities(lock / "recording.rrd"), entities(up / "recording.rrd")
    assert REALTIME_ONLY <= merged, "a listed real-time-only entity is no longer recorded: drop it from the list"
    assert not REALTIME_ONLY & locked, "lockstep records it too now: drop it from REALTIME_ONLY"
    assert merged - REALTIME_ONLY == locked, (
        f"only in up: {sorted(merged - REALTIME_ONLY - locked)}; only in lockstep: {sorted(locked - merged)}")
    assert len(locked) > 40 and {"/arm/true/joints", "/arm/ee_desired_path", "/shim/command_counts/lost"} <= locked


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_the_live_parts_hold_them_all_each_from_the_process_that_knows_it(runs):
    """The per-process files are what each process streams live; together they are the merged recording."""
    _, up = runs
    parts = {role: entities(up / f"{role}.rrd", temporal_only=True) for role in ("robot", "shim", "cloud")}
    assert set().union(*parts.values()) == entities(up / "recording.rrd", temporal_only=True)
    assert {"/arm/true", "/arm/true/joints", "/error/joint1/tracking", "/error/joint2/tracking"} <= parts["robot"]
    assert {"/arm/predicted", "/arm/delayed", "/error/joint1/prediction/pid",
            "/error/joint2/prediction/high_gain_3"} <= parts["cloud"]
    counts = {f"/shim/{ch}_counts/{c}" for ch in ("measurement", "command") for c in ("lost", "duplicated", "reordered")}
    assert counts <= parts["shim"]
    assert "/arm/ee_desired_path" in entities(up / "robot.rrd")  # static: drawn once, before the run


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_no_view_of_the_blueprint_is_empty_live_or_merged(runs):
    lock, up = runs
    sc = scenario.load(PAPER, SHORT)
    plant = build.make_plant(sc)
    blueprint = tl.build_blueprint(plant.dof, [sc.predictor.name] + [s.name for s in sc.shadows], plant.joint_names)
    live = set().union(*(entities(up / f"{role}.rrd", temporal_only=True) for role in ("robot", "shim", "cloud")))
    for name, present in (("lockstep", entities(lock / "recording.rrd", temporal_only=True)), ("live", live),
                          ("merged", entities(up / "recording.rrd", temporal_only=True))):
        found = {view.name: view_entities(view, present) for view in views(blueprint)}
        assert len(found) == 2 + 4 * plant.dof  # the arm and the delay, and four rows of one view per joint
        assert all(found.values()), f"{name}: empty views {[v for v, e in found.items() if not e]}"
        assert {"/arm/true", "/arm/predicted", "/arm/delayed"} <= found["arm"]


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_live_values_agree_with_the_run_they_come_from(runs):
    """Errors equal the merged time series' at the same instants; the arms are the plant's kinematics of q, q_hat."""
    _, up = runs
    s = store(up / "recording.rrd")
    ts = np.load(up / "timeseries.npz")
    dt = scenario.load(PAPER, SHORT).physics.dt
    ticks = np.load(up / "cloud.npz")["t"]
    for j, joint in enumerate(("joint1", "joint2")):
        for entity, expected in ((f"/error/{joint}/tracking", ts["q_desired"][:, j] - ts["q"][:, j]),
                                 (f"/error/{joint}/prediction/pid", ts["q"][:, j] - ts["q_hat_pid"][:, j]),
                                 (f"/error/{joint}/prediction/high_gain_3",
                                  ts["q"][:, j] - ts["q_hat_high_gain_3"][:, j])):
            t, v = scalars(s, entity)
            at = expected[np.rint(t / dt).astype(int)]
            compared = np.isfinite(at)
            if "prediction" in entity:
                # Across a stall of the cloud (ticks over 50 ms apart) the live error interpolates where collect's
                # merge holds the last tick or leaves a gap: compare elsewhere.
                after = np.clip(np.searchsorted(ticks, t), 1, len(ticks) - 1)
                compared &= ticks[after] - ticks[after - 1] <= MERGE_GAP_S
            assert compared.sum() > 50, entity  # of ~200 (50 Hz over 4 s)
            np.testing.assert_allclose(v[compared], at[compared], rtol=1e-12, atol=1e-12, err_msg=entity)

    plant = build.make_plant(scenario.load(PAPER, SHORT))
    t, strips = column(s, "/arm/true", "LineStrips3D:strips")
    np.testing.assert_allclose(np.array(strips)[:, 0], plant.chain_points(ts["q"][np.rint(t / dt).astype(int)]),
                               atol=1e-6)
    cloud = np.load(up / "cloud.npz")
    tick_ns = np.rint(cloud["t"] * 1e9).astype(np.int64)
    for entity, q_rows in (("/arm/predicted", cloud["q_hat_pid"]), ("/arm/delayed", cloud["y"])):
        t, strips = column(s, entity, "LineStrips3D:strips")
        rows = np.searchsorted(tick_ns, np.rint(t * 1e9).astype(np.int64))
        assert len(t) > 50 and np.array_equal(tick_ns[rows], np.rint(t * 1e9).astype(np.int64)), entity
        np.testing.assert_allclose(np.array(strips)[:, 0], plant.chain_points(q_rows[rows]), atol=1e-6)

    channels = json.loads((up / "metrics.json").read_text())["channels"]
    assert channels["measurement"]["reordered"] > 0  # paper.yaml's independent delays reorder
    for ch in ("measurement", "command"):
        for counter in ("lost", "duplicated", "reordered"):
            t, v = scalars(s, f"/shim/{ch}_counts/{counter}")
            # Read every 50 ms (~90 samples), so the last may miss the last few before the shim stopped; the
            # books thread, at FIFO 1, has been starved for seconds by other real-time runs on the machine.
            total = channels[ch][counter]
            assert len(t) >= 3 and np.all(np.diff(v) >= 0) and 0.95 * total <= v[-1] <= total, (ch, counter)


# -- the live logger and the prediction trail, without a run


class _Spy:
    """What a LiveLogger hands to rerun; each send advances a fake clock by ``send_s``."""

    def __init__(self, clock: list[float], send_s: float = 0.0):
        self.clock, self.send_s = clock, send_s
        self.sent: list[str] = []
        self.logged: list[str] = []

    def log(self, path, *args, **kwargs):
        self.logged.append(path)

    def send_columns(self, path, indexes, columns):
        self.sent.append(path)
        self.clock[0] += self.send_s

    def flush(self, **kwargs):
        pass


def test_callables_are_called_only_when_due_and_never_without_recording():
    calls = []

    def tracking(t):
        calls.append(t)
        return np.array([t, -t])

    logger = tl.LiveLogger(_Spy([0.0]), rate_hz=50.0, flush_interval=1e9)
    for k in range(100):
        t = k * 1e-3
        logger.log_tick(t, e_track=lambda t=t: tracking(t))
    assert calls == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08])
    assert logger.due(0.1, "e_track") and not logger.due(0.099, "e_track") and logger.due(0.0, "q")
    null = tl.live_logger(None)
    null.log_tick(0.0, e_track=lambda: calls.append("null"))
    null.log_arm(0.0, true=lambda: calls.append("null"))
    assert "null" not in calls and not null.due(0.0, "e_track")


def test_arm_poses_are_decimated_and_sent_as_strips_with_the_true_arms_joints(tmp_path):
    path = tmp_path / "arm.rrd"
    rec = tl.open_recording("delaylab-test", "arm-1", save=path)
    logger = tl.LiveLogger(rec, rate_hz=50.0, predictor_names=["pid"], in_loop="pid")
    logger.declare_arm("true", "predicted", ee_desired=lambda: np.array([[0.0, 0.0, 0.1], [0.1, 0.0, 0.1]]))
    for k in range(200):
        t = k * 1e-3
        chain = np.array([[0.0, 0.0, 0.0], [t, 0.0, 0.0], [t, t, 0.0]])
        logger.log_arm(t, true=chain[None], predicted=lambda c=chain: c + 1.0)  # (1, k, 3) or (k, 3)
    logger.close()
    tl.close_recording(rec)
    s = store(path)
    t, strips = column(s, "/arm/true", "LineStrips3D:strips")
    np.testing.assert_allclose(t, np.arange(0, 200, 20) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(np.array(strips)[:, 0, 2], np.stack([t, t, 0 * t], axis=1), atol=1e-6)
    t_joints, points = column(s, "/arm/true/joints", "Points3D:positions")
    assert np.array_equal(t_joints, t) and all(len(p) == 3 for p in points)
    t, strips = column(s, "/arm/predicted", "LineStrips3D:strips")
    assert len(t) == 10 and np.array(strips)[0, 0, 0] == pytest.approx([1.0, 1.0, 1.0])
    assert "/arm/predicted/joints" not in entities(path) and "/arm/ee_desired_path" in entities(path)


def test_a_scheduled_flush_is_spread_over_calls_within_the_budget(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(tl.live.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(tl.live.time, "perf_counter", lambda: clock[0])
    spy = _Spy(clock, send_s=2e-4)
    logger = tl.LiveLogger(spy, rate_hz=50.0, flush_interval=0.2, flush_budget_s=2.5e-4)
    logger.declare(q=np.zeros(3), qd=np.zeros(3))
    logger.log_tick(0.0, q=np.zeros(3), qd=np.zeros(3))
    assert spy.sent == []
    clock[0] += 0.25
    logger.log_tick(0.02, q=np.zeros(3), qd=np.zeros(3))
    assert len(spy.sent) == 2, "a send of 0.2 ms leaves budget for one more, then the call returns"
    logger.log_tick(0.021, q=np.zeros(3))  # nothing due: the flush under way goes on all the same
    assert len(spy.sent) == 4
    logger.flush()
    assert sorted(spy.sent) == sorted(f"joint/{j}/{k}" for j in range(3) for k in ("q", "qd")), "each entity once"


def test_prediction_trail_interpolates_across_its_ring():
    from cloud_node.process import PredictionTrail

    class Predictor:
        q_hat = np.zeros(2)

    predictors = [Predictor(), Predictor()]
    trail = PredictionTrail(predictors, rate_hz=100.0, span_s=0.5)  # 52 slots: wraps over the 200 ticks below
    times = np.cumsum(np.full(200, 0.01) + 0.002 * np.sin(np.arange(200)))  # jittered ticks
    for now in times:
        predictors[0].q_hat = np.array([np.sin(now), 2.0 * now])
        predictors[1].q_hat = np.array([now**2, -now])
        trail.add(now)
    kept = times[-52:]
    assert not trail.covers(kept[0] - 1e-6) and trail.covers(kept[0]) and trail.covers(kept[-1])
    assert not trail.covers(kept[-1] + 1e-6)
    q = np.array([0.3, -0.2])
    for t in np.linspace(kept[0], kept[-1], 37):
        expected = [[np.interp(t, kept, np.sin(kept)), np.interp(t, kept, 2.0 * kept)],
                    [np.interp(t, kept, kept**2), np.interp(t, kept, -kept)]]
        np.testing.assert_allclose(trail.errors(t, q), q - np.array(expected), atol=1e-12)
