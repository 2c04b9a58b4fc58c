"""Predictors driven against a known true motion, without physics or network."""

import numpy as np
import pytest

from cloud_node.model import TwoLinkArm
from cloud_node.predictors import pid
from cloud_node.predictors.delayed import DelayedOutput
from cloud_node.predictors.high_gain import HighGainPredictor
from cloud_node.predictors.pid import PidPredictor
from cloud_node.predictors.history import history_clear, history_lookup, history_push, history_set_correction


class History:
    """The history kernels on row 0 of a bank of one joint (prediction [x, 0]), as a table of inserts and reads."""

    def __init__(self, horizon_s, capacity):
        self.b = pid.new_state(1, 1, capacity)
        self.b.horizon_s[0] = horizon_s

    def __len__(self):
        return int(self.b.hist_n[0])

    def append(self, t, x, c=None):
        self.b.x[0] = [x, 0.0]
        history_push(self.b, 0, t)
        if c is not None:
            self.b.c[0] = [c, 0.0]
            history_set_correction(self.b, 0)

    def clear(self):
        history_clear(self.b, 0)

    def lookup(self, t):
        """(x(t), the correction in force at t, is-newest-entry), or None if t is not covered."""
        x_s, c_s = np.zeros(2), np.zeros(2)
        found = history_lookup(self.b, 0, t, x_s, c_s)
        return None if found < 0 else (x_s[0], c_s[0], found == 1)


def true_motion(t, n):
    w = 0.5 + 0.1 * np.arange(n)
    a = 0.3 / (1 + np.arange(n))
    return a * np.sin(w * t), a * w * np.cos(w * t)


def drive(pred, delay, T=20.0, dt=1e-3, n=2, q_hat0=None):
    """Tick the predictor at dt; at each tick it receives y = q(t - delay). Returns t, e1, e2 (pos, vel errors)."""
    steps = int(round(T / dt))
    lag = int(round(delay / dt))
    pred.reset(0.0, np.zeros(n) if q_hat0 is None else q_hat0, np.zeros(n))
    e_q, e_v = np.zeros((steps, n)), np.zeros((steps, n))
    for k in range(steps):
        t = k * dt
        pred.advance_to(t, np.zeros(n))
        if k >= lag:
            s = (k - lag) * dt
            pred.correct(t, s, true_motion(s, n)[0])
        q, qd = true_motion(t, n)
        e_q[k], e_v[k] = q - pred.q_hat, qd - pred.qd_hat
    return np.arange(steps) * dt, e_q, e_v


def paper_pid(n=2, K0=0.1):
    return PidPredictor("pid", n, K=25.0, K0=K0, alpha=5.0, beta=10.0)


def test_pid_zero_delay_error_goes_to_zero():
    t, eq, ev = drive(paper_pid(), delay=0.0, q_hat0=np.array([0.2, -0.1]))
    assert np.abs(eq[0]).max() > 0.1
    assert np.abs(eq[t > 10]).max() < 1e-5
    assert np.abs(ev[t > 10]).max() < 1e-4


@pytest.mark.parametrize("n", [1, 3, 7])
def test_pid_is_n_dof(n):
    t, eq, _ = drive(paper_pid(n), delay=0.02, n=n, q_hat0=np.full(n, 0.1))
    assert eq.shape[1] == n
    assert np.abs(eq[t > 15]).max() < 1e-3


def test_pid_small_constant_delay_converges():
    t, eq, ev = drive(paper_pid(), delay=0.03)
    assert np.abs(eq[t > 15]).max() < 1e-3
    assert np.abs(ev[t > 15]).max() < 1e-2


def test_pid_diverges_past_its_delay_margin():
    """Table 1 gains, f = 0: the linearised loop has a ~60 ms delay margin; 0.1 s is far past it."""
    t, eq, _ = drive(paper_pid(K0=0.0), delay=0.1, T=10.0)
    assert not np.isfinite(eq[-1]).all() or np.abs(eq[-1]).max() > 1.0


def test_pid_model_based_mode_uses_the_model():
    arm = TwoLinkArm()
    pred = PidPredictor("pid", 2, K=25.0, K0=0.0, alpha=5.0, beta=10.0, model=arm)
    pred.reset(0.0, np.zeros(2), np.array([1.0, 0.0]))
    pred.advance_to(0.001, np.array([0.3, 0.0]))
    expected_qd = np.array([1.0, 0.0]) + 0.001 * arm.forward_dynamics(np.zeros(2), np.array([1.0, 0.0]), np.array([0.3, 0.0]))
    np.testing.assert_allclose(pred.qd_hat, expected_qd, rtol=1e-12)


