"""The predictor's own past predictions and corrections (Remark 2), kernels on row p of an integrating
predictor's state (pid, high_gain).

Entry j holds a tick time t_j and the prediction at t_j.  A correction is stored only when it changes: each
applies from the tick at which it was set until the next (zero-order hold).  When the buffer is full, entries
older than ``horizon_s`` behind the newest are dropped (the one at the horizon's edge is kept, so that a
lookup exactly ``horizon_s`` back still interpolates); a history of ticks faster than its capacity allows
drops its oldest half.
"""

from __future__ import annotations

import numpy as np

from delaylab.core.kernels import kernel

# The fields of an integrating predictor's state that hold the held correction and the past, as ``fields``
# makes them:
#   c (P, 2n): the held correction [c1; c2] of (11)-(12): q_hat' = qd_hat + c1, qd_hat' = f + c2
#   horizon_s (P,): how far back the history must reach [s]
#   hist_n (P,) int64, hist_t (P, cap), hist_x (P, cap, 2n): tick times, increasing, and the prediction at each
#   corr_n (P,) int64, corr_t (P, cap), corr (P, cap, 2n): tick times at which the correction changed, and the
#   correction set then, held until the next
FIELDS = ("c", "horizon_s", "hist_n", "hist_t", "hist_x", "corr_n", "corr_t", "corr")


def fields(rows: int, dof: int, capacity: int) -> dict:
    """The correction and history fields of ``rows`` predictors of ``dof`` joints, ``capacity`` entries each."""
    P, n, cap = int(rows), int(dof), int(capacity)
    if cap < 4:
        raise ValueError(f"history capacity: at least 4 entries, got {cap}")
    return dict(c=np.zeros((P, 2 * n)), horizon_s=np.full(P, 5.0), hist_n=np.zeros(P, dtype=np.int64),
                hist_t=np.zeros((P, cap)), hist_x=np.zeros((P, cap, 2 * n)), corr_n=np.zeros(P, dtype=np.int64),
                corr_t=np.zeros((P, cap)), corr=np.zeros((P, cap, 2 * n)))


@kernel(inline=True)
def _bisect_right(times, p, size, t):
    """bisect.bisect_right over times[p, :size] (increasing)."""
    lo, hi = 0, size
    while lo < hi:
        mid = (lo + hi) // 2
        if t < times[p, mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@kernel(inline=True)
def history_clear(b, p):
    b.hist_n[p] = 0
    b.corr_n[p] = 0


@kernel(inline=True)
def _compact(b, p, t):
    """Make room in a full history before an entry at t; the number of entries kept."""
    L = b.hist_n[p]
    keep_from = _bisect_right(b.hist_t, p, L, t - b.horizon_s[p]) - 1
    if keep_from <= 0:
        keep_from = L // 2
    n_keep = L - keep_from
    b.hist_t[p, :n_keep] = b.hist_t[p, keep_from:L].copy()
    b.hist_x[p, :n_keep] = b.hist_x[p, keep_from:L].copy()
    b.hist_n[p] = n_keep
    # The correction in force at the oldest kept entry, and every later one.
    m = b.corr_n[p]
    in_force = _bisect_right(b.corr_t, p, m, b.hist_t[p, 0]) - 1
    if in_force > 0:
        b.corr_t[p, : m - in_force] = b.corr_t[p, in_force:m].copy()
        b.corr[p, : m - in_force] = b.corr[p, in_force:m].copy()
        b.corr_n[p] = m - in_force
    return n_keep


@kernel(inline=True)
def history_push(b, p, t):
    """A new newest entry holding the row's current prediction x at t."""
    L = b.hist_n[p]
    if L == b.hist_t.shape[1]:
        L = _compact(b, p, t)
    b.hist_t[p, L] = t
    for k in range(b.x.shape[1]):
        b.hist_x[p, L, k] = b.x[p, k]
    b.hist_n[p] = L + 1


@kernel(inline=True)
def history_set_correction(b, p):
    """The row's current correction c applies from the newest entry's time on."""
    t = b.hist_t[p, b.hist_n[p] - 1]
    m = b.corr_n[p]
    if m > 0 and b.corr_t[p, m - 1] == t:
        b.corr[p, m - 1] = b.c[p]
        return
    if m == b.corr_t.shape[1]:
        keep = m // 2  # more corrections than entries can only follow resets: keep the newer half
        b.corr_t[p, :keep] = b.corr_t[p, m - keep:m].copy()
        b.corr[p, :keep] = b.corr[p, m - keep:m].copy()
        m = keep
    b.corr_t[p, m] = t
    b.corr[p, m] = b.c[p]
    b.corr_n[p] = m + 1


@kernel(inline=True)
def history_lookup(b, p, t, x_s, c_s):
    """x(t) linearly interpolated into x_s, the correction in force at t into c_s.

    Returns -1 when t is not covered (before the oldest entry), 1 when t falls on or after the newest entry
    (x_s is the newest prediction), else 0.
    """
    L = b.hist_n[p]
    i = _bisect_right(b.hist_t, p, L, t) - 1
    if i < 0:
        return -1
    j = _bisect_right(b.corr_t, p, b.corr_n[p], t) - 1
    for k in range(c_s.shape[0]):
        c_s[k] = b.corr[p, j, k] if j >= 0 else 0.0
    if i == L - 1:
        for k in range(x_s.shape[0]):
            x_s[k] = b.hist_x[p, i, k]
        return 1
    t0, t1 = b.hist_t[p, i], b.hist_t[p, i + 1]
    w = (t - t0) / (t1 - t0)
    for k in range(x_s.shape[0]):
        a = b.hist_x[p, i, k]
        x_s[k] = a + w * (b.hist_x[p, i + 1, k] - a)
    return 0
