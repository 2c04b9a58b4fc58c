"""The compiled lockstep engine: a rollout of the node code, in one compiled loop per block of steps.

MuJoCo's ``rollout`` is the model: a fast path for what a Python loop of ``mj_step`` does, calling the same
``mj_step``.  Here the slow loop is the python engine (``RobotNode.tick`` and ``CloudNode.tick`` exchanging
messages through live channels), and the rollout's loop calls the very kernels those ticks call: the bank of
predictors (cloud_node.predictors.tick), the receiver, the trajectory, the controller, the robot's command
handling and watchdog, the environment force, and MuJoCo's C ``mj_step`` on the plant's own model and data.
So the two engines agree bit for bit by construction (tests/test_engines.py holds them to it).

What the rollout does not run live are the channels: their draws depend on send times only, so the run's
whole delivery schedule is computed ahead by the same channel code (delaylab.network.schedule), and the loop
reads which message each step delivers.  Only built-in predictors and the built-in controller have kernels;
a scenario with a user's own runs on the python engine (``unsupported`` says why).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from cloud_node.command_log import CommandLog, log_command
from cloud_node.controllers import TrackingController, tracking_command
from cloud_node.model import CloudModel
from cloud_node.predictors import BuiltinPredictor
from cloud_node.predictors.tick import measurements_resume, predict
from cloud_node.receiver import ReceiverState, close_batch, offer
from cloud_node.trajectory import Trajectory, TrajectorySpec, desired
from delaylab.core import kernels
from delaylab.core.kernels import call_c
from delaylab.core.messages import JointState
from delaylab.network.schedule import schedule
from delaylab.results.divergence import check_block
from robot_node.commands import RobotState, accept_command, clamp_into, torque_after_limit, watchdog
from robot_node.environment import sine_force
from robot_node.plant import c_library


def unsupported(cloud=None, faults=()) -> str | None:
    """Why this process, or this cloud, or a scenario with these faults, cannot run the rollout; None when it can."""
    if faults:
        return ("the scenario has faults (a cloud restart re-creates the cloud node, a clock offset changes its "
                "time: the python engine's loop emulates them)")
    if not kernels.compiled():
        return kernels.MISSING or "NUMBA_DISABLE_JIT is set: the kernels run as plain Python"
    try:
        c_library()
    except (RuntimeError, OSError) as exc:
        return str(exc)
    if cloud is not None:
        others = [p.name for p in cloud.predictors if not isinstance(p, BuiltinPredictor)]
        if others:
            return f"predictors {', '.join(others)} are not built in (the rollout has kernels for the built-in ones)"
        if not isinstance(cloud.controller, TrackingController):
            return "the controller is not built in"
        if not isinstance(cloud.trajectory, Trajectory):
            return "the trajectory is not built in"
    return None


class Loop(NamedTuple):
    """What the loop steps: times, rates, and the plant's arrays and C entry."""

    times: np.ndarray  # (steps,) t_k = k dt [s]
    every: int  # physics steps per cloud tick
    publish_every: int  # physics steps per joint state
    dt: float
    sine: float  # the environment force's sine gain (robot_node.environment)
    mj_step: np.ndarray  # int64 [address of mj_step, of the mjModel, of the mjData]
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    qfrc: np.ndarray
    gravity_compensation: bool  # the robot's own: the recorded tau is what MuJoCo applies after its limit
    gravity: np.ndarray  # qfrc_gravcomp of the driven joints
    torque_low: np.ndarray  # the limits MuJoCo applies to tau + g
    torque_high: np.ndarray


class Wire(NamedTuple):
    """The messages: their payloads by index (index = seq) and which step delivers which (CSR)."""

    m_ptr: np.ndarray  # (cloud ticks + 1,) measurement deliveries of cloud tick j: m_index[m_ptr[j]:m_ptr[j + 1]]
    m_index: np.ndarray
    c_ptr: np.ndarray  # (steps + 1,) command deliveries of step k
    c_index: np.ndarray
    meas_t: np.ndarray  # (measurements,) sample times
    meas_q: np.ndarray  # (measurements, n)
    meas_applied: np.ndarray  # (measurements,) int64: JointState.applied
    cmd_t: np.ndarray  # (commands,)
    cmd_tau: np.ndarray  # (commands, n)
    count: np.ndarray  # int64 [measurements sent, commands sent, robot steps, held index, awaiting first]


class Rows(NamedTuple):
    """The run's recorded rows, one per step (lockstep.run's arrays)."""

    q: np.ndarray
    qd: np.ndarray
    q_desired: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    x_hat: np.ndarray  # (predictors, steps, 2n)
    held: np.ndarray  # (steps,) int64: index of the held measurement, -1 before the first