def test_pid_ignores_measurements_older_than_its_history():
    pred = paper_pid()
    pred.reset(1.0, np.zeros(2), np.zeros(2))
    pred.correct(1.0, 0.5, np.ones(2))
    assert pred.stale_measurements == 1
    np.testing.assert_array_equal(pred.bank.c, 0.0)  # phi, the correction, untouched


@pytest.mark.parametrize("K_prime,stable", [(2.0, True), (5.0, False)])
def test_high_gain_full_state_stability_boundary(K_prime, stable):
    """Full-state reading of (85): each channel is a delayed first-order loop, stable iff K' tau < pi/2."""
    t, eq, _ = drive(HighGainPredictor("hg", 2, K_prime), delay=0.5, T=30.0)
    final = np.abs(eq[t > 25]).max()
    assert (final < 0.05) == stable


def test_high_gain_position_reading_places_poles_at_minus_k():
    """With no delay the position reading's error obeys e'' + 2K' e' + K'^2 e = accel; check it converges."""
    t, eq, _ = drive(HighGainPredictor("hg", 2, 3.0, injection="position"), delay=0.0, T=10.0)
    assert np.abs(eq[t > 8]).max() < 0.02


def test_delayed_output_holds_the_measurement_and_differences_velocity():
    p = DelayedOutput("d", 2)
    p.reset(0.0, np.zeros(2), np.zeros(2))
    p.correct(0.3, 0.1, np.array([1.0, 2.0]))
    p.correct(0.4, 0.2, np.array([1.5, 1.0]))
    np.testing.assert_allclose(p.q_hat, [1.5, 1.0])
    np.testing.assert_allclose(p.qd_hat, [5.0, -10.0])
    p.correct(0.5, 0.15, np.array([9.0, 9.0]))
    np.testing.assert_allclose(p.q_hat, [1.5, 1.0])


def test_history_table_of_inserts_and_reads():
    h = History(horizon_s=10.0, capacity=4)
    for t, x, c in [(0.0, 0.0, 1.0), (1.0, 10.0, 2.0), (2.0, 20.0, 3.0)]:
        h.append(t, x, c)
    table = [  # t, x, c, newest
        (-0.5, None, None, None),
        (0.0, 0.0, 1.0, False),
        (0.25, 2.5, 1.0, False),
        (1.0, 10.0, 2.0, False),
        (1.9, 19.0, 2.0, False),
        (2.0, 20.0, 3.0, True),
        (5.0, 20.0, 3.0, True),
    ]
    for t, x, c, newest in table:
        got = h.lookup(t)
        if x is None:
            assert got is None
        else:
            assert got[0] == pytest.approx(x) and got[1] == c and got[2] is newest


def test_history_clear_forgets_every_entry_and_the_corrections():
    h = History(horizon_s=10.0, capacity=4)
    for t in range(10):  # past the capacity: the buffer has been compacted
        h.append(float(t), float(t), t + 0.5)
    h.clear()
    assert len(h) == 0 and h.lookup(5.0) is None
    h.append(20.0, 7.0)
    assert h.lookup(25.0) == (7.0, 0.0, True)  # no correction left from before the clear
    assert h.lookup(15.0) is None


def test_history_discards_beyond_horizon_and_keeps_recent():
    h = History(horizon_s=1.0, capacity=16)
    for k in range(100):
        h.append(k * 0.1, float(k), 0.0)
    assert len(h) <= 16
    assert h.lookup(9.9 - 1.0)[0] == pytest.approx(89)
    assert h.lookup(0.5) is None


def test_history_keeps_the_entry_at_the_horizons_edge_and_the_correction_in_force():
    """Compaction (a full buffer) drops entries older than the horizon but keeps the one at its edge, so a
    lookup exactly horizon_s back still interpolates, and keeps the correction in force there."""
    h = History(horizon_s=0.35, capacity=8)
    for k in range(8):  # entries every 0.1 s; corrections change at 0.0 and 0.25 s
        h.append(k * 0.1, float(k), 1.0 if k < 3 else 2.0)
    h.append(0.8, 8.0)  # full: compacted to the entries from 0.4 s (the edge of 0.8 - 0.35 = 0.45) on
    assert len(h) == 5
    assert h.lookup(0.45) == (pytest.approx(4.5), 2.0, False)
    assert h.lookup(0.35) is None


