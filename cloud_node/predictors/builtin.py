"""The built-in predictors as objects: the public predictor protocol over a row of its unit's state.

Every predictor, built in or a user's own, offers the protocol the cloud node drives at each of its ticks:

* ``reset(t0, q_hat0, qd_hat0)``: start from a guess at time t0 [s; rad; rad/s];
* ``advance_to(t, u)``: integrate to time t holding the torque u last sent [s; N m] (u enters only a
  model-based f, eq. 5);
* ``correct(t, t_sample, y)``: a measurement y = q(t_sample) [rad] was accepted at cloud time t [s];
* ``q_hat``, ``qd_hat``: the prediction of q(t), qd(t) [rad, rad/s], arrays of length dof.

Measurements are positions only; a velocity a predictor needs it derives itself, by a backward difference
over consecutive samples divided by the difference of their *sample* times (never their arrival times).
Each kind is a unit (pid, high_gain, delayed, smith, kalman: a module each, with its own state and kernels);
a cloud stacks its predictors of each kind into one state (``bind``), so that one call per tick serves them all.
"""

from __future__ import annotations

import numpy as np

from cloud_node.command_log import log_entry, new_command_log
from cloud_node.model import NONE
from cloud_node.predictors import tick
from delaylab.core.kernels import Entry


def per_joint(value, n: int, name: str) -> np.ndarray:
    """A scalar gain for every joint, or one value per joint (diagonal gain matrices)."""
    arr = np.asarray(value, float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or {n} values, got {arr.shape[0]}")
    return arr.copy()


def _f64(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.float64)


class BuiltinPredictor:
    """Row ``index`` of ``bank``, the state of its unit (the module that defines its class): its own state of
    one row until a cloud stacks it with the others of its kind (``bind``)."""

    def __init__(self, name: str, dof: int, state, model, integration_dt: float, command_capacity: int):
        self.name = name
        self.dof = int(dof)
        self.model = model
        self._reset, self._advance, self._correct = (Entry(tick.reset_entry), Entry(tick.advance_row_entry),
                                                     Entry(tick.correct_row_entry))
        self.bind(state, 0)
        state.model_based[0] = model is not None
        state.integration_dt[0] = float(integration_dt)
        self._model = tuple(NONE if model is None else model.kernel_model)  # plain: see delaylab.core.kernels
        # Alone (not in a cloud), a predictor logs the torques it is advanced under as the commands sent.
        self._commands = tuple(new_command_log(command_capacity, self.dof))

    def bind(self, bank, index: int) -> None:
        """Make row ``index`` of ``bank`` this predictor's state (its values already there)."""
        self.bank, self.index = bank, int(index)

    @property
    def x(self) -> np.ndarray:
        """[q_hat; qd_hat], a view of the bank's row."""
        return self.bank.x[self.index]

    @property
    def q_hat(self) -> np.ndarray:
        return self.bank.x[self.index, : self.dof]

    @property
    def qd_hat(self) -> np.ndarray:
        return self.bank.x[self.index, self.dof :]

    @property
    def stale_measurements(self) -> int:
        return int(self.bank.stale[self.index])

    def reset(self, t0: float, q_hat0, qd_hat0) -> None:
        self._reset(self.bank, self.index, float(t0), _f64(q_hat0), _f64(qd_hat0))

    def _log_and_advance(self, t_logged: float, t: float, u) -> None:
        u = _f64(u)
        log_entry(self._commands, t_logged, u)
        self._advance(self.bank, self.index, float(t), u, self._model, self._commands)

    def advance_to(self, t: float, u) -> None:
        self._log_and_advance(float(t), t, u)

    def correct(self, t: float, t_sample: float, y) -> None:
        """y = q(t_sample) accepted at t; which command the robot applied then is not known here (-1)."""
        self._correct(self.bank, self.index, float(t_sample), _f64(y), -1, self._model, self._commands)
