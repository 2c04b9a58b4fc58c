"""A Kalman filter that fuses each delayed measurement at its own sample time, out-of-sequence ones included.

Models (both driven by white noise of spectral density ``process_noise``, ``kf_qc``; a position measured with
standard deviation ``measurement_noise``, R = r^2 per joint):

* ``model_free``: constant acceleration per joint, state [q, qd, qdd], one independent 3-state filter per
  joint: F(h) = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]] driven by white jerk, Q(h) its exact discretisation,
  qc [[h^5/20, h^4/8, h^3/6], [h^4/8, h^3/3, h^2/2], [h^3/6, h^2/2, h]].  Exact for any step: one step per span,
  ``integration_dt`` is not used.
* ``model_based``: state [q, qd] (2n), q'' = f(q, qd, u) of the cloud's model (eq. 5) plus white acceleration
  noise: an extended Kalman filter.  The mean is integrated as the other predictors integrate it
  (semi-implicit Euler, qd += f h, q += qd h, equal sub-steps <= ``integration_dt``); the covariance by the
  Jacobian of that step, Phi = [[I + h^2 A, h (I + h B)], [h A, I + h B]] with A = df/dq, B = df/dqd at the
  step's start: written out for the two-link arm (``two_link_jacobian``, one evaluation of the model where
  central differences take 4n + 1), by central differences for any other model (``fd_jacobian``), plus
  qc [[h^3/3, h^2/2], [h^2/2, h]] per joint (the exact discretisation of white acceleration on a double
  integrator).  u is the torque the robot applied, taken as the Smith predictor takes
  it (cloud_node.predictors.smith): from the command log, each command acting from its send time plus the
  command delay estimated at the newest sample (``applied``: the command the robot reported in force then),
  over the kept past too when the filter runs again (and 0 before any measurement reported one).
  The command of a sub-step is the one in force at its midpoint: the estimated switch of the reported command
  falls on the newest sample time itself, and a sub-step starting there must not depend on a rounding.

Updates are scalar, joint by joint (R is diagonal): with c = P[:, j], S = c_j + R, k = c / S, the covariance
becomes P - k c', except that the row and column of the joint measured are computed as c R / S: the same numbers
without the cancellation of c_j - c_j^2 / S, which loses every digit of R / c_j under a wide prior (a radian
against 1e-4 rad: eight of them).  Covariances are kept exactly symmetric (upper triangle computed, mirrored).

Initial state: the reset's (q_hat0, qd_hat0) and zero acceleration, with a diagonal covariance of standard
deviations ``kf_std0`` (by default ``INITIAL_STD``: 1 rad, 10 rad/s, 100 rad/s^2): far wider than any
measurement's noise, so the first measurements, not the guess, set the estimate.

The past (Remark 2, here for a filter): the row keeps the states and covariances at its tick times (the
newest is the filter's current one, at the row's time t) and the measurements fused, sorted by sample time.
Kept state i includes every kept measurement with a sample time <= t_i.  A measurement y = q(s):

* older than the oldest kept state, or than ``history_s`` behind t, is stale (not used, counted);
* a second measurement at a sample time already kept is a duplicate: stale too;
* s >= the newest kept time: the current state is propagated to s and updated; s newer than t makes s the
  row's time (a new newest state at s);
* otherwise, from the newest kept state at or before s, the filter is run again to now through every later
  kept time, fusing each kept measurement (this one included) at its sample time: every later kept state is
  rewritten, so a late measurement leaves the filter where it would be had it come in order.

``advance`` propagates the current state to the tick time and keeps it.  The past holds kcap entries; when
full, entries older than ``history_s`` before the new one are dropped (or the oldest half, for ticks faster
than the capacity allows), and with them the measurements older than the oldest state kept.
"""

from __future__ import annotations

import math
import numpy as np

from cloud_node.command_log import age_of, command_in_force
from cloud_node.model import TWO_LINK_ARM, forward_dynamics, two_link_inertia
from cloud_node.predictors import state
from cloud_node.predictors.builtin import BuiltinPredictor
from delaylab.core.kernels import kernel

