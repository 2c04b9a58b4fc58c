"""The robot node: applies the newest torque command, steps the plant, publishes joint positions.

A node does no I/O: ``tick(now, inbox) -> outbox``.  The lockstep runner and the real-time process run this
same code; only the clock and the link differ.  The command handling, the watchdog and the clamp are the
kernels of robot_node.commands, which the compiled rollout calls too.
"""

from __future__ import annotations

import numpy as np

from delaylab.core.messages import JointState, TorqueCommand
from robot_node.commands import accept_entry, clamp_entry, new_robot_state, torque_after_limit_entry, watchdog_entry

SEQ_MAX = 2**63 - 1  # command seqs and sources are int64 in the kernels; a larger one (the wire allows u64) is dropped


class RobotNode:
    """One robot: the plant, its actuator clamp, its watchdog and its outgoing joint states (robot_node.commands)."""

    def __init__(self, robot_id: str, plant, publish_every: int = 1, watchdog_timeout: float = np.inf,
                 safe_action: str = "zero", safe_damping: float = 0.0):
        if safe_action not in ("zero", "damping"):
            raise ValueError(f"watchdog.action: expected 'zero' or 'damping', got {safe_action!r}")
        self.robot_id = robot_id
        self.plant = plant
        self.dof = plant.dof
        self._shape = (self.dof,)
        self.publish_every = int(publish_every)
        self.state = new_robot_state(watchdog_timeout, safe_damping if safe_action == "damping" else 0.0,
                                     plant.tau_low, plant.tau_high)
        self._raw = tuple(self.state)
        self.tau_commanded = np.zeros(self.dof)
        # Accepted commands are clamped straight into the plant's actuator input, which is tau_applied.
        self.tau_applied = plant.tau_input
        self.tau_applied[:] = 0.0
        self._q, self._qd = plant.q, plant.qd
        self._gravity_compensation = bool(plant.gravity_compensation)
        self._tau_limited = np.zeros(self.dof)
        self._step = plant.step
        self._dt = plant.dt
        self.seq = -1
        self.steps = 0

    @property
    def safe(self) -> bool:
        return bool(self.state.safe[0])

    def tau_after_limit(self) -> np.ndarray:
        """The torque the last step applied, as recorded: ``tau_applied``, or with the robot's gravity
        compensation what MuJoCo applied of it after limiting tau + g(q) (robot_node.commands.torque_after_limit)."""
        if not self._gravity_compensation:
            return self.tau_applied
        p = self.plant
        torque_after_limit_entry(self.tau_applied, p.gravity_applied, p.torque_low, p.torque_high, self._tau_limited)
        return self._tau_limited

    def counters(self) -> dict:
        s = self.state
        return {"dropped_commands": int(s.dropped[0]), "stale_commands": int(s.stale[0]),
                "watchdog_entries": int(s.safe_entries[0]), "watchdog_safe_s": int(s.safe_steps[0]) * self.plant.dt}

    def start(self, t0: float, q0=None, qd0=None) -> list[JointState]:
        """Reset the plant and publish the first sample, q(t0).  The watchdog counts from t0."""
        self.plant.reset(q0, qd0)
        self.steps = 0
        self.state.last_command_t[0] = t0
        return [self._sample(t0)]

    def _sample(self, t: float) -> JointState:
        """q(t), with the seq of the command applied over the step that ended at t (-1: none, or safe mode)."""
        self.seq += 1
        return JointState(self.robot_id, self.seq, t, t, self._q.copy(), int(self.state.cmd_seq[0]))

    def tick(self, now: float, inbox: list[TorqueCommand]) -> list[JointState]:
        """Apply the newest command over [now, now + dt), step, and publish q(now + dt) if due."""
        raw = self._raw
        newest = None
        for cmd in inbox:
            tau = cmd.tau
            valid = (cmd.robot_id == self.robot_id and tau.shape == self._shape and 0 <= cmd.seq <= SEQ_MAX
                     and 0 <= cmd.source <= SEQ_MAX)
            if accept_entry(raw, cmd.source if valid else 0, cmd.seq if valid else 0, cmd.t_sample,
                            tau if valid else self.tau_commanded, valid, now):
                newest = tau
        if newest is not None:
            self.tau_commanded = newest
            clamp_entry(raw, newest, self.tau_applied)
        watchdog_entry(raw, now, self._qd, self.tau_applied)
        self._step(self.tau_applied)
        self.steps += 1
        if self.steps % self.publish_every:
            return []
        return [self._sample(now + self._dt)]
