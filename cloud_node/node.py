"""The cloud node: predictors, controller and outgoing torque commands.

``tick(now, inbox) -> outbox`` with no I/O; the same code runs in the lockstep runner and in the real-time
process.  The built-in predictors of each kind share one state of their unit; the cloud's ``units`` (one
state per kind it uses) are advanced and corrected by one kernel call each per tick
(cloud_node.predictors.tick), the very calls the compiled rollout makes from its loop; any other predictor
is driven through the predictor protocol.
"""

from __future__ import annotations

import numpy as np

from cloud_node.command_log import log_entry, new_command_log
from cloud_node.controllers import TrackingController
from cloud_node.model import NONE
from cloud_node.predictors import BuiltinPredictor, stack
from cloud_node.predictors import tick as bank_tick
from cloud_node.receiver import MeasurementReceiver
from delaylab.core.kernels import Entry
from delaylab.core.messages import TorqueCommand


class CloudNode:
    """One in-loop predictor feeding the controller, plus shadow predictors on the same measurements.

    Per tick: every predictor integrates to ``now`` under the torque last sent; the receiver picks the
    measurement to hold; if it changed, every predictor is corrected with it; the controller computes u from
    the in-loop prediction.  A measurement after a gap in the sample times longer than ``resync_gap_s``
    starts every predictor from it (tick.measurements_resume).  A shadow that diverges is retired (frozen,
    reported) without stopping the run.
    """

    def __init__(self, robot_id: str, dof: int, predictor, shadows, controller, trajectory,
                 receiver: MeasurementReceiver, command_capacity: int = 8192, resync_gap_s: float = np.inf):
        self.robot_id = robot_id
        self.dof = dof
        self.predictor = predictor
        self.shadows = list(shadows)
        self.predictors = [predictor, *self.shadows]
        self.builtin = [p for p in self.predictors if isinstance(p, BuiltinPredictor)]
        self.others = [p for p in self.predictors if not isinstance(p, BuiltinPredictor)]
        self.units = self._stack_units()
        self.model = tuple(NONE)
        models = {p._model[0]: p._model for p in self.builtin if p.model is not None}
        if len(models) > 1 or len({tuple(m[1]) for m in models.values()}) > 1:
            raise ValueError("the cloud has one model: every model-based predictor must use it")
        self.model = next(iter(models.values()), self.model)
        self._predict = Entry(bank_tick.predict)
        self._x = np.zeros((len(self.builtin), 2 * dof))  # predict's gathered predictions (the rollout records them)
        self._none = np.zeros(dof)
        # The commands sent, for the predictors that integrate under the torques applied (Smith).
        self.commands = new_command_log(command_capacity, dof)
        self._commands = tuple(self.commands)
        self.active = np.ones(len(self.builtin), dtype=np.int64)  # per built-in predictor; 0: retired
        self.retired: dict[str, float] = {}
        self.controller = controller
        self._builtin_loop = isinstance(controller, TrackingController) and isinstance(predictor, BuiltinPredictor)
        self.trajectory = trajectory
        self.receiver = receiver
        self.u = np.zeros(dof)
        # The desired [q_d; qd_d; qdd_d], rewritten in place every tick; q_d is a view of it.
        self._desired = np.zeros(3 * dof)
        self.q_d = self._desired[:dof]
        self.seq = -1
        self.awaiting_first = False
        self.resync_gap_s = float(resync_gap_s)  # a longer gap in the sample times restarts the predictors

    def _stack_units(self) -> tuple:
        """One state per kind, each row's ``index`` its predictor's place in ``builtin``; every built-in
        predictor bound to its row.  The kinds in one fixed order (their modules' names), whichever predictor
        is in the loop: the tuple's type is what ``predict`` is compiled for, so a PID predictor with a
        high-gain shadow and a high-gain predictor with a PID shadow share one compile."""
        kinds: dict[type, list[int]] = {}
        for i, p in enumerate(self.builtin):
            kinds.setdefault(type(p.bank), []).append(i)
        units = []
        for _, members in sorted(kinds.items(), key=lambda kv: kv[0].__module__):
            unit = stack([self.builtin[i].bank for i in members])
            unit.index[:] = members
            for row, i in enumerate(members):
                self.builtin[i].bind(unit, row)
            units.append(unit)
        return tuple(units)

    def start(self, t0: float, initial: dict | None) -> None:
        """Reset every predictor to its initial guess, ``initial[name] = (q_hat0, qd_hat0)``.

        ``initial=None``: wait for the first measurement and start every predictor from it (q_hat = y,
        qd_hat = 0 at its sample time), sending zero torque until then; what a cloud that joins, or rejoins,
        a running robot must do.
        """
        self.awaiting_first = initial is None
        zero = np.zeros(self.dof)
        guess = {p.name: initial[p.name] if initial else (zero, zero) for p in self.predictors}
        self.u = np.zeros(self.dof)
        if self.units:
            for i, p in enumerate(self.builtin):
                self._x[i] = np.concatenate([np.asarray(v, dtype=np.float64) for v in guess[p.name]])
            self._predict(self.units, self.active, float(t0), self.u, False, True, float(t0), self._none, -1,
                          self.model, self._commands, self._x)
        for p in self.others:
            p.reset(t0, *guess[p.name])

    def _start_others_from(self, now: float, t_sample: float, y: np.ndarray) -> None:
        zero = np.zeros(self.dof)
        for p in self.others:
            p.reset(t_sample, y, zero)
            p.advance_to(now, zero)

    def retire(self, name: str, t: float) -> None:
        """Freeze the shadow ``name`` from t on: it is no longer advanced or corrected."""
        for i, p in enumerate(self.builtin):
            if p.name == name:
                self.active[i] = 0
        self.others = [p for p in self.others if p.name != name]
        self.retired[name] = t

    def tick(self, now: float, inbox) -> list[TorqueCommand]:
        u = self.u
        new = None
        if inbox:
            held = self.receiver.held
            new = self.receiver.offer(inbox)
        restart = False
        if new is not None:
            t_sample, y = new.t_sample, np.ascontiguousarray(new.q, dtype=np.float64)
            restart = self.awaiting_first or bool(bank_tick.measurements_resume(
                np.nan if held is None else held.t_sample, t_sample, self.resync_gap_s))
        if self.units:
            if new is None:
                self._predict(self.units, self.active, now, u, False, False, 0.0, self._none, -1, self.model,
                              self._commands, self._x)
            else:
                self._predict(self.units, self.active, now, u, True, restart, t_sample, y, int(new.applied),
                              self.model, self._commands, self._x)
        for p in self.others:
            p.advance_to(now, u)
        if new is not None:
            if restart:
                self._start_others_from(now, t_sample, y)
                self.awaiting_first = False
            for p in self.others:
                p.correct(now, t_sample, y)
        self.trajectory.stacked(now, self._desired)
        self.seq += 1
        if not self.awaiting_first:
            # A new array each tick: the command sent last tick may still be in flight.
            if self._builtin_loop:
                u = self.controller.command_stacked(self._desired, self.predictor.x, np.empty(self.dof))
            else:
                n, d, p = self.dof, self._desired, self.predictor
                u = np.asarray(self.controller.command(now, d[:n], d[n:2 * n], d[2 * n:], p.q_hat, p.qd_hat),
                               dtype=float)
            self.u = u
        log_entry(self._commands, now, u)
        return [TorqueCommand(self.robot_id, self.seq, now, now, u)]