INITIAL_STD = (1.0, 10.0, 100.0)  # default initial standard deviations of q, qd, qdd [rad, rad/s, rad/s^2]
FD_STEP = 6e-6  # relative step of the central differences (about the cube root of the machine epsilon)


State = state.unit_state(
    __name__,  # the fields of every unit (cloud_node.predictors.state.COMMON), then:
    "horizon_s",  # (P,) how far back measurements are fused (history_s) [s]
    "applied_last",  # (P,) int64: the command in force at the newest sample (-1: none)
    "command_delay",  # (P,) the command channel's delay as estimated from it [s]
    # The past: kcap entries; the newest kept state is the filter's state at t.
    "kf_qc",  # (P,) spectral density of the white jerk (model-free) or acceleration (model-based) noise
    "kf_r2",  # (P,) variance of a position measurement [rad^2]
    "kf_std0",  # (P, 3) initial standard deviations of q, qd, qdd [rad, rad/s, rad/s^2]
    "kf_newest",  # (P,) the newest sample time fused [s]; NaN: none yet
    "kf_n",  # (P,) int64: kept states in kf_t, kf_z, kf_P
    "kf_t",  # (P, kcap) their times (tick times, and sample times newer than the row's), increasing
    "kf_z",  # (P, kcap, 3n) the state: [q; qd; qdd] (model-free) or [q; qd; unused] (model-based)
    "kf_P",  # (P, kcap, kcov) its covariance, flat: n 3x3 blocks (model-free) or one 2n x 2n (model-based)
    "kf_m",  # (P,) int64: kept measurements in kf_s, kf_y
    "kf_s",  # (P, kcap) their sample times, increasing
    "kf_y",  # (P, kcap, n) the positions measured
)


def covariance_size(dof: int) -> int:
    """Floats of one flat covariance: n blocks of 3x3 (model-free) or one 2n x 2n (model-based)."""
    return max(9 * int(dof), 4 * int(dof) ** 2)


def new_state(rows: int, dof: int, capacity: int) -> State:
    P, n, kcap = int(rows), int(dof), int(capacity)
    if kcap < 4:
        raise ValueError(f"Kalman capacity: at least 4 entries, got {kcap}")
    z = state.zeros
    return State(**state.common(P, n), horizon_s=np.full(P, 2.0), applied_last=np.full(P, -1, dtype=np.int64),
                 command_delay=z(P), kf_qc=z(P), kf_r2=z(P), kf_std0=z(P, 3), kf_newest=np.full(P, np.nan),
                 kf_n=z(P, dtype=np.int64), kf_t=z(P, kcap), kf_z=z(P, kcap, 3 * n),
                 kf_P=z(P, kcap, covariance_size(n)), kf_m=z(P, dtype=np.int64), kf_s=z(P, kcap), kf_y=z(P, kcap, n))


@kernel
def _bisect_right(a, size, t):
    """bisect.bisect_right over a[:size] (increasing)."""
    lo, hi = 0, size
    while lo < hi:
        mid = (lo + hi) // 2
        if t < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@kernel
def _bisect_left(a, size, t):
    """bisect.bisect_left over a[:size] (increasing)."""
    lo, hi = 0, size
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < t:
            lo = mid + 1
        else:
            hi = mid
    return lo


# -- the model-free filter: n independent constant-acceleration filters, covariance blocks P[9j:9j+9]


