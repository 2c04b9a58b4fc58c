"""The age-aware forward predictor (cloud_node/predictors/smith.py) and the cloud's command log
(cloud_node/command_log.py) against slow, obvious references written out here: the extrapolation formulas of
the module's docstring, and the two-link arm integrated in plain numpy from the newest sample under the
commands the robot applied."""

import math

import numpy as np
import pytest

from cloud_node.command_log import CommandLog, command_in_force, log_entry, new_command_log
from cloud_node.model import TwoLinkArm
from cloud_node.predictors import tick
from cloud_node.predictors.smith import SmithPredictor
from delaylab.core.kernels import kernel

T = 1e-3  # cloud tick [s]
ARM = TwoLinkArm()


def samples_and_ticks(seed: int, n: int = 400):
    """Irregular sample times (a varying delay), some arriving out of order, and 1 kHz ticks."""
    rng = np.random.default_rng(seed)
    s = np.cumsum(rng.uniform(0.5e-3, 3e-3, n))
    y = np.stack([0.3 * np.sin(2 * s), -0.2 * np.cos(3 * s) + 0.05 * s], axis=1)
    arrival = s + rng.uniform(0.0, 0.03, n)  # independent delays: later samples may overtake
    return s, y, arrival


class FreeReference:
    """Backward differences over the newest samples' sample times (zero before the first), then
    q(t) = y + v (t - s) [+ a (t - s)^2 / 2], qd(t) = v [+ a (t - s)]; a sample not newer than the last is
    ignored."""

    def __init__(self, acceleration: bool):
        self.acc = acceleration
        self.s = None

    def correct(self, s, y):
        if self.s is not None and s <= self.s:
            return
        if self.s is None:
            self.v, self.a = np.zeros_like(y), np.zeros_like(y)
        else:
            v = (y - self.y) / (s - self.s)
            self.a = (v - self.v) / (s - self.s)
            self.v = v
        self.s, self.y = s, y

    def at(self, t):
        dt = t - self.s
        a = self.a if self.acc else 0.0 * self.a
        return np.concatenate([self.y + self.v * dt + 0.5 * a * dt * dt, self.v + a * dt])


@pytest.mark.parametrize("extrapolation", ["constant_velocity", "constant_acceleration"])
def test_model_free_is_the_extrapolation_of_the_newest_sample(extrapolation):
    s, y, arrival = samples_and_ticks(1)
    pred = SmithPredictor("s", 2, extrapolation=extrapolation)
    pred.reset(0.0, np.zeros(2), np.zeros(2))
    ref = FreeReference(extrapolation == "constant_acceleration")
    order = np.argsort(arrival, kind="stable")
    k, checked = 0, 0
    for t in np.arange(1, int(arrival.max() / T) + 2) * T:
        pred.advance_to(t, np.zeros(2))
        while k < len(order) and arrival[order[k]] <= t:
            j = order[k]
            pred.correct(t, float(s[j]), y[j])
            ref.correct(float(s[j]), y[j])
            k += 1
        if ref.s is not None:
            np.testing.assert_allclose(pred.x, ref.at(t), rtol=1e-12, atol=1e-12)
            checked += 1
    assert checked > 500 and k == len(s)


class ArmReference:
    """The two-link arm from the newest sample (y, its backward-difference velocity), semi-implicit Euler in equal
    sub-steps <= dt, each under the newest command j >= the one reported in force at the sample that acts by the
    sub-step's start, command j acting from its send time plus the delay estimated at that sample."""

    def __init__(self, dt=T):
        self.dt, self.s = dt, None
        self.t_state = 0.0
        self.x = np.zeros(4)
        self.first, self.d = 0, 0.0

    def command_at(self, sent_t, sent_u, when):
        js = [j for j in range(self.first, len(sent_t)) if sent_t[j] + self.d <= when]
        return sent_u[js[-1]] if js else np.zeros(2)

    def integrate(self, t, sent_t, sent_u):
        span = t - self.t_state
        if span <= 0 or self.s is None:  # before its first sample it stands at the reset, its time the reset's
            return
        steps = 1 if span <= self.dt * (1 + 1e-9) else math.ceil(span / self.dt - 1e-9)
        h = span / steps
        q, qd = self.x[:2].copy(), self.x[2:].copy()
        for i in range(steps):
            u = self.command_at(sent_t, sent_u, self.t_state + i * h)
            qd = qd + h * ARM.forward_dynamics(q, qd, u)
            q = q + h * qd
        self.x, self.t_state = np.concatenate([q, qd]), t

    def correct(self, s, y, applied, sent_t, sent_u):
        if self.s is not None and s <= self.s:
            return
        v = np.zeros(2) if self.s is None else (y - self.y) / (s - self.s)
        if 0 <= applied < len(sent_t):
            self.first, self.d = applied, max(0.0, s - sent_t[applied])
        now = self.t_state
        self.s, self.y = s, y
        self.x, self.t_state = np.concatenate([y, v]), s
        self.integrate(max(now, s), sent_t, sent_u)


