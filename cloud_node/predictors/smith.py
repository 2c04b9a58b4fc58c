"""Age-aware forward prediction: the newest sample's state carried to now (a Smith predictor, in the sense of
the paper's [22]: the delay's effect removed by running a model over it).

Every measurement carries its sample time s, so the cloud knows how old it is.  From the newest sample's state
x(s) = (y, v), v the backward difference of the samples over their sample times:

* ``model_free``: extrapolate, q_hat(t) = y + v (t - s) (constant velocity, qd_hat = v) or
  y + v (t - s) + a (t - s)^2 / 2 (constant acceleration, a the backward difference of v, qd_hat = v + a (t - s));
* ``model_based``: integrate the cloud's model (eq. 5), x' = (qd, M^-1 (u - C qd)), from (s, x(s)) to now
  under the torques the robot applied over that interval: the command it reported in force at s, then each
  later command from its send time plus the command delay estimated at s (cloud_node.command_log), with the
  integrator of the other predictors (semi-implicit Euler, sub-steps <= integration_dt).
"""

from __future__ import annotations

import numpy as np

from cloud_node.command_log import age_of, command_in_force
from cloud_node.model import forward_dynamics
from cloud_node.predictors import state
from cloud_node.predictors.builtin import BuiltinPredictor
from cloud_node.predictors.integrate import substeps
from delaylab.core.kernels import kernel

CONSTANT_VELOCITY, CONSTANT_ACCELERATION = 0, 1  # how the model-free predictor extrapolates (State.extrapolation)


State = state.unit_state(
    __name__,  # the fields of every unit (cloud_node.predictors.state.COMMON), then:
    "extrapolation",  # (P,) int64: CONSTANT_VELOCITY or CONSTANT_ACCELERATION (model-free)
    "y_last",  # (P, n) the newest sample [rad]
    "v_last",  # (P, n) velocity at the newest sample: backward difference of the samples [rad/s]
    "a_last",  # (P, n) acceleration at the newest sample: backward difference of v [rad/s^2]
    "applied_last",  # (P,) int64: the command in force at the newest sample (-1: none)
    "command_delay",  # (P,) the command channel's delay as estimated from it [s]
)


def new_state(rows: int, dof: int) -> State:
    P, n = int(rows), int(dof)
    return State(**state.common(P, n), extrapolation=state.zeros(P, dtype=np.int64), y_last=state.zeros(P, n),
                 v_last=state.zeros(P, n), a_last=state.zeros(P, n), applied_last=np.full(P, -1, dtype=np.int64),
                 command_delay=state.zeros(P))


@kernel(inline=True)
def _extrapolate(b, p, t):
    """The model-free prediction at t from the last sample."""
    n = b.v_last.shape[1]
    dt = t - b.s_last[p]
    ca = b.extrapolation[p] == CONSTANT_ACCELERATION
    for j in range(n):
        a = b.a_last[p, j] if ca else 0.0
        b.x[p, j] = b.y_last[p, j] + b.v_last[p, j] * dt + 0.5 * a * dt * dt
        b.x[p, n + j] = b.v_last[p, j] + a * dt


@kernel(inline=True)
def _integrate(b, p, t, model, cmds, f):
    """Row p's state integrated from its time to t under the torques in force (zero before the first)."""
    span = t - b.t[p]
    if span <= 0.0:
        return
    steps, h = substeps(span, b.integration_dt[p])
    n = f.shape[0]
    x = b.x
    u = np.zeros(n)
    cap = cmds.t.shape[0]
    first = max(b.applied_last[p], 0)
    for k in range(steps):
        j = command_in_force(cmds, first, b.command_delay[p], b.t[p] + k * h)
        if j >= 0:
            for i in range(n):
                u[i] = cmds.tau[j % cap, i]
        else:
            u[:] = 0.0
        forward_dynamics(model, x[p, :n], x[p, n:], u, f)
        for i in range(n):
            x[p, n + i] += f[i] * h
            x[p, i] += x[p, n + i] * h
    b.t[p] = t


@kernel(inline=True)
def smith_advance(b, p, t, model, cmds, f):
    if np.isnan(b.s_last[p]) or t <= b.t[p]:
        return
    if b.model_based[p] != 0:
        _integrate(b, p, t, model, cmds, f)
    else:
        _extrapolate(b, p, t)
        b.t[p] = t


@kernel(inline=True)
def smith_correct(b, p, t_sample, y, applied, model, cmds, f):
    """The newest sample y = q(t_sample), with the command in force then; False when not newer than the last."""
    has_last = not np.isnan(b.s_last[p])
    if has_last and t_sample <= b.s_last[p]:
        return False
    n = y.shape[0]
    for j in range(n):
        v = (y[j] - b.y_last[p, j]) / (t_sample - b.s_last[p]) if has_last else 0.0
        b.a_last[p, j] = (v - b.v_last[p, j]) / (t_sample - b.s_last[p]) if has_last else 0.0
        b.v_last[p, j] = v
        b.y_last[p, j] = y[j]
    age = age_of(cmds, applied, t_sample)
    if age >= 0.0:
        b.applied_last[p] = applied
        b.command_delay[p] = age
    now = b.t[p]
    b.s_last[p] = t_sample
    if b.model_based[p] != 0:
        for j in range(n):
            b.x[p, j] = y[j]
            b.x[p, n + j] = b.v_last[p, j]
        b.t[p] = t_sample
        _integrate(b, p, max(now, t_sample), model, cmds, f)
    else:
        _extrapolate(b, p, max(now, t_sample))
        b.t[p] = max(now, t_sample)
    return True


# -- the unit's row kernels (cloud_node.predictors.tick)


@kernel(internal=True)
def reset_row(b, p, t0, q0, qd0):
    n = q0.shape[0]
    b.x[p, :n] = q0
    b.x[p, n:] = qd0
    b.t[p] = t0
    b.s_last[p] = np.nan
    b.applied_last[p] = -1


@kernel(internal=True)
def advance_row(b, p, t, u, model, cmds, f):
    smith_advance(b, p, t, model, cmds, f)


@kernel(internal=True)
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    return smith_correct(b, p, t_sample, y, applied, model, cmds, f)


class SmithPredictor(BuiltinPredictor):
    """Age-aware forward prediction from the newest sample: model-free ``constant_velocity`` or
    ``constant_acceleration`` extrapolation, or the cloud's model integrated under the torques the robot applied."""

    def __init__(self, name, dof, model=None, extrapolation="constant_velocity", integration_dt=1e-3,
                 history_s=5.0, capacity=None):
        if extrapolation not in ("constant_velocity", "constant_acceleration"):
            raise ValueError(f"extrapolation: expected 'constant_velocity' or 'constant_acceleration', "
                             f"got {extrapolation!r}")
        cap = capacity or state.history_capacity(history_s, integration_dt)
        super().__init__(name, dof, new_state(1, dof), model, integration_dt, cap)
        self.bank.extrapolation[0] = CONSTANT_ACCELERATION if extrapolation == "constant_acceleration" \
            else CONSTANT_VELOCITY