@kernel(inline=True)
def free_predict(z, P, n, h, qc):
    """z = [q; qd; qdd] and its covariance carried over h: z = F z, P = F P F' + Q (exact)."""
    h2 = 0.5 * h * h
    h3, h4, h5 = h2 * h / 3.0, h2 * h2 / 2.0, h2 * h2 * h / 5.0  # h^3/6, h^4/8, h^5/20
    for j in range(n):
        z[j] += h * z[n + j] + h2 * z[2 * n + j]
        z[n + j] += h * z[2 * n + j]
        o = 9 * j
        p00, p01, p02, p11, p12, p22 = P[o], P[o + 1], P[o + 2], P[o + 4], P[o + 5], P[o + 8]
        # M = F P (rows of F: [1, h, h2], [0, 1, h], [0, 0, 1])
        m00, m01, m02 = p00 + h * p01 + h2 * p02, p01 + h * p11 + h2 * p12, p02 + h * p12 + h2 * p22
        m11, m12 = p11 + h * p12, p12 + h * p22
        # F P F' = M F', upper triangle (M's row 1 column 0: p01 + h p12; row 2: p02, p12, p22)
        a00 = m00 + h * m01 + h2 * m02 + qc * h5
        a01 = m01 + h * m02 + qc * h4
        a02 = m02 + qc * h3
        a11 = m11 + h * m12 + qc * h3 * 2.0  # h^3/3
        a12 = m12 + qc * h2
        a22 = p22 + qc * h
        P[o], P[o + 1], P[o + 2], P[o + 4], P[o + 5], P[o + 8] = a00, a01, a02, a11, a12, a22
        P[o + 3], P[o + 6], P[o + 7] = a01, a02, a12


@kernel(inline=True)
def free_update(z, P, n, y, r2):
    """Each joint's filter updated by its position y[j] (H = [1, 0, 0], R = r2)."""
    for j in range(n):
        o = 9 * j
        S = P[o] + r2
        g = r2 / S
        k0, k1, k2 = P[o] / S, P[o + 3] / S, P[o + 6] / S
        e = y[j] - z[j]
        z[j] += k0 * e
        z[n + j] += k1 * e
        z[2 * n + j] += k2 * e
        c1, c2 = P[o + 1], P[o + 2]  # P[0, 1], P[0, 2] (= P[1, 0], P[2, 0])
        a00, a01, a02 = P[o] * g, c1 * g, c2 * g
        a11, a12, a22 = P[o + 4] - k1 * c1, P[o + 5] - k1 * c2, P[o + 8] - k2 * c2
        P[o], P[o + 1], P[o + 2], P[o + 4], P[o + 5], P[o + 8] = a00, a01, a02, a11, a12, a22
        P[o + 3], P[o + 6], P[o + 7] = a01, a02, a12


# -- the model-based filter: state [q; qd] (2n), covariance P[:4n^2], row-major 2n x 2n


@kernel
def two_link_jacobian(params, q, qd, f, J):
    """J = df/d[q; qd] of the two-link arm's f = M(q)^-1 (u - C(q, qd) qd) (Section 5, cloud_node.model), given f
    there: column k is M^-1 (db/dx_k - dM/dx_k f), b = u - C qd.  M and C depend on q[1] only."""
    m2, l1, l2 = params[1], params[2], params[3]
    m11, m12, m22 = two_link_inertia(params, q[1])
    det = m11 * m22 - m12 * m12
    a = l1 * l2 * m2
    hs, hc = a * math.sin(q[1]), a * math.cos(q[1])
    # C qd = [-hs (2 qd0 qd1 + qd1^2), hs qd0^2]; dM/dq1 = [[-2 hs, -hs], [-hs, 0]].  (r0, r1) = db/dx_k - dM/dx_k f
    for k in range(4):
        if k == 0:  # q0
            r0, r1 = 0.0, 0.0
        elif k == 1:  # q1
            r0 = hc * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]) + 2.0 * hs * f[0] + hs * f[1]
            r1 = -hc * qd[0] * qd[0] + hs * f[0]
        elif k == 2:  # qd0
            r0, r1 = 2.0 * hs * qd[1], -2.0 * hs * qd[0]
        else:  # qd1
            r0, r1 = 2.0 * hs * (qd[0] + qd[1]), 0.0
        J[k] = (m22 * r0 - m12 * r1) / det
        J[4 + k] = (m11 * r1 - m12 * r0) / det