def oracle_pid(delay_steps, steps, dt, y_of_t, K, K0, alpha, beta):
    """Slow, obvious reference for (11)-(17) under a constant delay of d steps.

    Computes phi(t) at every step from the *current* error (as if the state were known), stores it,
    and applies phi(t - d): the paper's equations read as a time-domain delay line, with no history lookup.
    """
    n = 2
    x1, x2 = np.zeros(n), np.zeros(n)
    phi_hist, x1_hist = [], []
    integral, Pi, ephi_prev, ephi_f, eta = (np.zeros(n) for _ in range(5))
    e1_prev = None
    out = np.zeros((steps, n))
    for k in range(steps):
        x1_hist.append(x1.copy())
        c = np.zeros(n)
        j = k - delay_steps  # the sample whose phi is applied now
        if j >= 0:
            e1 = y_of_t(j * dt) - x1_hist[j]
            if e1_prev is None:
                e2 = alpha * e1
            else:
                e2 = (e1 - e1_prev) / dt + alpha * e1
                integral += dt * (beta * e2 + ephi_prev)
                Pi += dt * np.sign(eta)
            phi = K * (e2 + integral) + K0 * Pi
            phi_hist.append(phi)
            applied_at_j = phi_hist[j - delay_steps] if j - delay_steps >= 0 else np.zeros(n)
            ephi = phi - phi if delay_steps == 0 else applied_at_j - phi
            if e1_prev is not None:
                ephi_f += dt * (ephi - beta * ephi_f)
            eta = e2 + ephi_f
            ephi_prev, e1_prev = ephi, e1
            c = phi
        out[k] = x1
        x2 = x2 + dt * c
        x1 = x1 + dt * x2
    return out


def drive_with_delayed_samples(pred, steps, dt, y, delay_steps, read):
    """Advance ``pred`` one step at a time from rest, correcting with y(s) delay_steps late; ``read(pred)`` per step."""
    pred.reset(0.0, np.zeros(2), np.zeros(2))
    rows = []
    for k in range(steps):
        t = k * dt
        pred.advance_to(t, np.zeros(2))
        if k >= delay_steps:
            s = (k - delay_steps) * dt
            pred.correct(t, s, y(s))
        rows.append(np.array(read(pred), dtype=float))
    return np.array(rows)


@pytest.mark.parametrize("delay_steps", [0, 7, 40])
def test_pid_matches_time_domain_reference(delay_steps):
    dt, steps = 1e-3, 3000
    y = lambda t: true_motion(t, 2)[0]  # noqa: E731
    ref = oracle_pid(delay_steps, steps, dt, y, 25.0, 0.1, 5.0, 10.0)
    pred = PidPredictor("pid", 2, K=25.0, K0=0.1, alpha=5.0, beta=10.0)
    got = drive_with_delayed_samples(pred, steps, dt, y, delay_steps, lambda p: p.q_hat)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def euler_reference(c1, c2, x0, spans, integration_dt=1e-3):
    """Slow, obvious semi-implicit Euler of (11)-(12) with f = 0 under a held correction (c1, c2)."""
    x1, x2 = np.array(x0[:2], float), np.array(x0[2:], float)
    out = []
    for span in spans:
        steps = 1 if span <= integration_dt * (1 + 1e-9) else int(np.ceil(span / integration_dt - 1e-9))
        h = span / steps
        for _ in range(steps):
            x2 = x2 + h * c2
            x1 = x1 + h * (x2 + c1)
        out.append(np.concatenate([x1, x2]))
    return np.array(out)


@pytest.mark.parametrize("spans", [[1e-3] * 500, [1e-3, 2.5e-3, 1e-3, 7e-3, 0.4e-3, 1e-3] * 50])
def test_model_free_integration_matches_explicit_euler(spans):
    pred = HighGainPredictor("hg", 2, 3.0)
    x0 = [0.1, -0.2, 0.3, 0.05]
    pred.reset(0.0, x0[:2], x0[2:])
    pred.bank.c[0] = [0.2, -0.1, 1.5, -0.7]  # a held correction (c1, c2)
    history_set_correction(pred.bank, 0)
    t, got = 0.0, []
    for span in spans:
        t += span
        pred.advance_to(t, np.zeros(2))
        got.append(pred.x.copy())
    ref = euler_reference(np.array([0.2, -0.1]), np.array([1.5, -0.7]), x0, spans)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    x_s, c_s = np.zeros(4), np.zeros(4)
    assert history_lookup(pred.bank, 0, t, x_s, c_s) == 1
    np.testing.assert_array_equal(x_s, pred.x)
    np.testing.assert_array_equal(c_s, [0.2, -0.1, 1.5, -0.7])


