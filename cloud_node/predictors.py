"""State predictors for an n-DOF arm whose positions reach the cloud late (eq. 2).

All predictors share one interface, driven by the cloud node at each of its ticks:

* ``advance_to(t, u)``: integrate the prediction from the last tick to ``t``
  holding the torque ``u`` (used only by model-based f, eq. 5);
* ``correct(t, t_sample, y)``: a measurement y = q(t_sample) has arrived;
* ``q_hat`` / ``qd_hat``: the current prediction of q(t), qd(t).

Measurements are positions only.  Whatever velocity a predictor needs it derives
itself by a backward difference over consecutive delivered samples, divided by
the difference of their *sample* times (never their arrival times).

Integration (the paper is silent): semi-implicit Euler with step
``integration_dt`` (default 1 ms, the paper's simulation scale); a longer tick
interval is split into equal sub-steps no longer than that.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np


class PredictionHistory:
    """The predictor's own past predictions and applied corrections (Remark 2).

    Entry j holds the time t_j of a tick and the prediction at t_j.  The
    correction is stored only when it changes: each stored correction applies
    from the tick at which it was set until the next one (zero-order hold).
    Entries older than ``horizon_s`` behind the newest are discarded in bulk.
    """

    def __init__(self, width: int, horizon_s: float, capacity: int = 4096):
        self.horizon_s = float(horizon_s)
        self._t: list[float] = []
        self._x = np.empty((capacity, width))
        self._rows = list(self._x)  # a view per row, made once: indexing _x would make one per tick
        self._c_t: list[float] = []  # tick times at which the correction changed
        self._c: list[list[float]] = []  # the correction set at each of those times
        self._no_correction = [0.0] * width

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        """Forget every entry, keeping the buffer: a reset costs nothing (a new one is 0.8-1.7 ms of row views)."""
        self._t.clear()
        self._c_t.clear()
        self._c.clear()

    def append(self, t: float, x: np.ndarray, c: np.ndarray | None = None) -> None:
        """A new newest entry x at t; with ``c``, also the correction applied from t on."""
        self.new_row(t)[:] = x
        if c is not None:
            self.set_last_correction(c)

    def new_row(self, t: float) -> np.ndarray:
        """A new newest entry at t; the caller writes the prediction into the returned row."""
        i = len(self._t)
        if i == len(self._rows):
            i = self._make_room(t)
        self._t.append(t)
        return self._rows[i]

    def set_last_correction(self, c: np.ndarray) -> None:
        """The correction applied from the newest entry's time on (kept as a list of floats)."""
        t = self._t[-1]
        if self._c_t and self._c_t[-1] == t:
            self._c[-1] = c.tolist()
        else:
            self._c_t.append(t)
            self._c.append(c.tolist())

    def _make_room(self, t: float) -> int:
        keep_from = bisect_right(self._t, t - self.horizon_s) - 1
        if keep_from < len(self._t) // 2:
            self._x = np.concatenate([self._x, np.empty_like(self._x)])
            self._rows = list(self._x)
            return len(self._t)
        n = len(self._t) - keep_from
        self._x[:n] = self._x[keep_from:]
        del self._t[:keep_from]
        in_force = bisect_right(self._c_t, self._t[0]) - 1
        if in_force > 0:
            del self._c_t[:in_force]
            del self._c[:in_force]
        return n

    def lookup(self, t: float):
        """(x(t) linearly interpolated, correction in force at t, is-newest-entry), or None if t is not covered.

        x and the correction come as lists of floats: the predictors' corrections work per joint.
        """
        times = self._t
        i = bisect_right(times, t) - 1
        if i < 0:
            return None
        j = bisect_right(self._c_t, t) - 1
        c = self._c[j] if j >= 0 else self._no_correction
        if i == len(times) - 1:
            return self._x[i].tolist(), c, True
        t0, t1 = times[i], times[i + 1]
        w = (t - t0) / (t1 - t0)
        return [a + w * (b - a) for a, b in zip(self._x[i].tolist(), self._x[i + 1].tolist())], c, False