@kernel
def fd_jacobian(model, z, n, u, J, w):
    """J = df/d[q; qd] by central differences (step FD_STEP max(1, |x_k|)): for a model without its own Jacobian.

    ``w``: scratch of 4n floats.
    """
    m = 2 * n
    fp, fm, xx = w[:n], w[n:2 * n], w[2 * n:2 * n + m]
    for k in range(m):
        for i in range(m):
            xx[i] = z[i]
        base = xx[k]
        step = FD_STEP * max(1.0, abs(base))
        xx[k] = base + step
        hi = xx[k]
        forward_dynamics(model, xx[:n], xx[n:m], u, fp)
        xx[k] = base - step
        lo = xx[k]
        forward_dynamics(model, xx[:n], xx[n:m], u, fm)
        for i in range(n):
            J[i * m + k] = (fp[i] - fm[i]) / (hi - lo)


@kernel
def ekf_step(z, P, n, h, qc, model, u, w):
    """One semi-implicit Euler step of [q; qd] under u, and its covariance: P = Phi P Phi' + Q.

    ``w``: scratch of at least 5n + 10n^2 floats.
    """
    m = 2 * n
    f0 = w[:n]
    J = w[n:n + n * m]  # J[i * m + k] = df_i/dx_k, x = [q; qd]
    Phi = w[n + n * m:n + n * m + m * m]
    M = w[n + n * m + m * m:n + n * m + 2 * m * m]
    forward_dynamics(model, z[:n], z[n:m], u, f0)
    if model.kind == TWO_LINK_ARM:
        two_link_jacobian(model.params, z[:n], z[n:m], f0, J)
    else:
        fd_jacobian(model, z, n, u, J, w[n + n * m + 2 * m * m:])
    # Phi = [[I + h^2 A, h (I + h B)], [h A, I + h B]]
    for i in range(n):
        for k in range(n):
            a, b = J[i * m + k], J[i * m + n + k]
            eye = 1.0 if i == k else 0.0
            Phi[i * m + k] = eye + h * h * a
            Phi[i * m + n + k] = h * (eye + h * b)
            Phi[(n + i) * m + k] = h * a
            Phi[(n + i) * m + n + k] = eye + h * b
    # the mean
    for i in range(n):
        z[n + i] += f0[i] * h
        z[i] += z[n + i] * h
    # M = Phi P, then P = M Phi' (upper triangle, mirrored) + Q
    for i in range(m):
        for k in range(m):
            s = 0.0
            for j in range(m):
                s += Phi[i * m + j] * P[j * m + k]
            M[i * m + k] = s
    for i in range(m):
        for k in range(i, m):
            s = 0.0
            for j in range(m):
                s += M[i * m + j] * Phi[k * m + j]
            P[i * m + k] = s
    for j in range(n):
        P[j * m + j] += qc * h * h * h / 3.0
        P[j * m + n + j] += qc * h * h / 2.0
        P[(n + j) * m + n + j] += qc * h
    for i in range(m):
        for k in range(i + 1, m):
            P[k * m + i] = P[i * m + k]


@kernel(inline=True)
def ekf_update(z, P, n, y, r2, c):
    """[q; qd] and its covariance updated by the positions y (H = [I, 0], R = r2 I), joint by joint.

    ``c``: scratch of 2n floats.
    """
    m = 2 * n
    for j in range(n):
        S = P[j * m + j] + r2
        g = r2 / S
        e = y[j] - z[j]
        for i in range(m):
            c[i] = P[j * m + i]  # row j of P (= column j); the gain is c / S
        for i in range(m):
            z[i] += c[i] / S * e
        for i in range(m):
            ki = c[i] / S
            for k in range(i, m):
                if i == j:
                    P[i * m + k] = c[k] * g
                elif k == j:
                    P[i * m + k] = c[i] * g
                else:
                    P[i * m + k] -= ki * c[k]
        for i in range(m):
            for k in range(i + 1, m):
                P[k * m + i] = P[i * m + k]


@kernel
def scratch_size(n):
    """Floats of scratch ``propagate`` and ``update`` need for n joints (u, then ekf_step's)."""
    return 6 * n + 10 * n * n