def drive_model_based(lag_ticks: int = 20, n_ticks: int = 600, report=lambda j: j):
    """Ticks at 1 kHz sending torques; the robot applies command j over [t_j + 3 ms, ...) and samples the arm at
    t_j + 3 ms + 0.5 ms, reporting ``report(j)`` in force; the sample arrives ``lag_ticks`` later.  Returns the
    predictor's and the reference's state at every tick."""
    ticks = np.arange(n_ticks) * T
    torques = np.stack([0.05 * np.sin(3 * ticks), 0.02 * np.cos(2 * ticks)], axis=1)
    samples = ticks + 3.5e-3
    ys = np.stack([0.1 + 0.2 * np.sin(samples), -0.2 + 0.3 * samples], axis=1)
    pred = SmithPredictor("mb", 2, model=ARM)
    pred.reset(0.0, np.zeros(2), np.zeros(2))
    cmds = tuple(new_command_log(4096, 2))
    ref = ArmReference()
    sent_t, sent_u, got, want = [], [], [], []
    for k, t in enumerate(ticks):
        tick.advance_row_entry(pred.bank, 0, float(t), np.zeros(2), pred._model, cmds)
        ref.integrate(t, sent_t, sent_u)
        j = k - lag_ticks
        if j >= 0:
            tick.correct_row_entry(pred.bank, 0, float(samples[j]), ys[j], report(j), pred._model, cmds)
            ref.correct(float(samples[j]), ys[j], report(j), sent_t, sent_u)
            got.append(pred.x.copy())
            want.append(ref.x.copy())
        log_entry(cmds, float(t), torques[k])
        sent_t.append(float(t))
        sent_u.append(torques[k])
    return pred, np.array(got), np.array(want)


def test_model_based_integrates_the_arm_under_the_commands_applied():
    pred, got, want = drive_model_based()
    assert pred.bank.command_delay[0] == pytest.approx(3.5e-3, abs=1e-12)
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-12)
    # The torques matter: with none logged the prediction differs.
    assert np.abs(want[-1] - drive_model_based(report=lambda j: -1)[2][-1]).max() > 1e-6


def test_a_command_number_not_in_the_log_is_not_used():
    """A restarted cloud's log starts empty while the robot still reports the previous incarnation's numbers:
    such a number is ignored, as an unknown one (-1) is."""
    pred, got, _ = drive_model_based(report=lambda j: j + 10_000)
    _, unknown, _ = drive_model_based(report=lambda j: -1)
    assert pred.bank.applied_last[0] == -1 and pred.bank.command_delay[0] == 0.0
    np.testing.assert_array_equal(got, unknown)


def test_command_in_force_is_the_newest_acting_one_still_logged():
    rng = np.random.default_rng(3)
    for _ in range(200):
        cap = int(rng.integers(1, 12))
        log = tuple(new_command_log(cap, 1))
        sent = np.cumsum(rng.uniform(0.0, 1.0, int(rng.integers(0, 30))))
        for t in sent:
            log_entry(log, float(t), np.zeros(1))
        first, delay = int(rng.integers(-2, len(sent) + 2)), float(rng.uniform(0, 2))
        when = float(rng.uniform(-1, (sent[-1] if len(sent) else 0) + 3))
        kept = range(max(first, len(sent) - cap, 0), len(sent))
        acting = [j for j in kept if sent[j] + delay <= when]
        got = _in_force(log, first, delay, when)
        assert got == (acting[-1] if acting else -1), (cap, first, delay, when, list(sent))


@kernel
def _in_force(log, first, delay, when):
    """The kernel called as the predictors call it, on the log rebuilt from a plain tuple."""
    return command_in_force(CommandLog(*log), first, delay, when)