def per_joint(value, n: int, name: str) -> np.ndarray:
    """A scalar gain for every joint, or one value per joint (diagonal gain matrices)."""
    arr = np.asarray(value, float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or {n} values, got {arr.shape[0]}")
    return arr.copy()


class _Prediction:
    """The state every predictor exposes: x = [q_hat; qd_hat], and its count of unusable measurements."""

    def __init__(self, name: str, dof: int):
        self.name = name
        self.n = dof
        self.x = np.zeros(2 * dof)
        self.stale_measurements = 0

    @property
    def q_hat(self) -> np.ndarray:
        return self.x[: self.n]

    @property
    def qd_hat(self) -> np.ndarray:
        return self.x[self.n :]


class _IntegratingPredictor(_Prediction):
    """Shared machinery: the predicted double integrator (11)-(12) driven by held corrections.

    x_hat1' = x_hat2 + c1,  x_hat2' = f(x_hat1, x_hat2, u) + c2,
    with (c1, c2) set by ``correct`` and held between measurements.

    With f = 0 (model-free) one semi-implicit Euler step of length h is affine in
    x and precomputed whenever h or the correction changes:
    x(t + h) = [I hI; 0 I] x(t) + [h (c1 + h c2); h c2], applied as one
    matrix-vector product on the augmented state [x; 1].
    """

    # A step length within this relative tolerance of the precomputed one reuses it: a tick grid
    # k * dt gives spans that differ from dt in the last bits (about 1e-11 relative at t = 60 s).
    STEP_RTOL = 1e-10

    def __init__(self, name: str, dof: int, model=None, integration_dt: float = 1e-3, history_s: float = 5.0):
        super().__init__(name, dof)
        self.model = model
        self.integration_dt = float(integration_dt)
        self.history = PredictionHistory(2 * dof, history_s)
        # The augmented state [x; 1]: x is a view, so the affine step is one product.
        self._xa = np.zeros(2 * dof + 1)
        self._xa[-1] = 1.0
        self.x = self._xa[: 2 * dof]
        # The held correction [c1; c2]; c1 and c2 are views of it.
        self.c = np.zeros(2 * dof)
        self.c1 = self.c[:dof]
        self.c2 = self.c[dof:]
        self._x1 = self.x[:dof]
        self._x2 = self.x[dof:]
        self._tmp = np.zeros(dof)
        self._step = np.hstack([np.eye(2 * dof), np.zeros((2 * dof, 1))])
        self._joints = np.arange(dof)
        self._step_diag = 0.0  # the h on the step matrix's upper-right diagonal
        self._step_h = math.nan  # the h the step matrix holds (NaN: none, rebuild at the next step)
        self._step_tol = 0.0
        self._x_next = np.zeros(2 * dof)
        self.t = None

    def reset(self, t0: float, q_hat0, qd_hat0) -> None:
        self.t = float(t0)
        self.x[: self.n] = q_hat0
        self.x[self.n :] = qd_hat0
        self.c[:] = 0.0
        self._step_h = math.nan
        self.history.clear()
        self.history.append(self.t, self.x, self.c)

    def _correction_changed(self) -> None:
        """Record the new held correction and invalidate the precomputed step."""
        self._step_h = math.nan
        self.history.set_last_correction(self.c)

    def _build_step(self, h: float) -> None:
        """The affine map of one model-free step of length h under the held correction."""
        n = self.n
        if h != self._step_diag:
            self._step[self._joints, n + self._joints] = h
            self._step_diag = h
        c = self.c.tolist()
        offset = [0.0] * (2 * n)
        for j in range(n):
            c2 = c[n + j]
            offset[j] = h * (c[j] + h * c2)
            offset[n + j] = h * c2
        self._step[:, -1] = offset
        self._step_h = h
        self._step_tol = self.STEP_RTOL * h

    def advance_to(self, t: float, u: np.ndarray) -> None:
        span = t - self.t
        if abs(span - self._step_h) <= self._step_tol and self.model is None:
            # The usual tick: one model-free step of the precomputed length.
            row = self.history.new_row(t)
            self._step.dot(self._xa, row)
            self.x[...] = row
            self.t = t
            return
        if span <= 0.0:
            return
        steps = 1 if span <= self.integration_dt * (1 + 1e-9) else math.ceil(span / self.integration_dt - 1e-9)
        h = span / steps
        if self.model is None:
            if not abs(h - self._step_h) <= self._step_tol:
                self._build_step(h)
            for _ in range(steps - 1):
                self._step.dot(self._xa, self._x_next)
                self.x[...] = self._x_next
            row = self.history.new_row(t)
            self._step.dot(self._xa, row)
            self.x[...] = row
            self.t = t
            return
        x1, x2, tmp = self._x1, self._x2, self._tmp
        for _ in range(steps):
            np.multiply(self.model.forward_dynamics(x1, x2, u) + self.c2, h, out=tmp)
            x2 += tmp
            np.add(x2, self.c1, out=tmp)
            tmp *= h
            x1 += tmp
        self.t = t
        self.history.append(t, self.x)


class PidPredictor(_IntegratingPredictor):
    """The paper's predictor, eqs. (11)-(17): a PID on the delayed prediction error.

    Discretisation (the paper is continuous-time): everything inside phi is
    evaluated on the *sample-time* axis, at the sample time s of each delivered
    measurement, because only e1(s) = y - x_hat1(s) is computable (Remark 2):

    * e1(s) from the stored prediction x_hat1(s) (linear interpolation between ticks);
    * e2(s) = de1/ds + alpha e1(s) (10), de1/ds a backward difference of e1 over
      consecutive delivered samples;
    * integrals of e2, Sgn(eta) (14) and e_phi (13), and the filter (17), advance by
      the sample-time step ds with the rectangle rule (e2 at s; Sgn(eta) and e_phi
      from the previous sample, so phi(s) stays explicit);
    * e_phi(s) = phi(s - tau(s)) - phi(s) (15): phi(s - tau(s)) is the correction this
      predictor was applying at time s, read from its own history.  When s is the
      current tick (no delay) that correction is phi(s) itself and e_phi = 0.

    The correction applied from now until the next measurement is phi(s) (12):
    x_hat2' = f + phi(t - tau(t)).  The last term of (13) is read as
    K * integral of e_phi(theta) dtheta, consistent with (15) and (19).

    ``model=None`` is the paper's simulation (f = 0, model-free); a model gives
    f = M^-1(x_hat1) (-C x_hat2 + u) (eq. 5).  K = Ka + Kb enters only as the sum;
    the split matters only for the conditions of Theorem 1.
    """

    def __init__(self, name, dof, K, K0, alpha, beta, model=None, integration_dt=1e-3, history_s=5.0):
        super().__init__(name, dof, model, integration_dt, history_s)
        self.K = per_joint(K, dof, "K")
        self.K0 = per_joint(K0, dof, "K0")
        self._K, self._K0 = self.K.tolist(), self.K0.tolist()
        self.alpha = float(alpha)
        self.beta = float(beta)
        self._clear_measurement_state()

    def _clear_measurement_state(self) -> None:
        # Per joint, as Python floats (the gains are diagonal, so the joints are decoupled; a measurement
        # is a few dozen scalar operations, much cheaper than as many numpy calls on n-vectors).
        n = self.n
        self.s_last = None
        self.e1_last = [0.0] * n
        self.e2 = [0.0] * n
        self.integral = [0.0] * n  # beta * int e2 + int e_phi, the two integrals of (13) times K
        self.Pi = [0.0] * n  # (14)
        self.ephi = [0.0] * n  # (15)
        self.ephi_f = [0.0] * n  # (17)
        self.eta = [0.0] * n  # (16)
        self.phi = [0.0] * n  # (13)

    def reset(self, t0, q_hat0, qd_hat0) -> None:
        super().reset(t0, q_hat0, qd_hat0)
        self._clear_measurement_state()

    def correct(self, t: float, t_sample: float, y: np.ndarray) -> None:
        found = self.history.lookup(t_sample)
        if found is None:
            self.stale_measurements += 1
            return
        first = self.s_last is None
        ds = 0.0 if first else t_sample - self.s_last
        if not first and ds <= 0.0:
            self.stale_measurements += 1
            return
        x_s, c_s, is_now = found
        n = self.n
        alpha, beta = self.alpha, self.beta
        K, K0 = self._K, self._K0
        integral, Pi, ephi, ephi_f, eta = self.integral, self.Pi, self.ephi, self.ephi_f, self.eta
        e1_last, e2_now, phi_now = self.e1_last, self.e2, self.phi
        for j, y_j in enumerate(y.tolist()):
            e1 = y_j - x_s[j]
            if first:
                e2 = alpha * e1
            else:
                e2 = (e1 - e1_last[j]) / ds + alpha * e1
                integral[j] += ds * (beta * e2 + ephi[j])
                Pi[j] += ds * _sign(eta[j])
            phi = K[j] * (e2 + integral[j]) + K0[j] * Pi[j]
            ephi[j] = 0.0 if is_now else c_s[n + j] - phi
            if ds > 0.0:
                ephi_f[j] += ds * (ephi[j] - beta * ephi_f[j])
            eta[j] = e2 + ephi_f[j]
            e1_last[j] = e1
            e2_now[j] = e2
            phi_now[j] = phi
        self.s_last = t_sample
        self.c2[...] = phi_now
        self._correction_changed()


def _sign(v: float) -> float:
    """np.sign on a Python float: -1, 0 or 1 (a signed zero and NaN are returned as they are)."""
    return 1.0 if v > 0.0 else -1.0 if v < 0.0 else v


class HighGainPredictor(_IntegratingPredictor):
    """The high-gain predictor the paper compares against, eq. (85).

    x_hat' = f(x_hat, u) + K' (x(t - tau) - x_hat(t - tau)).

    Reading implemented by default (``injection="full_state"``): (85) read
    literally with x = [q; qd] the full state of Section 2, so both channels get
    gain K': c1 = K' (y - q_hat(s)), c2 = K' (v_y - qd_hat(s)), where v_y is the
    backward difference of the delayed positions (positions are all that is
    measured).  Each channel is then a first-order loop with gain K' and delay
    tau, which loses stability at K' tau = pi/2 under a constant delay.

    ``injection="position"`` is the textbook high-gain observer reading: only the
    position error is injected, with gains (2K', K'^2), placing both delay-free
    error poles at -K'.
    """

    def __init__(self, name, dof, K_prime, injection="full_state", model=None, integration_dt=1e-3, history_s=5.0):
        super().__init__(name, dof, model, integration_dt, history_s)
        if injection not in ("full_state", "position"):
            raise ValueError(f"injection: expected 'full_state' or 'position', got {injection!r}")
        self.K_prime = per_joint(K_prime, dof, "K_prime")
        self._K_prime = self.K_prime.tolist()  # the corrections are computed on Python floats, per joint
        self.injection = injection
        self.s_last = None
        self.y_last = None

    def reset(self, t0, q_hat0, qd_hat0) -> None:
        super().reset(t0, q_hat0, qd_hat0)
        self.s_last = None
        self.y_last = None

    def correct(self, t: float, t_sample: float, y: np.ndarray) -> None:
        found = self.history.lookup(t_sample)
        if found is None or (self.s_last is not None and t_sample <= self.s_last):
            self.stale_measurements += 1
            return
        x_s = found[0]
        n = self.n
        y = y.tolist()
        e1 = [y_j - q_j for y_j, q_j in zip(y, x_s)]
        gains = self._K_prime
        if self.injection == "position":
            self.c1[...] = [2.0 * k * e for k, e in zip(gains, e1)]
            self.c2[...] = [k**2 * e for k, e in zip(gains, e1)]
        else:
            self.c1[...] = [k * e for k, e in zip(gains, e1)]
            if self.s_last is not None:
                ds = t_sample - self.s_last
                v_y = [(a - b) / ds for a, b in zip(y, self.y_last)]
                self.c2[...] = [k * (v - qd) for k, v, qd in zip(gains, v_y, x_s[n:])]
        self.s_last = t_sample
        self.y_last = y
        self._correction_changed()


class DelayedOutput(_Prediction):
    """No prediction: hand the freshest delayed measurement to the controller (the paper's Fig. 8 baseline).

    q_hat = y, qd_hat = backward difference of the delayed samples over their sample times.
    """

    def __init__(self, name: str, dof: int):
        super().__init__(name, dof)
        self.s_last = None

    def reset(self, t0, q_hat0, qd_hat0) -> None:
        self.x[: self.n] = q_hat0
        self.x[self.n :] = qd_hat0
        self.s_last = None

    def advance_to(self, t, u) -> None:
        return None

    def correct(self, t: float, t_sample: float, y: np.ndarray) -> None:
        n = self.n
        if self.s_last is not None:
            ds = t_sample - self.s_last
            if ds <= 0.0:
                self.stale_measurements += 1
                return
            self.x[n:] = (y - self.x[:n]) / ds
        self.x[:n] = y
        self.s_last = t_sample
