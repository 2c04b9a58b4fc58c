"""No prediction: the freshest delayed measurement handed to the controller (the paper's Fig. 8 baseline).

q_hat = y, qd_hat = the backward difference of the delayed samples over their sample times.
"""

from __future__ import annotations

import numpy as np

from cloud_node.predictors import state
from cloud_node.predictors.builtin import BuiltinPredictor
from delaylab.core.kernels import kernel


State = state.unit_state(__name__)  # the fields of every unit (cloud_node.predictors.state.COMMON), and no others


def new_state(rows: int, dof: int) -> State:
    return State(**state.common(rows, dof))


@kernel(inline=True)
def delayed_correct(b, p, t_sample, y):
    """Row p holds y = q(t_sample); False when it is not newer than the one held."""
    n = y.shape[0]
    if not np.isnan(b.s_last[p]):
        ds = t_sample - b.s_last[p]
        if ds <= 0.0:
            return False
        for j in range(n):
            b.x[p, n + j] = (y[j] - b.x[p, j]) / ds
    b.x[p, :n] = y
    return True


# -- the unit's row kernels (cloud_node.predictors.tick)


@kernel(internal=True)
def reset_row(b, p, t0, q0, qd0):
    n = q0.shape[0]
    b.x[p, :n] = q0
    b.x[p, n:] = qd0
    b.t[p] = t0
    b.s_last[p] = np.nan


@kernel(internal=True)
def advance_row(b, p, t, u, model, cmds, f):
    """The delayed output holds its measurement."""


@kernel(internal=True)
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    return delayed_correct(b, p, t_sample, y)


class DelayedOutput(BuiltinPredictor):
    """No prediction: the freshest delayed measurement."""

    def __init__(self, name: str, dof: int):
        super().__init__(name, dof, new_state(1, dof), None, 1e-3, 4)
