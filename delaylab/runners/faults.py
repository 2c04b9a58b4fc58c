"""The scenario's faults in lockstep: the python engine's loop with outages, restarts and clock offsets.

The channels emulate partitions, delay spikes and shim restarts themselves (delaylab.network.channel); this
loop adds what the nodes do:

* ``cloud_restart``: at the first cloud tick at or after ``at_s`` the cloud node is gone; for ``down_s`` no
  cloud ticks (no commands; measurements delivered meanwhile reach nobody), then a new one is built
  (build.make_cloud) and started as a cloud joining a running robot does (``start(now, None)``): its
  predictors start from the first measurement it receives, and its commands carry the next incarnation as
  their source, so the robot obeys them from the first.  Shadows retired before stay retired.
* ``clock_offset``: the process's node is ticked with its clock's reading, run time + offset; the channels
  take every message at its true send time (a link of no latency counting from the arrival).
* the robot's safe mode per step (``watchdog_safe``), for each fault's safe-mode time.
"""

from __future__ import annotations

import numpy as np

from delaylab.runners.python_loop import PythonLoop
from delaylab.scenario import build
from delaylab.scenario.faults import clock_faults, node_time


class FaultLoop(PythonLoop):
    """:class:`PythonLoop` with the scenario's node faults (the channel faults are the channels' own)."""

    def __init__(self, sc, robot, cloud, channels, times, every, XH, Q, QD, QDES, TAU_CMD, TAU, held, SAFE):
        super().__init__(robot, cloud, channels, times, every, XH, Q, QD, QDES, TAU_CMD, TAU, held)
        self.sc, self.SAFE = sc, SAFE
        self.down = np.zeros(len(times), dtype=bool)  # steps with no cloud
        self.clouds = [cloud]  # every incarnation, in order
        self.restarts = sorted((f.at_s, f.until_s) for f in sc.faults if f.kind == "cloud_restart")
        self.down_until = None  # while the cloud is down: when the next one starts [s]
        self.dt = robot.plant.dt
        self.clock = {p: clock_faults(sc.faults, p) for p in ("cloud", "robot")}

    def judged(self, x_hat: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """The predictions the divergence rule judges: none while the cloud is down (its rows are NaN there, and
        no prediction is no divergence)."""
        down = self.down[lo:hi]
        if not down.any():
            return x_hat
        x = x_hat.copy()
        x[:, lo:hi][:, down] = 0.0
        return x

    def _restart(self, now: float) -> None:
        """A new cloud node, joining the running robot at ``now``."""
        old = self.cloud
        new = build.make_cloud(self.sc, old.dof)
        for name, t in old.retired.items():
            new.retire(name, t)
        new.start(node_time(self.clock["cloud"], "cloud", now), None)
        self.bind_cloud(new)
        self.clouds.append(new)

    def run_block(self, lo: int, hi: int) -> int:
        robot, times, every, dt = self.robot, self.times, self.every, self.dt
        meas, cmd = self.meas, self.cmd
        k = lo - 1
        for k, now in enumerate(times[lo:hi], lo):
            if k % every == 0:
                self._cloud_tick(now)
            self.Q[k] = robot.plant.q
            self.QD[k] = robot.plant.qd
            if self.down_until is None:
                self.record_cloud(k)
            else:  # no cloud: no prediction, no command, no held measurement (the reference goes on)
                cloud = self.cloud
                self.down[k] = True
                cloud.trajectory.stacked(now, cloud._desired)
                self.QDES[k] = cloud.q_d
            for m in robot.tick(node_time(self.clock["robot"], "robot", now), cmd.deliver(now)):
                meas.send(m, now + dt)  # at its true send time, whatever the robot's clock reads
            self.TAU[k] = robot.tau_after_limit()
            self.SAFE[k] = robot.safe
        return k

    def _cloud_tick(self, now: float) -> None:
        if self.down_until is None and self.restarts and now >= self.restarts[0][0]:
            self.down_until = self.restarts.pop(0)[1]
        if self.down_until is not None:
            if now < self.down_until:
                self.meas.deliver(now)  # reaches no cloud
                return
            self.down_until = None
            self._restart(now)
        cloud = self.cloud
        source = len(self.clouds) - 1
        for c in cloud.tick(node_time(self.clock["cloud"], "cloud", now), self.meas.deliver(now)):
            self.cmd.send(c._replace(source=source) if source else c, now)

    def receiver_counters(self) -> dict:
        """Every incarnation's receiver counters, summed."""
        total: dict = {}
        for cloud in self.clouds:
            for key, v in cloud.receiver.counters().items():
                total[key] = total.get(key, 0) + v if isinstance(v, (int, np.integer)) else v
        return total
