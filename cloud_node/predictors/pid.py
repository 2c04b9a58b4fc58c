"""The paper's predictor, eqs. (11)-(17): a PID on the delayed prediction error.

Discretisation (the paper is continuous-time): everything inside phi is evaluated on the *sample-time* axis,
at the sample time s of each delivered measurement, because only e1(s) = y - x_hat1(s) is computable
(Remark 2):

* e1(s) from the stored prediction x_hat1(s) (linear interpolation between ticks);
* e2(s) = de1/ds + alpha e1(s) (10), de1/ds a backward difference of e1 over consecutive delivered samples;
* the integrals of e2, Sgn(eta) (14) and e_phi (13), and the filter (17), advance by the sample-time step ds
  with the rectangle rule (e2 at s; Sgn(eta) and e_phi from the previous sample, so phi(s) stays explicit);
* e_phi(s) = phi(s - tau(s)) - phi(s) (15): phi(s - tau(s)) is the correction this predictor was applying at
  time s, read from its own history.  When s is the current tick (no delay) that is phi(s) itself: e_phi = 0.

The correction applied from now until the next measurement is phi(s) (12): x_hat2' = f + phi(t - tau(t)).
The last term of (13) is read as K * integral of e_phi(theta) dtheta, consistent with (15) and (19).
K = Ka + Kb enters only as the sum; the split matters only for the conditions of Theorem 1.
"""

from __future__ import annotations

import numpy as np

from cloud_node.predictors import history, state
from cloud_node.predictors.builtin import BuiltinPredictor, per_joint
from cloud_node.predictors.history import history_lookup, history_set_correction
from cloud_node.predictors.integrate import advance, reset_integrator
from delaylab.core.kernels import kernel


State = state.unit_state(
    __name__,  # the fields of every unit (cloud_node.predictors.state.COMMON), then:
    *history.FIELDS,  # the correction and the past (cloud_node.predictors.history)
    "alpha",  # (P,) e2 = e1' + alpha e1 (10)
    "beta",  # (P,) integral weight in (13) and filter pole in (17)
    "K",  # (P, n) K = Ka + Kb of (13)
    "K0",  # (P, n) gain of the Sgn compensation Pi (13)-(14)
    "e1_last",  # (P, n) e1 at the last measurement's sample time
    "integral",  # (P, n) beta * int e2 + int e_phi: the two integrals of (13) over K
    "Pi",  # (P, n) Pi of (14)
    "ephi",  # (P, n) e_phi of (15)
    "ephi_f",  # (P, n) its filtered version (17)
    "eta",  # (P, n) eta of (16)
)


def new_state(rows: int, dof: int, capacity: int) -> State:
    P, n = int(rows), int(dof)
    own = {f: state.zeros(P) for f in ("alpha", "beta")}
    own.update({f: state.zeros(P, n) for f in ("K", "K0", "e1_last", "integral", "Pi", "ephi", "ephi_f", "eta")})
    return State(**state.common(P, n), **history.fields(P, n, capacity), **own)


@kernel
def _sign(v):
    """np.sign of a float: -1, 0 or 1 (a signed zero and NaN are returned as they are)."""
    return 1.0 if v > 0.0 else -1.0 if v < 0.0 else v


@kernel(inline=True)
def pid_correct(b, p, t_sample, y, x_s, c_s, found):
    """Row p's correction from y = q(t_sample); x_s, c_s: its prediction and correction at t_sample (``found``
    as history_lookup returns).  Returns False when the measurement cannot be used."""
    first = np.isnan(b.s_last[p])
    ds = 0.0 if first else t_sample - b.s_last[p]
    if found < 0 or (not first and ds <= 0.0):
        return False
    n = y.shape[0]
    alpha, beta = b.alpha[p], b.beta[p]
    for j in range(n):
        e1 = y[j] - x_s[j]
        if first:
            e2 = alpha * e1
        else:
            e2 = (e1 - b.e1_last[p, j]) / ds + alpha * e1
            b.integral[p, j] += ds * (beta * e2 + b.ephi[p, j])
            b.Pi[p, j] += ds * _sign(b.eta[p, j])
        phi = b.K[p, j] * (e2 + b.integral[p, j]) + b.K0[p, j] * b.Pi[p, j]
        b.ephi[p, j] = 0.0 if found == 1 else c_s[n + j] - phi
        if ds > 0.0:
            b.ephi_f[p, j] += ds * (b.ephi[p, j] - beta * b.ephi_f[p, j])
        b.eta[p, j] = e2 + b.ephi_f[p, j]
        b.e1_last[p, j] = e1
        b.c[p, n + j] = phi
    return True


@kernel(inline=True)
def pid_reset(b, p):
    """Forget every measurement: the PID's integrals and filters back to zero."""
    b.e1_last[p] = 0.0
    b.integral[p] = 0.0
    b.Pi[p] = 0.0
    b.ephi[p] = 0.0
    b.ephi_f[p] = 0.0
    b.eta[p] = 0.0


# -- the unit's row kernels (cloud_node.predictors.tick)


@kernel(internal=True)
def reset_row(b, p, t0, q0, qd0):
    reset_integrator(b, p, t0, q0, qd0)
    pid_reset(b, p)


@kernel(internal=True)
def advance_row(b, p, t, u, model, cmds, f):
    advance(b, p, t, u, model, f)


@kernel(internal=True)
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    found = history_lookup(b, p, t_sample, x_s, c_s)
    ok = pid_correct(b, p, t_sample, y, x_s, c_s, found)
    if ok:
        history_set_correction(b, p)
    return ok


class PidPredictor(BuiltinPredictor):
    """The paper's predictor, eqs. (11)-(17).  ``model=None`` is the paper's simulation (f = 0); a model gives
    f = M^-1(x_hat1) (-C x_hat2 + u) (eq. 5)."""

    def __init__(self, name, dof, K, K0, alpha, beta, model=None, integration_dt=1e-3, history_s=5.0,
                 capacity=None):
        cap = capacity or state.history_capacity(history_s, integration_dt)
        super().__init__(name, dof, new_state(1, dof, cap), model, integration_dt, cap)
        b = self.bank
        b.horizon_s[0] = float(history_s)
        b.K[0], b.K0[0] = per_joint(K, self.dof, "K"), per_joint(K0, self.dof, "K0")
        b.alpha[0], b.beta[0] = float(alpha), float(beta)