class Cloud(NamedTuple):
    units: tuple  # CloudNode.units: one state per predictor kind
    x: np.ndarray  # (predictors, 2n) every predictor's [q_hat; qd_hat], gathered from the units after each tick
    active: np.ndarray
    model: tuple
    receiver: tuple
    Ku: np.ndarray
    alpha: float
    feedforward: bool
    controller_model: tuple  # the controller's own model (its feedforward's), which may differ from the bank's
    trajectory: tuple
    desired: np.ndarray  # (3n,) [q_d; qd_d; qdd_d] at the last tick
    u: np.ndarray  # (n,) the torque last sent
    resync_gap_s: float  # CloudNode.resync_gap_s


MEAS_SENT, CMD_SENT, ROBOT_STEPS, HELD, AWAITING = range(5)  # Wire.count


if kernels.numba is not None:

    @kernels.kernel
    def _finite(v):
        """The nodes' finiteness test: the sum is finite (exactly when every element is, short of overflow)."""
        s = 0.0
        for x in v:
            s += x
        return np.isfinite(s)

    @kernels.kernel
    def run_all(loop_, wire_, rows_, cloud_, robot_, block, limit, watching, retired_step):
        """lockstep.run's loop over every step, in blocks of ``block`` steps, each followed by check_block: the
        last step run, and the step at which the run diverged (-1 for none)."""
        steps = loop_[0].shape[0]
        r = Rows(*rows_)
        for lo in range(0, steps, block):
            hi = min(lo + block, steps)
            run_steps(lo, hi, loop_, wire_, rows_, cloud_, robot_)
            diverged = check_block(r.q, r.qd, r.x_hat, watching, lo, hi, limit, retired_step)
            active = Cloud(*cloud_).active
            for p in range(1, watching.shape[0]):
                if watching[p] == 0:
                    active[p] = 0  # a retired shadow is no longer advanced or corrected
            if diverged >= 0:
                return hi - 1, diverged
        return steps - 1, -1

    @kernels.kernel(inline=True)  # one caller: inlined, its arguments are not passed twice
    def run_steps(lo, hi, loop_, wire_, rows_, cloud_, robot_):
        """Steps lo..hi-1 of lockstep.run's loop: CloudNode.tick when the cloud is due, the rows, RobotNode.tick."""
        lp, w, r, c = Loop(*loop_), Wire(*wire_), Rows(*rows_), Cloud(*cloud_)
        controller_model = CloudModel(*c.controller_model)
        rec, traj = ReceiverState(*c.receiver), TrajectorySpec(*c.trajectory)
        robot = RobotState(*robot_)
        n = lp.qpos.shape[0]
        P = c.x.shape[0]
        u = c.u
        count = w.count
        commands = (w.cmd_t, w.cmd_tau, count[CMD_SENT:CMD_SENT + 1])  # a CommandLog, plain (predict's)
        log = CommandLog(*commands)
        none = np.zeros(n)
        for k in range(lo, hi):
            now = lp.times[k]
            if k % lp.every == 0:  # CloudNode.tick
                tick = k // lp.every
                new = -1
                for i in range(w.m_ptr[tick], w.m_ptr[tick + 1]):
                    m = w.m_index[i]
                    if offer(rec, m, w.meas_t[m], _finite(w.meas_q[m])):
                        new = m
                fresh, restart, t_sample, y, applied = new >= 0, False, 0.0, none, -1
                if fresh:
                    close_batch(rec)
                    held_t = w.meas_t[count[HELD]] if count[HELD] >= 0 else np.nan
                    count[HELD] = new
                    t_sample, y, applied = w.meas_t[new], w.meas_q[new], w.meas_applied[new]
                    restart = count[AWAITING] != 0 or measurements_resume(held_t, t_sample, c.resync_gap_s)
                    count[AWAITING] = 0
                predict(c.units, c.active, now, u, fresh, restart, t_sample, y, applied, c.model, commands, c.x)
                desired(traj, now, c.desired)
                if count[AWAITING] == 0:
                    tracking_command(c.Ku, c.alpha, c.desired, c.x[0], controller_model, c.feedforward, u)
                log_command(log, now, u)
            r.q[k] = lp.qpos
            r.qd[k] = lp.qvel
            r.q_desired[k] = c.desired[:n]
            r.tau_cmd[k] = u
            r.held[k] = count[HELD]
            for p in range(P):
                r.x_hat[p, k] = c.x[p]
            # RobotNode.tick
            newest = -1
            for i in range(w.c_ptr[k], w.c_ptr[k + 1]):
                j = w.c_index[i]
                if accept_command(robot, 0, j, w.cmd_t[j], w.cmd_tau[j], True, now):
                    newest = j
            if newest >= 0:
                clamp_into(w.cmd_tau[newest], robot, lp.ctrl)
            watchdog(robot, now, lp.qvel, lp.ctrl)
            if lp.sine != 0.0:  # Plant.step
                sine_force(lp.qpos, lp.sine, lp.qfrc)
            call_c(lp.mj_step[0], lp.mj_step[1], lp.mj_step[2])
            count[ROBOT_STEPS] += 1
            if count[ROBOT_STEPS] % lp.publish_every == 0:
                m = count[MEAS_SENT]
                count[MEAS_SENT] += 1
                w.meas_t[m] = now + lp.dt
                w.meas_q[m] = lp.qpos
                w.meas_applied[m] = robot.cmd_seq[0]
            if lp.gravity_compensation:
                torque_after_limit(lp.ctrl, lp.gravity, lp.torque_low, lp.torque_high, r.tau[k])
            else:
                r.tau[k] = lp.ctrl


