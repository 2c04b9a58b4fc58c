"""What a cloud tick does to its predictor units: kernels over the tuple of the states of the kinds it uses.

A unit (a module of this package: pid, high_gain, delayed, smith, kalman) defines ``State`` and three row
kernels with the signatures of ``reset_row``, ``advance_row`` and ``correct_row`` below; these dispatch on the
class of the state to the module that defines it, so a loop over a cloud's ``units`` compiles the kernels of
the kinds in it and of no other.  ``predict`` is a tick's work on all of them, the one call the cloud node
makes per tick and the one the compiled rollout makes from its loop.  Rows whose predictor's ``active`` flag
is 0 (retired shadows) are left as they are.

Compile cost grows with the functions that take a unit's state (tens of arrays each): a unit's row kernels
are compiled once each (their own helpers inlined into them), ``predict`` once for the cloud's units, and the
rollout links it.  numba unrolls a loop over a tuple of mixed types (``unrolled``) only in a function compiled
on its own, so ``predict`` is not inlined into its callers.
"""

from __future__ import annotations

import sys

import numpy as np

from cloud_node.command_log import CommandLog
from cloud_node.model import CloudModel
from delaylab.core.kernels import dispatch, kernel, unrolled


def _unit(cls):
    return sys.modules[cls.__module__]


@dispatch
def reset_row(b, p, t0, q0, qd0):
    """Row p starts from the guess (q0, qd0) at t0, with no measurement seen."""
    return _unit(b).reset_row


@dispatch
def advance_row(b, p, t, u, model, cmds, f):
    """Row p carried to t: under the torque last sent, u (integrating predictors), or the torques the robot
    applied (Smith, model-based Kalman); ``f`` is scratch of n floats."""
    return _unit(b).advance_row


@dispatch
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    """Row p corrected by y = q(t_sample), taken while command ``applied`` was in force (-1: none): True when it
    could use it.  x_s, c_s (2n floats) and f (n) are scratch."""
    return _unit(b).correct_row


@kernel
def predict(units, active, now, u, fresh, restart, t_sample, y, applied, model_, cmds_, x):
    """A cloud tick's work on its built-in predictors, in one call (the cloud node's and the rollout's).

    Every active row is carried to ``now`` under the torque last sent, u; with a ``fresh`` measurement
    y = q(t_sample) (taken while command ``applied`` was in force), every row is first started from it when
    ``restart`` (the cloud's first measurement, or one after a gap: measurements_resume: q_hat = y, qd_hat = 0 at
    its sample time, then advanced to now with zero torque), then every active row is corrected by it (a
    measurement a row cannot use is counted stale).  x[i] is then built-in predictor i's [q_hat; qd_hat].
    ``model_`` and ``cmds_`` are the cloud's model and command log as plain tuples.

    ``restart`` with no ``fresh`` measurement is the cloud's start (CloudNode.start): every row starts at
    ``now`` from its guess, x[i] = [q_hat0; qd_hat0] on entry, and nothing else happens.  (It is this call
    rather than a kernel of its own so that a cloud compiles no more than its ticks need.)
    """
    model, cmds = CloudModel(*model_), CommandLog(*cmds_)
    n = u.shape[0]
    f, x_s, c_s = np.empty(n), np.empty(2 * n), np.empty(2 * n)
    if restart and not fresh:
        for b in unrolled(units):
            for p in range(b.index.shape[0]):
                guess = x[b.index[p]].copy()
                reset_row(b, p, now, guess[:n].copy(), guess[n:].copy())
                x[b.index[p]] = b.x[p]
        return
    for b in unrolled(units):
        for p in range(b.index.shape[0]):
            if active[b.index[p]] != 0:
                advance_row(b, p, now, u, model, cmds, f)
    if fresh:
        if restart:  # every row, retired or not, as a cloud that joins a running robot starts
            zero = np.zeros(n)
            for b in unrolled(units):
                for p in range(b.index.shape[0]):
                    reset_row(b, p, t_sample, y, zero)
                    advance_row(b, p, now, zero, model, cmds, f)
        for b in unrolled(units):
            for p in range(b.index.shape[0]):
                if active[b.index[p]] != 0:
                    if correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
                        b.s_last[p] = t_sample
                    else:
                        b.stale[p] += 1
    for b in unrolled(units):
        for p in range(b.index.shape[0]):
            x[b.index[p]] = b.x[p]


@kernel
def measurements_resume(held_t, t_sample, gap_s):
    """Whether the new measurement (sample time ``t_sample``) follows the held one (``held_t``; NaN: none) by more
    than ``gap_s`` (cloud.resync_gap_s; inf, never, by default).

    The paper's samples come continuously, with a bounded delay.  Across a longer gap the robot may have
    gone safe (an outage, a restart), so the predictions integrated torques it never applied, and the PID
    predictor's sample-time integrals take one step across the whole gap: after outages of 4-5 s it
    diverged in 4 of 8 lockstep runs of paper.yaml.  With a gap set, the cloud then starts its predictors
    from the new measurement, as one that joins a running robot does (predict's ``restart``); on networks whose
    gaps are not outages that costs accuracy (docs/FINDINGS.md).
    """
    return t_sample - held_t > gap_s


# -- entries for a predictor on its own (BuiltinPredictor), called through delaylab.core.kernels.Entry: the
# command log and the model as plain tuples, rebuilt here


@kernel
def reset_entry(b, p, t0, q0, qd0):
    reset_row(b, p, t0, q0, qd0)


@kernel
def advance_row_entry(b, p, t, u, model, cmds):
    advance_row(b, p, t, u, CloudModel(*model), CommandLog(*cmds), np.empty(u.shape[0]))


@kernel
def correct_row_entry(b, p, t_sample, y, applied, model, cmds):
    m = 2 * y.shape[0]
    if correct_row(b, p, t_sample, y, applied, CloudModel(*model), CommandLog(*cmds), np.empty(m), np.empty(m),
                   np.empty(y.shape[0])):
        b.s_last[p] = t_sample
    else:
        b.stale[p] += 1
