"""The python engine's loop: the nodes' own ticks (RobotNode.tick, CloudNode.tick) through the live channels,
step by step, in blocks checked for divergence as the compiled rollout's are."""

from __future__ import annotations

import numpy as np

from delaylab.results.divergence import check_block
from delaylab.runners.plugin_errors import blame, failing_step

# Cumulative impairment counters per channel, sampled at every divergence check (20 Hz at 1 kHz): the
# timeseries' shim_<counter>_<channel>_counts and the recording's shim/<channel>_counts/<counter>.
IMPAIRMENTS = ("lost", "duplicated", "reordered")
CHANNELS = ("measurement", "command")


class PythonLoop:
    """The python engine's steps: the nodes' own ticks through the live channels."""

    def __init__(self, robot, cloud, channels, times, every, XH, Q, QD, QDES, TAU_CMD, TAU, held):
        self.robot, self.times, self.every = robot, times, every
        self.meas, self.cmd = channels
        self.XH, self.Q, self.QD, self.QDES, self.TAU_CMD, self.TAU, self.held = XH, Q, QD, QDES, TAU_CMD, TAU, held
        # The measurements the cloud held, by index (their seq), for the Y rows.
        self._held_t, self._held_q = {}, {}
        self.plugin_raised = None  # a plugin that raised mid-run ends it: plugin_errors.PluginRaised
        self.bind_cloud(cloud)

    def bind_cloud(self, cloud) -> None:
        """Record this cloud node's rows from now on."""
        self.cloud = cloud
        # A built-in predictor's [q_hat; qd_hat] is a view of its bank row; any other is read through the protocol.
        self.rows = [(self.XH[p.name], p.x) for p in cloud.builtin]
        self.others = [(self.XH[p.name], p) for p in cloud.others]
        self._last = None

    @property
    def held_t(self) -> np.ndarray:
        return self._lookup(self._held_t)

    @property
    def held_q(self) -> np.ndarray:
        return self._lookup(self._held_q)

    @staticmethod
    def _lookup(by_seq: dict) -> np.ndarray:
        if not by_seq:
            return np.zeros((0,))
        n = max(by_seq) + 1
        first = next(iter(by_seq.values()))
        out = np.zeros((n, *np.shape(first)))
        for seq, v in by_seq.items():
            out[seq] = v
        return out

    def run(self, steps: int, block: int, limit: float, x_hat: np.ndarray):
        """Every step in blocks, each followed by check_block, as the rollout does: (last step run, step diverged
        or -1, the impairment counts sampled after every full block).

        A plugin that raises ends the run before the step it raised in (``plugin_raised`` says who and what);
        any other exception goes on."""
        cloud, times = self.cloud, self.times
        watching = np.ones(len(cloud.predictors), dtype=np.int64)
        retired_step = np.full(len(watching), -1, dtype=np.int64)
        counts = {name: [] for name in CHANNELS}
        for lo in range(0, steps, block):
            hi = min(lo + block, steps)
            try:
                k = self.run_block(lo, hi)
            except Exception as exc:
                step, now = failing_step(exc, self)
                self.plugin_raised = blame(exc, self.cloud, now)
                if self.plugin_raised is None:
                    raise
                return step - 1, -1, counts
            if hi - lo == block:
                for name, c in zip(CHANNELS, (self.meas, self.cmd)):
                    counts[name].append((times[k], *(getattr(c, x) for x in IMPAIRMENTS)))
            judged = self.judged(x_hat, lo, hi)
            diverged = check_block(self.Q, self.QD, judged, watching, lo, hi, limit, retired_step)
            cloud = self.cloud  # a fault may have replaced it
            for i, step in enumerate(retired_step.tolist()):
                if step >= 0 and cloud.predictors[i].name not in cloud.retired:
                    cloud.retire(cloud.predictors[i].name, times[step])
            if diverged >= 0:
                return k, diverged, counts
        return steps - 1, -1, counts

    def judged(self, x_hat: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """The predictions the divergence rule judges for steps lo..hi-1: all of them."""
        return x_hat

    def record_cloud(self, k: int) -> None:
        """Row k of what the cloud holds: reference, command, the held measurement and every prediction."""
        cloud = self.cloud
        self.QDES[k] = cloud.q_d
        self.TAU_CMD[k] = cloud.u
        m = cloud.receiver.held
        if m is not self._last and m is not None:
            self._last = m
            self._held_t[m.seq], self._held_q[m.seq] = m.t_sample, m.q
        self.held[k] = -1 if m is None else m.seq
        for xh, x in self.rows:
            xh[k] = x
        for xh, p in self.others:
            n = len(xh[k]) // 2
            xh[k, :n] = p.q_hat
            xh[k, n:] = p.qd_hat

    def run_block(self, lo: int, hi: int) -> int:
        robot, cloud, times, every = self.robot, self.cloud, self.times, self.every
        meas_send, meas_deliver, cmd_send, cmd_deliver = self.meas.send, self.meas.deliver, self.cmd.send, \
            self.cmd.deliver
        cloud_tick, robot_tick, record_cloud = cloud.tick, robot.tick, self.record_cloud
        qpos, qvel = robot.plant.q, robot.plant.qd
        Q, QD, TAU = self.Q, self.QD, self.TAU
        k = lo - 1
        for k, now in enumerate(times[lo:hi], lo):
            if k % every == 0:
                for c in cloud_tick(now, meas_deliver(now)):
                    cmd_send(c, now)
            Q[k] = qpos
            QD[k] = qvel
            record_cloud(k)
            for m in robot_tick(now, cmd_deliver(now)):
                meas_send(m, m.t_send)
            TAU[k] = robot.tau_after_limit()
        return k

    def receiver_counters(self) -> dict:
        """The cloud's receiver counters (a loop with restarts sums its clouds')."""
        return self.cloud.receiver.counters()

