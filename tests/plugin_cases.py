"""Predictor and controller classes of a user's own, for tests/test_plugins.py (importable as ``plugin_cases``)."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field


class HoldLast:
    """q_hat = the last measurement, qd_hat = 0: the simplest protocol-complete predictor."""

    def __init__(self, name, dof, gain=1.0):
        self.name, self.dof, self.gain = name, dof, gain
        self.q_hat, self.qd_hat = np.zeros(dof), np.zeros(dof)
        self.calls = []

    def reset(self, t0, q_hat0, qd_hat0):
        self.q_hat, self.qd_hat = np.array(q_hat0, float), np.array(qd_hat0, float)
        self.calls.append(("reset", t0))

    def advance_to(self, t, u):
        self.calls.append(("advance_to", t))

    def correct(self, t, t_sample, y):
        self.q_hat = self.gain * np.asarray(y, float)
        self.calls.append(("correct", t, t_sample))


class WithParams(HoldLast):
    class Params(BaseModel):
        gain: float = Field(1.0, gt=0.0, le=2.0)


class WantsModel(HoldLast):
    def __init__(self, name, dof, model=None):
        super().__init__(name, dof)
        self.model = model


class NoCorrect:
    def __init__(self, name, dof):
        self.q_hat = self.qd_hat = np.zeros(dof)

    def reset(self, t0, q, qd):
        pass

    def advance_to(self, t, u):
        pass


class Zero:
    """A controller that sends no torque."""

    def __init__(self, dof):
        self.dof = dof

    def command(self, t, q_d, qd_d, qdd_d, q_hat, qd_hat):
        return np.zeros(self.dof)


class FailsLater(HoldLast):
    """Raises in ``correct`` from t = 1.5 s on, through a helper of its own."""

    def correct(self, t, t_sample, y):
        if t >= 1.5:
            self._check(y)
        super().correct(t, t_sample, y)

    def _check(self, y):
        raise ValueError(f"y has {len(y)} joints, expected 7")


class FailsAtReset(HoldLast):
    def reset(self, t0, q_hat0, qd_hat0):
        raise RuntimeError("no calibration file")


class ControllerFailsLater(Zero):
    def command(self, t, q_d, qd_d, qdd_d, q_hat, qd_hat):
        if t >= 0.5:
            return {}["gain"]
        return super().command(t, q_d, qd_d, qdd_d, q_hat, qd_hat)