class Rollout:
    """The compiled engine's state for one run, from node objects fresh from their ``start`` at t = 0."""

    def __init__(self, plant, robot, cloud, meas, cmd, times: np.ndarray, every: int, rows: Rows):
        if robot.steps != 0 or cloud.seq != -1 or cloud.receiver.held is not None or meas.sent or cmd.sent:
            raise ValueError("Rollout takes nodes fresh from start() and channels nothing was sent into")
        n, steps = plant.dof, len(times)
        pe = robot.publish_every
        # Every send time of the run: q(0) from robot.start, then one joint state per publish_every steps;
        # one command per cloud tick.
        publishes = np.arange(pe - 1, steps, pe)
        meas_send = np.concatenate([[0.0], times[publishes] + plant.dt])
        ticks = times[::every]
        self.meas = schedule(meas, meas_send, ticks)
        self.cmd = schedule(cmd, ticks, times)
        meas_q = np.zeros((len(meas_send), n))
        meas_q[0] = plant.q
        wire = Wire(self.meas.ptr, self.meas.index, self.cmd.ptr, self.cmd.index, meas_send.copy(), meas_q,
                    np.full(len(meas_send), -1, dtype=np.int64), np.zeros(len(ticks)), np.zeros((len(ticks), n)),
                    np.array([robot.seq + 1, 0, 0, -1, int(cloud.awaiting_first)], dtype=np.int64))
        fn, model, data = plant.c_entry("mj_step")
        loop = Loop(times, every, pe, plant.dt, plant.env_sine, np.array([fn, model, data], dtype=np.int64),
                    plant.q, plant.qd, plant.tau_input, plant._qfrc, bool(plant.gravity_compensation),
                    plant.gravity_applied, plant.torque_low, plant.torque_high)
        ctl = cloud.controller
        x = np.zeros((len(cloud.builtin), 2 * n))
        self.cloud_ = Cloud(cloud.units, x, cloud.active, cloud.model, cloud.receiver._raw, ctl.Ku, ctl.alpha,
                            ctl.model is not None, ctl._model, cloud.trajectory._raw, cloud._desired, cloud.u.copy(),
                            cloud.resync_gap_s)
        self.robot, self.cloud, self.wire, self.rows, self.every = robot, cloud, wire, rows, every
        self.publish_every = pe
        self._args = (tuple(loop), tuple(wire), tuple(rows), tuple(self.cloud_), robot._raw)
        t0 = time.perf_counter()
        # Compile, or load the compiled code from numba's cache, on a copy of the run with no steps.
        empty = Loop(times[:0], *tuple(loop)[1:])
        run_all(tuple(empty), *self._args[1:], 1, 1.0, np.zeros(1, np.int64), np.zeros(1, np.int64))
        self.compile_s = time.perf_counter() - t0

    def run(self, block: int, limit: float) -> tuple[int, int, np.ndarray]:
        """Every step, checked every ``block`` steps: (last step run, step diverged or -1, step each shadow was
        retired at or -1)."""
        watching = self.cloud.active.copy()
        retired_step = np.full(len(watching), -1, dtype=np.int64)
        last, diverged = run_all(*self._args, block, limit, watching, retired_step)
        return int(last), int(diverged), retired_step

    def finish(self, end: int) -> None:
        """Write the run's outcome back into the node objects, as if they had ticked themselves."""
        robot, cloud, w = self.robot, self.cloud, self.wire
        robot.steps = int(w.count[ROBOT_STEPS])
        robot.seq = int(w.count[MEAS_SENT]) - 1
        cloud.seq = int(w.count[CMD_SENT]) - 1
        cloud.awaiting_first = bool(w.count[AWAITING])
        cloud.u = self.cloud_.u.copy()
        held = int(w.count[HELD])
        if held >= 0:
            cloud.receiver.held = JointState(robot.robot_id, held, float(w.meas_t[held]), float(w.meas_t[held]),
                                             w.meas_q[held].copy(), int(w.meas_applied[held]))

    def progress(self, step: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """(deliver calls made, messages sent) of the measurement and the command channel once ``step`` is done."""
        ticks = step // self.every + 1
        # q(0) from robot.start, then one joint state per publish_every steps; one command per cloud tick.
        return (ticks, 1 + (step + 1) // self.publish_every), (step + 1, ticks)