@kernel(internal=True)  # called from several places in kalman_correct: compiled once, not inlined into each
def propagate(z, P, t0, t1, n, model_based, qc, idt, delay, model, cmds, w):
    """z, P carried from t0 to t1 (nothing when t1 <= t0); model-based under the commands in force (see above).

    ``w``: scratch of ``scratch_size(n)`` floats.
    """
    span = t1 - t0
    if span <= 0.0:
        return
    if model_based == 0:
        free_predict(z, P, n, span, qc)
        return
    steps = 1 if span <= idt * (1 + 1e-9) else int(math.ceil(span / idt - 1e-9))
    h = span / steps
    u = w[:n]
    cap = cmds.t.shape[0]
    for k in range(steps):
        j = command_in_force(cmds, 0, delay, t0 + (k + 0.5) * h)
        for i in range(n):
            u[i] = cmds.tau[j % cap, i] if j >= 0 else 0.0
        ekf_step(z, P, n, h, qc, model, u, w[n:])


@kernel(internal=True)  # called from several places in kalman_correct: compiled once, not inlined into each
def update(z, P, n, model_based, y, r2, w):
    """z, P updated by the positions y."""
    if model_based == 0:
        free_update(z, P, n, y, r2)
    else:
        ekf_update(z, P, n, y, r2, w)


# -- on a bank's row p: the kept past, reset, advance, correct


@kernel(inline=True)
def _load(b, p, i, z, P):
    """z, P = kept state i (element by element: numba's array assignment checks overlaps and may copy)."""
    for k in range(z.shape[0]):
        z[k] = b.kf_z[p, i, k]
    for k in range(P.shape[0]):
        P[k] = b.kf_P[p, i, k]


@kernel(inline=True)
def _store(b, p, i, z, P):
    """Kept state i = z, P."""
    for k in range(z.shape[0]):
        b.kf_z[p, i, k] = z[k]
    for k in range(P.shape[0]):
        b.kf_P[p, i, k] = P[k]


@kernel(inline=True)
def _scratch(b):
    """z, P and the scratch of propagate/update for the bank's rows, in one allocation."""
    n = b.x.shape[1] // 2
    nz, nP = b.kf_z.shape[2], b.kf_P.shape[2]
    buf = np.empty(nz + nP + scratch_size(n))
    return buf[:nz], buf[nz:nz + nP], buf[nz + nP:]


@kernel(inline=True)
def _drop_entries(b, p, k):
    """Forget the kept states before entry k, and the measurements older than the oldest state left."""
    if k > 0:
        L = b.kf_n[p]
        for i in range(k, L):
            b.kf_t[p, i - k] = b.kf_t[p, i]
            for j in range(b.kf_z.shape[2]):
                b.kf_z[p, i - k, j] = b.kf_z[p, i, j]
            for j in range(b.kf_P.shape[2]):
                b.kf_P[p, i - k, j] = b.kf_P[p, i, j]
        b.kf_n[p] = L - k
    m = b.kf_m[p]
    d = _bisect_left(b.kf_s[p], m, b.kf_t[p, 0])
    if d > 0:
        for i in range(d, m):
            b.kf_s[p, i - d] = b.kf_s[p, i]
            for j in range(b.kf_y.shape[2]):
                b.kf_y[p, i - d, j] = b.kf_y[p, i, j]
        b.kf_m[p] = m - d


