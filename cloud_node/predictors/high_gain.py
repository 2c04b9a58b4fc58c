"""The high-gain predictor the paper compares against, eq. (85).

x_hat' = f(x_hat, u) + K' (x(t - tau) - x_hat(t - tau)).

``FULL_STATE`` (the default): (85) read literally with x = [q; qd] the full state of Section 2, so both
channels get gain K': c1 = K' (y - q_hat(s)), c2 = K' (v_y - qd_hat(s)), where v_y is the backward difference
of the delayed positions (positions are all that is measured).  Each channel is then a first-order loop with
gain K' and delay tau, which loses stability at K' tau = pi/2 under a constant delay.

``POSITION``: the textbook high-gain observer reading: only the position error is injected, with gains
(2K', K'^2), placing both delay-free error poles at -K'.
"""

from __future__ import annotations

import numpy as np

from cloud_node.predictors import history, state
from cloud_node.predictors.builtin import BuiltinPredictor, per_joint
from cloud_node.predictors.history import history_lookup, history_set_correction
from cloud_node.predictors.integrate import advance, reset_integrator
from delaylab.core.kernels import kernel

FULL_STATE, POSITION = 0, 1  # the readings of (85) (State.injection)


State = state.unit_state(
    __name__,  # the fields of every unit (cloud_node.predictors.state.COMMON), then:
    *history.FIELDS,  # the correction and the past (cloud_node.predictors.history)
    "injection",  # (P,) int64: FULL_STATE or POSITION
    "K_prime",  # (P, n) K' of (85)
    "y_last",  # (P, n) the last measurement used (for its backward difference)
)


def new_state(rows: int, dof: int, capacity: int) -> State:
    P, n = int(rows), int(dof)
    return State(**state.common(P, n), **history.fields(P, n, capacity), injection=state.zeros(P, dtype=np.int64),
                 K_prime=state.zeros(P, n), y_last=state.zeros(P, n))


@kernel(inline=True)
def high_gain_correct(b, p, t_sample, y, x_s, found):
    """Row p's correction from y = q(t_sample), x_s its prediction at t_sample; False when unusable."""
    has_last = not np.isnan(b.s_last[p])
    if found < 0 or (has_last and t_sample <= b.s_last[p]):
        return False
    n = y.shape[0]
    for j in range(n):
        k = b.K_prime[p, j]
        e1 = y[j] - x_s[j]
        if b.injection[p] == POSITION:
            b.c[p, j] = 2.0 * k * e1
            b.c[p, n + j] = k * k * e1
        else:
            b.c[p, j] = k * e1
            if has_last:
                v = (y[j] - b.y_last[p, j]) / (t_sample - b.s_last[p])
                b.c[p, n + j] = k * (v - x_s[n + j])
    b.y_last[p] = y
    return True


# -- the unit's row kernels (cloud_node.predictors.tick)


@kernel(internal=True)
def reset_row(b, p, t0, q0, qd0):
    reset_integrator(b, p, t0, q0, qd0)


@kernel(internal=True)
def advance_row(b, p, t, u, model, cmds, f):
    advance(b, p, t, u, model, f)


@kernel(internal=True)
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    found = history_lookup(b, p, t_sample, x_s, c_s)
    ok = high_gain_correct(b, p, t_sample, y, x_s, found)
    if ok:
        history_set_correction(b, p)
    return ok


class HighGainPredictor(BuiltinPredictor):
    """The high-gain predictor of eq. (85), read as ``full_state`` or ``position`` injection."""

    def __init__(self, name, dof, K_prime, injection="full_state", model=None, integration_dt=1e-3,
                 history_s=5.0, capacity=None):
        if injection not in ("full_state", "position"):
            raise ValueError(f"injection: expected 'full_state' or 'position', got {injection!r}")
        cap = capacity or state.history_capacity(history_s, integration_dt)
        super().__init__(name, dof, new_state(1, dof, cap), model, integration_dt, cap)
        self.injection = injection
        b = self.bank
        b.horizon_s[0] = float(history_s)
        b.K_prime[0] = per_joint(K_prime, self.dof, "K_prime")
        b.injection[0] = POSITION if injection == "position" else FULL_STATE
