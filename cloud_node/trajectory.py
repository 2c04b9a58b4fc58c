"""Desired joint trajectories q_d(t) with their first two derivatives (Assumption 1).

Every trajectory gives ``(q_d, qd_d, qdd_d) = traj(t)`` and the same three stacked
into one vector of length 3n, ``traj.stacked(t, out)`` (what the cloud node uses,
writing into its own buffer).
"""

from __future__ import annotations

import math

import numpy as np


class _Trajectory:
    def __call__(self, t: float):
        raise NotImplementedError

    def stacked(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """[q_d; qd_d; qdd_d] at t, written into ``out`` (or a new array) and returned."""
        return np.concatenate(self(t), out=out)


class Sinusoid(_Trajectory):
    """q_d = offset + A sin(w t + phase); the paper uses A = (0.2, 0.1), w = 0.15 rad/s (Section 5)."""

    def __init__(self, amplitude, omega, phase=0.0, offset=0.0):
        self.a = np.asarray(amplitude, float)
        self.w = np.broadcast_to(np.asarray(omega, float), self.a.shape).copy()
        self.p = np.broadcast_to(np.asarray(phase, float), self.a.shape).copy()
        self.o = np.broadcast_to(np.asarray(offset, float), self.a.shape).copy()
        self._aw = self.a * self.w
        self._aww = -self._aw * self.w
        n = self.a.size
        self._n = n
        # One tone for every joint (the paper's case): [q_d; qd_d; qdd_d] = W [1; sin; cos], one product.
        self._shared = self.a.ndim == 1 and bool(np.all(self.w == self.w[0]) and np.all(self.p == self.p[0]))
        self._w0, self._p0 = float(self.w[0]), float(self.p[0])
        self._tone = np.zeros((3 * n, 3))
        self._tone[:n, 0] = self.o
        self._tone[:n, 1] = self.a
        self._tone[n:2 * n, 2] = self._aw
        self._tone[2 * n:, 1] = self._aww
        self._basis = np.array([1.0, 0.0, 0.0])
        self._basis_mv = memoryview(self._basis)  # item writes through a memoryview skip numpy's scalar setitem

    def __call__(self, t: float):
        if self._shared:
            d = self.stacked(t)
            n = self._n
            return d[:n], d[n:2 * n], d[2 * n:]
        arg = self.w * t + self.p
        s, c = np.sin(arg), np.cos(arg)
        return self.o + self.a * s, self._aw * c, self._aww * s

    def stacked(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        if not self._shared:
            return np.concatenate(self(t), out=out)
        arg = self._w0 * t + self._p0
        basis = self._basis_mv
        basis[1] = math.sin(arg)
        basis[2] = math.cos(arg)
        return self._tone.dot(self._basis, out)


class MultiSine(_Trajectory):
    """A sum of sinusoids per joint: a richer excitation than the paper's single tone."""

    def __init__(self, components):
        self.parts = [Sinusoid(c["amplitude"], c["omega"], c.get("phase", 0.0), c.get("offset", 0.0)) for c in components]

    def __call__(self, t: float):
        q, qd, qdd = self.parts[0](t)
        for part in self.parts[1:]:
            a, b, c = part(t)
            q, qd, qdd = q + a, qd + b, qdd + c
        return q, qd, qdd


class Step(_Trajectory):
    """A step from `initial` to `final` at `t_step`, optionally smoothed by a cosine ramp of `rise_s`.

    An ideal step (rise_s = 0) violates Assumption 1 (bounded derivatives): its
    velocity and acceleration are reported as zero, the controller sees only the jump.
    """

    def __init__(self, initial, final, t_step, rise_s=0.0):
        self.q0 = np.asarray(initial, float)
        self.q1 = np.broadcast_to(np.asarray(final, float), self.q0.shape).copy()
        self.t_step = float(t_step)
        self.rise = float(rise_s)
        self._zero = np.zeros_like(self.q0)

    def __call__(self, t: float):
        if t < self.t_step:
            return self.q0, self._zero, self._zero
        if self.rise <= 0.0 or t >= self.t_step + self.rise:
            return self.q1, self._zero, self._zero
        x = np.pi * (t - self.t_step) / self.rise
        d = self.q1 - self.q0
        k = np.pi / self.rise
        return self.q0 + d * 0.5 * (1 - np.cos(x)), d * 0.5 * k * np.sin(x), d * 0.5 * k * k * np.cos(x)