def high_gain_reference(K_prime, injection, delay_steps, steps, dt, y_of_t):
    """Slow, obvious numpy reading of (85) under a constant delay of d steps, with its own delay line of x_hat."""
    n = 2
    x1, x2, c1, c2 = (np.zeros(n) for _ in range(4))
    hist, out = [], np.zeros((steps, 2 * n))
    y_last = s_last = None
    for k in range(steps):
        if k:
            x2 = x2 + dt * c2
            x1 = x1 + dt * (x2 + c1)
        hist.append(np.concatenate([x1, x2]))
        j = k - delay_steps
        if j >= 0:
            s, y = j * dt, y_of_t(j * dt)
            x_s = hist[j]
            e1 = y - x_s[:n]
            if injection == "position":
                c1, c2 = 2.0 * K_prime * e1, K_prime**2 * e1
            else:
                c1 = K_prime * e1
                if s_last is not None:
                    c2 = K_prime * ((y - y_last) / (s - s_last) - x_s[n:])
            y_last, s_last = y, s
        out[k] = np.concatenate([x1, x2])
    return out


@pytest.mark.parametrize("injection", ["full_state", "position"])
@pytest.mark.parametrize("delay_steps", [0, 25])
def test_high_gain_matches_time_domain_reference(injection, delay_steps):
    dt, steps = 1e-3, 3000
    y = lambda t: true_motion(t, 2)[0]  # noqa: E731
    ref = high_gain_reference(3.0, injection, delay_steps, steps, dt, y)
    pred = HighGainPredictor("hg", 2, 3.0, injection=injection)
    got = drive_with_delayed_samples(pred, steps, dt, y, delay_steps, lambda p: p.x)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("n", [2, 7])
def test_controller_command_equals_eq_56(n):
    from cloud_node.controllers import TrackingController

    r = np.random.default_rng(n)
    Ku = r.uniform(0.05, 2.0, n)
    ctrl = TrackingController(n, Ku, 5.0)
    for _ in range(20):
        q_d, qd_d, qdd_d, q_hat, qd_hat = r.normal(size=(5, n))
        u = ctrl.command(0.0, q_d, qd_d, qdd_d, q_hat, qd_hat)
        s = (qd_d - qd_hat) + 5.0 * (q_d - q_hat)  # (53), u = Ku s (56)
        np.testing.assert_allclose(u, Ku * s, rtol=1e-13, atol=1e-15)


def test_feedforward_adds_the_models_inverse_dynamics():
    """Remark 4: u = Ku s + M(q_d) qdd_d + C(q_d, qd_d) qd_d, the model written out as printed in Section 5."""
    from cloud_node.controllers import TrackingController

    arm = TwoLinkArm()
    ctrl = TrackingController(2, [0.1, 0.2], 5.0, feedforward_model=arm)
    r = np.random.default_rng(3)
    for _ in range(20):
        q_d, qd_d, qdd_d, q_hat, qd_hat = r.normal(size=(5, 2))
        c2, s2 = np.cos(q_d[1]), np.sin(q_d[1])
        m1, m2, l1, l2 = arm.m1, arm.m2, arm.l1, arm.l2
        M = np.array([[(2 * l1 * c2 + l2) * l2 * m2 + l1**2 * (m1 + m2), l2**2 * m2 + l1 * l2 * m2 * c2],
                      [l2**2 * m2 + l1 * l2 * m2 * c2, l2**2 * m2]])
        h = l1 * l2 * m2 * s2
        C = np.array([[-h * qd_d[1], -h * (qd_d[0] + qd_d[1])], [h * qd_d[0], 0.0]])
        want = np.array([0.1, 0.2]) * ((qd_d - qd_hat) + 5.0 * (q_d - q_hat)) + M @ qdd_d + C @ qd_d
        np.testing.assert_allclose(ctrl.command(0.0, q_d, qd_d, qdd_d, q_hat, qd_hat), want, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("omega,phase", [(0.15, 0.0), ([0.15, 0.4], [0.0, 1.0])])
def test_trajectory_stacked_equals_the_formula(omega, phase):
    from cloud_node.trajectory import Sinusoid

    traj = Sinusoid([0.2, 0.1], omega, phase, offset=[0.05, -0.02])
    out = np.zeros(6)
    for t in np.linspace(0.0, 60.0, 37):
        w, p = np.broadcast_to(omega, 2), np.broadcast_to(phase, 2)
        a, o = np.array([0.2, 0.1]), np.array([0.05, -0.02])
        want = np.concatenate([o + a * np.sin(w * t + p), a * w * np.cos(w * t + p), -a * w * w * np.sin(w * t + p)])
        np.testing.assert_allclose(traj.stacked(t, out), want, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(np.concatenate(traj(t)), want, rtol=1e-13, atol=1e-16)