@kernel(inline=True)
def _push(b, p, t):
    """A new newest kept time t (its state written by the caller); returns its index."""
    L = b.kf_n[p]
    if L == b.kf_t.shape[1]:
        keep = _bisect_right(b.kf_t[p], L, t - b.horizon_s[p]) - 1  # the entry at the horizon's edge stays
        _drop_entries(b, p, keep if keep > 0 else L // 2)
        L = b.kf_n[p]
    b.kf_t[p, L] = t
    b.kf_n[p] = L + 1
    return L


@kernel(inline=True)
def _publish(b, p):
    """x = [q; qd] of the newest kept state."""
    i = b.kf_n[p] - 1
    for k in range(b.x.shape[1]):
        b.x[p, k] = b.kf_z[p, i, k]


@kernel(inline=True)
def kalman_reset(b, p, t0, q0, qd0):
    """Row p at (q0, qd0), zero acceleration, at t0, with the initial covariance; no measurement kept."""
    n = q0.shape[0]
    b.t[p] = t0
    b.s_last[p] = np.nan
    b.kf_newest[p] = np.nan
    b.applied_last[p] = -1
    b.command_delay[p] = 0.0
    b.kf_n[p] = 1
    b.kf_m[p] = 0
    b.kf_t[p, 0] = t0
    z, P = b.kf_z[p, 0], b.kf_P[p, 0]
    z[:] = 0.0
    P[:] = 0.0
    v0, v1, v2 = b.kf_std0[p, 0] ** 2, b.kf_std0[p, 1] ** 2, b.kf_std0[p, 2] ** 2
    for j in range(n):
        z[j] = q0[j]
        z[n + j] = qd0[j]
        if b.model_based[p] == 0:
            P[9 * j], P[9 * j + 4], P[9 * j + 8] = v0, v1, v2
        else:
            P[j * 2 * n + j] = v0
            P[(n + j) * 2 * n + n + j] = v1
    _publish(b, p)


@kernel(inline=True)
def kalman_advance(b, p, t, model, cmds):
    """Row p's current state propagated to t and kept (nothing when t is not after the row's time, or before a
    reset)."""
    if t <= b.t[p] or b.kf_n[p] == 0:
        return
    n = b.x.shape[1] // 2
    z, P, w = _scratch(b)
    _load(b, p, b.kf_n[p] - 1, z, P)
    propagate(z, P, b.t[p], t, n, b.model_based[p], b.kf_qc[p], b.integration_dt[p], b.command_delay[p], model,
              cmds, w)
    _store(b, p, _push(b, p, t), z, P)
    b.t[p] = t
    _publish(b, p)


@kernel(inline=True)
def kalman_correct(b, p, s, y, applied, model, cmds):
    """Row p's filter given y = q(s), taken while command ``applied`` was in force (-1: not known), fused at s and
    carried to now; False when the measurement is stale (older than the kept past) or a duplicate."""
    n = y.shape[0]
    cap = b.kf_t.shape[1]
    if b.kf_m[p] == cap:  # more measurements than kept states (only a caller correcting between its ticks)
        _drop_entries(b, p, min(_bisect_right(b.kf_t[p], b.kf_n[p], b.kf_s[p, 0]), b.kf_n[p] - 1))
        if b.kf_m[p] == cap:
            return False
    L = b.kf_n[p]
    if L == 0 or s < b.kf_t[p, 0] or s < b.t[p] - b.horizon_s[p]:
        return False
    m = b.kf_m[p]
    at = _bisect_left(b.kf_s[p], m, s)
    if at < m and b.kf_s[p, at] == s:
        return False
    if np.isnan(b.kf_newest[p]) or s > b.kf_newest[p]:  # the newest sample: the command delay estimated from it
        b.kf_newest[p] = s
        age = age_of(cmds, applied, s)
        if age >= 0.0:
            b.applied_last[p] = applied
            b.command_delay[p] = age
    for i in range(m, at, -1):
        b.kf_s[p, i] = b.kf_s[p, i - 1]
        for j in range(n):
            b.kf_y[p, i, j] = b.kf_y[p, i - 1, j]
    b.kf_s[p, at] = s
    for j in range(n):
        b.kf_y[p, at, j] = y[j]
    m += 1
    b.kf_m[p] = m
    mb, qc, r2, idt, delay = b.model_based[p], b.kf_qc[p], b.kf_r2[p], b.integration_dt[p], b.command_delay[p]
    z, P, w = _scratch(b)
    newest = b.kf_t[p, L - 1]
    if s >= newest:  # in sequence with the kept past: propagate the current state to s, update
        _load(b, p, L - 1, z, P)
        propagate(z, P, newest, s, n, mb, qc, idt, delay, model, cmds, w)
        update(z, P, n, mb, y, r2, w)
        i = L - 1
        if s > newest:
            i = _push(b, p, s)
            b.t[p] = s
        _store(b, p, i, z, P)
    else:  # late: run the filter again from the newest kept state at or before s
        i = _bisect_right(b.kf_t[p], L, s) - 1
        tz = b.kf_t[p, i]
        _load(b, p, i, z, P)
        if tz == s:  # a measurement at a kept time: that state includes it from now on
            update(z, P, n, mb, y, r2, w)
            _store(b, p, i, z, P)
        k = _bisect_right(b.kf_s[p], m, tz)  # the first kept measurement after it
        for e in range(i + 1, L):
            te = b.kf_t[p, e]
            while k < m and b.kf_s[p, k] <= te:
                propagate(z, P, tz, b.kf_s[p, k], n, mb, qc, idt, delay, model, cmds, w)
                tz = b.kf_s[p, k]
                update(z, P, n, mb, b.kf_y[p, k], r2, w)
                k += 1
            propagate(z, P, tz, te, n, mb, qc, idt, delay, model, cmds, w)
            tz = te
            _store(b, p, e, z, P)
    _publish(b, p)
    return True


# -- the unit's row kernels (cloud_node.predictors.tick)


@kernel(internal=True)
def reset_row(b, p, t0, q0, qd0):
    kalman_reset(b, p, t0, q0, qd0)


@kernel(internal=True)
def advance_row(b, p, t, u, model, cmds, f):
    kalman_advance(b, p, t, model, cmds)


@kernel(internal=True)
def correct_row(b, p, t_sample, y, applied, model, cmds, x_s, c_s, f):
    return kalman_correct(b, p, t_sample, y, applied, model, cmds)


class KalmanPredictor(BuiltinPredictor):
    """A Kalman filter fusing each measurement at its own sample time, late ones by running again over its kept
    past: ``model=None`` a constant-acceleration model per joint, driven by white jerk; a model, an extended
    Kalman filter on q'' = f(q, qd, u) (eq. 5) driven by white acceleration.

    process_noise: the spectral density of that white noise [rad^2/s^5 or rad^2/s^3]; measurement_noise: the
    standard deviation of a position measurement [rad]; history_s: how far back measurements are fused
    (older ones are stale); capacity: states kept (by default enough for ``history_s`` at one per
    ``integration_dt``); initial_std: standard deviations of the initial q, qd, qdd guesses (INITIAL_STD).
    """

    def __init__(self, name, dof, model=None, process_noise=10.0, measurement_noise=1e-4, history_s=2.0,
                 integration_dt=1e-3, capacity=None, initial_std=INITIAL_STD):
        std0 = np.asarray(initial_std, float)
        if std0.shape != (3,) or not np.all(std0 > 0) or not np.all(np.isfinite(std0)):
            raise ValueError(f"initial_std: expected 3 positive values (q, qd, qdd), got {initial_std!r}")
        for label, v in (("process_noise", process_noise), ("measurement_noise", measurement_noise)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{label}: expected a positive number, got {v!r}")
        kcap = capacity or state.history_capacity(history_s, integration_dt)
        super().__init__(name, dof, new_state(1, dof, kcap), model, integration_dt, kcap)
        b = self.bank
        b.horizon_s[0] = float(history_s)
        b.kf_qc[0] = float(process_noise)
        b.kf_r2[0] = float(measurement_noise) ** 2
        b.kf_std0[0] = std0
        self.reset(0.0, np.zeros(self.dof), np.zeros(self.dof))

    def advance_to(self, t: float, u) -> None:
        """Alone, the torque u is taken as held from the row's time to t (logged as sent at the row's time): the
        model-based filter integrates under it."""
        self._log_and_advance(float(self.bank.t[self.index]), t, u)
