"""The lockstep runner: robot node and cloud node in one process, in simulated time.

Per physics step k, at time t_k = k dt:

1. if the cloud is due, it receives every measurement whose arrival time is <= t_k, ticks, and sends its
   torque command into the command channel;
2. the robot receives every command whose arrival time is <= t_k, applies the newest over [t_k, t_k+1),
   steps the physics, and sends q(t_k+1).

With zero delay on both channels the command applied over [t_k, t_k+1) is thus computed from q(t_k): the
ideal sampled-data loop.  Delays are resolved on the physics grid (a delay is effectively rounded up to a
whole step).  Everything is deterministic: the same scenario and seed give bit-identical results.

Two engines run this loop (``lockstep.engine``): ``python``, the nodes ticked by a Python loop through live
channels, which is what the real-time processes run; and ``compiled``, the rollout (delaylab.runners.rollout),
which calls the same kernels from one compiled loop.  They agree bit for bit.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

import numpy as np

from delaylab.core import kernels
from delaylab.results.metrics import compute_metrics
from delaylab.runners import rollout
from delaylab.runners.faults import FaultLoop
from delaylab.runners import plugin_errors
from delaylab.runners.python_loop import CHANNELS, IMPAIRMENTS, PythonLoop
from delaylab.scenario import Scenario, ScenarioError, build

# The divergence check runs after every CHECK_EVERY + 1 steps, on the rows recorded since the last one.
CHECK_EVERY = 50


@dataclass
class RunResult:
    metrics: dict
    timeseries: dict
    plant: object
    cloud: object


def steps_per_cloud_tick(sc: Scenario) -> int:
    ratio = 1.0 / (sc.cloud.rate_hz * sc.physics.dt)
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-6:
        raise ScenarioError(
            f"cloud.rate_hz: the cloud period must be a whole number of physics steps "
            f"(1/rate_hz = {1 / sc.cloud.rate_hz:g} s, physics.dt = {sc.physics.dt:g} s)"
        )
    return k


def choose_engine(sc: Scenario, cloud=None) -> str:
    """``lockstep.engine`` resolved: ``auto`` is compiled where the rollout can run this cloud, else python."""
    engine = sc.lockstep.engine
    if engine == "python":
        return engine
    why = rollout.unsupported(cloud, sc.faults)
    if why is None:
        return "compiled"
    if engine == "compiled":
        raise ScenarioError(f"lockstep.engine: compiled cannot run this scenario: {why}; use auto or python")
    return "python"


def run(sc: Scenario) -> RunResult:
    plant = build.make_plant(sc)
    n = plant.dof
    robot = build.make_robot(sc, plant)
    cloud = build.make_cloud(sc, n)
    channels = build.make_fault_channels(sc)
    q0 = build.joint_vector(sc.robot.q0, n, "robot.q0")
    qd0 = build.joint_vector(sc.robot.qd0, n, "robot.qd0")
    every = steps_per_cloud_tick(sc)
    dt = sc.physics.dt
    steps = int(round(sc.duration_s / dt))
    limit = sc.metrics.divergence_limit
    engine = choose_engine(sc, cloud)

    t = np.arange(steps) * dt
    Q, QD, QDES, TAU_CMD, TAU, Y = (np.full((steps, n), np.nan) for _ in range(6))
    Y_T = np.full(steps, np.nan)
    predictors = cloud.predictors
    # One (steps, 2n) block per predictor, filled from its [q_hat; qd_hat] state vector in one write.
    XH3 = np.full((len(predictors), steps, 2 * n), np.nan)
    XH = {p.name: XH3[i] for i, p in enumerate(predictors)}
    QH = {name: x[:, :n] for name, x in XH.items()}
    QDH = {name: x[:, n:] for name, x in XH.items()}

    initial = build.initial_predictions(sc, n) if sc.cloud.initialise == "scenario" else None
    # The run's wall time is the simulation's: without the kernels' one-time compile, wherever it happens, nor
    # the compiled loop's load from numba's cache.
    compiling0 = kernels.compile_seconds()
    wall0 = time.perf_counter()
    start = robot.start(0.0, q0, qd0)
    try:
        cloud.start(0.0, initial)
    except Exception as exc:
        raised = plugin_errors.blame(exc, cloud, 0.0)
        if raised is None:
            raise
        raise plugin_errors.PluginFailed(raised) from exc
    plugin_raised = None
    held = np.full(steps, -1, dtype=np.int64)
    block = CHECK_EVERY + 1
    # The loop allocates no reference cycles: the cyclic collector only costs time in it.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        if engine == "compiled":
            compiling = kernels.compile_seconds()
            fast = rollout.Rollout(plant, robot, cloud, *channels, t, every,
                                   rollout.Rows(Q, QD, QDES, TAU_CMD, TAU, XH3, held))
            wall0 += fast.compile_s - (kernels.compile_seconds() - compiling)  # the load from the cache
            k, diverged_step, retired_step = fast.run(block, limit)
            for i, step in enumerate(retired_step.tolist()):
                if step >= 0:
                    cloud.retire(predictors[i].name, float(t[step]))
            fast.finish(k + 1)
            schedules = (fast.meas, fast.cmd)
            counts = {name: [] for name in CHANNELS}
            for e in range(block - 1, k + 1, block):  # the last step of every full block run
                for name, s, w in zip(CHANNELS, schedules, fast.progress(e)):
                    counts[name].append((t[e], *s.counts(*w)))
            where = fast.progress(k)
            stats = {name: s.stats(*w) for name, s, w in zip(CHANNELS, schedules, where)}
            logs = {name: s.delivery_log(w[0]) for name, s, w in zip(CHANNELS, schedules, where)}
            meas_t, meas_q = fast.wire.meas_t, fast.wire.meas_q
        else:
            for m in start:
                channels[0].send(m, m.t_send)
            args = (channels, t.tolist(), every, XH, Q, QD, QDES, TAU_CMD, TAU, held)
            if sc.faults:
                SAFE = np.zeros(steps)
                loop = FaultLoop(sc, robot, cloud, *args, SAFE)
            else:
                loop = PythonLoop(robot, cloud, *args)
            k, diverged_step, counts = loop.run(steps, block, limit, XH3)
            cloud, plugin_raised = loop.cloud, loop.plugin_raised
            stats = {name: c.stats() for name, c in zip(CHANNELS, channels)}
            logs = {name: c.delivery_log() for name, c in zip(CHANNELS, channels)}
            meas_t, meas_q = loop.held_t, loop.held_q
    finally:
        if gc_was_enabled:
            gc.enable()
    diverged_at = float(t[diverged_step]) if diverged_step >= 0 else None
    end = k + 1
    has = held[:end] >= 0
    if has.any():
        Y[:end][has] = meas_q[held[:end][has]]
        Y_T[:end][has] = meas_t[held[:end][has]]
    wall = time.perf_counter() - wall0 - (kernels.compile_seconds() - compiling0)

    if diverged_at is None and plugin_raised is None:
        end = steps
    for name, t_retired in cloud.retired.items():
        QH[name][t >= t_retired] = np.nan
        QDH[name][t >= t_retired] = np.nan
    ts = {"t": t[:end], "q": Q[:end], "qd": QD[:end], "q_desired": QDES[:end], "tau_cmd": TAU_CMD[:end],
          "tau": TAU[:end], "y": Y[:end], "y_t_sample": Y_T[:end], "effective_delay": t[:end] - Y_T[:end]}
    for p in predictors:
        ts[f"q_hat_{p.name}"] = QH[p.name][:end]
        ts[f"qd_hat_{p.name}"] = QDH[p.name][:end]
    for name in CHANNELS:
        ts[f"shim_t_{name}"], ts[f"shim_delay_{name}"] = logs[name]
        rows = np.array(counts[name], dtype=float).reshape(-1, 1 + len(IMPAIRMENTS))
        ts[f"shim_t_{name}_counts"] = rows[:, 0]
        for i, c in enumerate(IMPAIRMENTS):
            ts[f"shim_{c}_{name}_counts"] = rows[:, 1 + i]
    receiver = cloud.receiver.counters() if engine == "compiled" else loop.receiver_counters()
    if sc.faults:
        ts["watchdog_safe"] = SAFE[:end]
    counters = {"channels": stats, "receiver": receiver, "robot": robot.counters()}
    metrics = compute_metrics(sc, ts, counters, in_loop=cloud.predictor.name, shadows=[p.name for p in cloud.shadows],
                              retired=cloud.retired, diverged_at=diverged_at, wall_time_s=wall, steps=end,
                              plugin_error=None if plugin_raised is None else plugin_raised.as_dict())
    metrics["engine"] = engine
    return RunResult(metrics, ts, plant, cloud)


def warm_up(sc: Scenario) -> None:
    """Load the compiled loop into this process with a two-step run of ``sc``, when it runs compiled.

    Worker processes forked afterwards (sweeps, the report) start with it loaded instead of each importing
    numba and loading its cache (about 0.5-0.8 s), or compiling.
    """
    if choose_engine(sc) == "compiled":
        run(sc.model_copy(update={"duration_s": 2 * sc.physics.dt, "fleet": [],
                                  "metrics": sc.metrics.model_copy(update={"transient_s": 0.0})}))
