"""The Kalman predictor (cloud_node/predictors/kalman.py) against slow, obvious references written out here: a
plain numpy Kalman filter per joint (model-free), a numpy extended Kalman filter on the two-link arm (model-based,
its Jacobian by complex steps), each fed the measurements in sample-time order, as if none were late."""

import bisect

import numpy as np
import pytest

from cloud_node.command_log import log_entry, new_command_log
from cloud_node.model import TwoLinkArm
from cloud_node.predictors import history_capacity, tick
from cloud_node.predictors.kalman import KalmanPredictor
from cloud_node.predictors.kalman import INITIAL_STD, fd_jacobian, two_link_jacobian
from delaylab import scenario
from delaylab.runners import lockstep

QC, R = 10.0, 1e-4  # the schema's defaults: jerk density [rad^2/s^5], measurement std [rad]
QC_ARM = 0.01  # the model-based tests' white acceleration density [rad^2/s^3]: the model is exact
T = 1e-3  # tick [s]


def motion(t):
    """A known motion of two joints."""
    t = np.asarray(t, float)
    return np.stack([0.3 * np.sin(2.0 * t) + 0.1, -0.2 * np.cos(3.0 * t) + 0.05 * t], axis=-1)


# -- the model-free reference: n independent constant-acceleration filters


def F(h):
    return np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])


def Q(h, qc=QC):
    return qc * np.array([[h**5 / 20, h**4 / 8, h**3 / 6], [h**4 / 8, h**3 / 3, h**2 / 2], [h**3 / 6, h**2 / 2, h]])


class FreeReference:
    """Per joint: z = [q, qd, qdd], predict to each sample time, update with H = [1, 0, 0], R = r^2 (Joseph form)."""

    def __init__(self, q0, qd0, t0, qc=QC, r=R, std0=INITIAL_STD):
        n = len(q0)
        self.z = [np.array([q0[j], qd0[j], 0.0]) for j in range(n)]
        self.P = [np.diag(np.square(std0)) for _ in range(n)]
        self.t, self.qc, self.r = t0, qc, r

    def fuse(self, s, y):
        h = s - self.t
        H = np.array([[1.0, 0.0, 0.0]])
        for j in range(len(self.z)):
            z, P = F(h) @ self.z[j], F(h) @ self.P[j] @ F(h).T + Q(h, self.qc)
            S = H @ P @ H.T + self.r**2
            K = P @ H.T / S
            self.z[j] = z + (K * (y[j] - H @ z)).ravel()
            A = np.eye(3) - K @ H  # Joseph form: accurate under the wide initial covariance
            self.P[j] = A @ P @ A.T + self.r**2 * K @ K.T
        self.t = s

    def at(self, t):
        """[q; qd] predicted at t (the filter itself stays at its last sample)."""
        z = np.array([F(t - self.t) @ zj for zj in self.z])
        return np.concatenate([z[:, 0], z[:, 1]])

    def covariance_at(self, t):
        h = t - self.t
        return [F(h) @ P @ F(h).T + Q(h, self.qc) for P in self.P]


def free_block(pred, j):
    """Joint j's 3x3 covariance of the predictor's current state."""
    b, p = pred.bank, pred.index
    return b.kf_P[p, b.kf_n[p] - 1, 9 * j:9 * j + 9].reshape(3, 3)


def test_model_free_in_sequence_is_the_plain_kalman_filter():
    """A constant delay, one measurement per tick: the estimate at every tick is the textbook filter's."""
    rng = np.random.default_rng(3)
    D, duration = 0.0237, 3.0
    pred = KalmanPredictor("kf", 2, process_noise=QC, measurement_noise=R, history_s=0.5)
    q0, qd0 = np.array([0.05, -0.1]), np.array([0.2, 0.0])
    pred.reset(0.0, q0, qd0)
    ref = FreeReference(q0, qd0, 0.0)
    worst = 0.0
    for k in range(1, int(round(duration / T)) + 1):
        t = k * T
        pred.advance_to(t, np.zeros(2))
        s = t - D
        if s >= 0.0:
            y = motion(s) + rng.normal(0.0, R, 2)
            pred.correct(t, s, y)
            ref.fuse(s, y)
        worst = max(worst, np.max(np.abs(pred.x - ref.at(t))))
        assert np.max(np.abs(pred.x - ref.at(t))) < 1e-10, (k, pred.x, ref.at(t))
    assert pred.stale_measurements == 0
    for j, P in enumerate(ref.covariance_at(t)):
        np.testing.assert_allclose(free_block(pred, j), P, rtol=1e-8, atol=1e-16)
    # it tracks: a delay of 24 ms removed to well within a milliradian
    assert np.max(np.abs(pred.q_hat - motion(t))) < 1e-3
    # the past stayed bounded by its capacity (history_s = 0.5 s at 1 ms: compacted several times)
    assert pred.bank.kf_n[0] <= history_capacity(0.5, T)


def shuffled_arrivals(rng, sample_times, max_delay, T=T):
    """Tick index -> the measurements (indices) that arrive then, in a shuffled order within the tick."""
    arrive = np.ceil((sample_times + rng.uniform(0.0, max_delay, len(sample_times))) / T - 1e-9).astype(int)
    out = {}
    for i in rng.permutation(len(sample_times)):
        out.setdefault(int(arrive[i]), []).append(int(i))
    return out


@pytest.mark.parametrize("offset", [0.0, 0.0004], ids=["on_ticks", "between_ticks"])
def test_out_of_sequence_measurements_give_the_in_order_estimate(offset):
    """Measurements every tick (on the tick times, or between them), each with its own delay, arriving out of
    order: once every one has arrived the estimate is the in-order filter's; one older than the past is stale."""
    rng = np.random.default_rng(7)
    history_s, max_delay = 0.5, 0.3
    samples = np.arange(0, 1500) * T + offset
    ys = motion(samples) + rng.normal(0.0, R, (len(samples), 2))
    arrivals = shuffled_arrivals(rng, samples, max_delay)
    pred = KalmanPredictor("kf", 2, process_noise=QC, measurement_noise=R, history_s=history_s)
    pred.reset(0.0, np.zeros(2), np.zeros(2))
    late = 0
    newest = -np.inf
    last_tick = max(arrivals) + 5
    for k in range(0, last_tick + 1):
        t = k * T
        pred.advance_to(t, np.zeros(2))
        for i in arrivals.get(k, []):
            late += samples[i] < newest
            newest = max(newest, samples[i])
            pred.correct(t, samples[i], ys[i])
    assert late > 500  # most arrived after a newer one
    assert pred.stale_measurements == 0
    ref = FreeReference(np.zeros(2), np.zeros(2), 0.0)
    for s, y in zip(samples, ys):
        ref.fuse(s, y)
    t = last_tick * T
    np.testing.assert_allclose(pred.x, ref.at(t), rtol=0, atol=1e-9)
    for j, P in enumerate(ref.covariance_at(t)):
        np.testing.assert_allclose(free_block(pred, j), P, rtol=1e-7, atol=1e-15)

    # Older than history_s: stale, and nothing changes.  So is a second measurement at a fused sample time.
    before = pred.x.copy()
    pred.correct(t, t - history_s - 0.01, motion(t - history_s - 0.01))
    assert pred.stale_measurements == 1
    pred.correct(t, samples[-1], ys[-1] + 0.01)
    assert pred.stale_measurements == 2
    np.testing.assert_array_equal(pred.x, before)
    # One just inside the horizon is fused.
    s = t - history_s + 0.01013  # between the samples
    pred.correct(t, s, motion(s))
    assert pred.stale_measurements == 2 and not np.array_equal(pred.x, before)


def test_a_measurement_before_the_reset_is_stale():
    pred = KalmanPredictor("kf", 1)
    pred.reset(1.0, [0.0], [0.0])
    pred.advance_to(1.01, [0.0])
    pred.correct(1.01, 0.999, [0.1])
    assert pred.stale_measurements == 1
    pred.correct(1.01, 1.0, [0.1])  # at the reset's time: fused
    assert pred.stale_measurements == 1 and pred.q_hat[0] > 0.05


def test_a_measurement_ahead_of_the_row_moves_it_forward():
    """Called with a sample time after the row's time (a caller without ticks), the filter moves to it."""
    pred = KalmanPredictor("kf", 1)
    pred.reset(0.0, [0.0], [0.0])
    ref = FreeReference([0.0], [0.0], 0.0)
    for s in (0.01, 0.02, 0.035):
        y = motion(s)[:1]
        pred.correct(s, s, y)
        ref.fuse(s, y)
        assert pred.bank.t[0] == s
    np.testing.assert_allclose(pred.x, ref.at(0.035), atol=1e-10)


# -- the model-based reference: an EKF on the two-link arm, its Jacobian by complex steps


ARM = TwoLinkArm()


def f_arm(q, qd, u):
    """M(q)^-1 (u - C(q, qd) qd) with M, C as printed in Section 5; complex-safe."""
    m1, m2, l1, l2 = ARM.m1, ARM.m2, ARM.l1, ARM.l2
    c2, h = np.cos(q[1]), l1 * l2 * m2 * np.sin(q[1])
    M = np.array([[(2 * l1 * c2 + l2) * l2 * m2 + l1**2 * (m1 + m2), l2**2 * m2 + l1 * l2 * m2 * c2],
                  [l2**2 * m2 + l1 * l2 * m2 * c2, l2**2 * m2 + 0 * c2]])
    C = np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0 * h]])
    return np.linalg.solve(M, u - C @ qd)


def jacobian(x, u):
    """df/dx, x = [q; qd], by complex steps (exact to rounding)."""
    J = np.zeros((2, 4))
    for k in range(4):
        xc = x.astype(complex)
        xc[k] += 1e-30j
        J[:, k] = np.imag(f_arm(xc[:2], xc[2:], u)) / 1e-30
    return J


class Commands:
    """The torques sent at the tick times; command j acts from t_j + d (d: the delay estimated)."""

    def __init__(self):
        self.t, self.tau = [], []

    def at(self, when, d):
        j = bisect.bisect_right(self.t, when, key=lambda tj: tj + d) - 1
        return np.zeros(2) if j < 0 else self.tau[j]


class EkfReference:
    """z = [q; qd]; each span split into equal semi-implicit Euler sub-steps <= idt, the torque of a sub-step the
    command in force at its midpoint; update with H = [I 0], R = r^2 I (Joseph form)."""

    def __init__(self, q0, qd0, t0, idt, qc=QC_ARM, r=R, std0=INITIAL_STD):
        self.z = np.concatenate([q0, qd0]).astype(float)
        self.P = np.diag(np.square([std0[0]] * 2 + [std0[1]] * 2))
        self.t, self.idt, self.qc, self.r = t0, idt, qc, r

    def propagate(self, z, P, t0, t1, cmds, d):
        span = t1 - t0
        if span <= 0:
            return z, P
        steps = 1 if span <= self.idt * (1 + 1e-9) else int(np.ceil(span / self.idt - 1e-9))
        h = span / steps
        I2 = np.eye(2)
        for k in range(steps):
            u = cmds.at(t0 + (k + 0.5) * h, d)
            J = jacobian(z, u)
            A, B = J[:, :2], J[:, 2:]
            Phi = np.block([[I2 + h * h * A, h * (I2 + h * B)], [h * A, I2 + h * B]])
            Qd = self.qc * np.block([[h**3 / 3 * I2, h**2 / 2 * I2], [h**2 / 2 * I2, h * I2]])
            qd = z[2:] + h * f_arm(z[:2], z[2:], u)
            z = np.concatenate([z[:2] + h * qd, qd])
            P = Phi @ P @ Phi.T + Qd
        return z, P

    def through(self, z, P, t0, t1, grid, cmds, d):
        """Propagated from t0 to t1 stopping at every time of ``grid`` in between (the tick times)."""
        for g in [g for g in grid if t0 < g < t1] + [t1]:
            z, P = self.propagate(z, P, t0, g, cmds, d)
            t0 = g
        return z, P

    def fuse(self, s, y, grid, cmds, d):
        self.z, self.P = self.through(self.z, self.P, self.t, s, grid, cmds, d)
        H = np.hstack([np.eye(2), np.zeros((2, 2))])
        S = H @ self.P @ H.T + self.r**2 * np.eye(2)
        K = self.P @ H.T @ np.linalg.inv(S)
        self.z = self.z + K @ (y - H @ self.z)
        A = np.eye(4) - K @ H  # Joseph form
        self.P = A @ self.P @ A.T + self.r**2 * K @ K.T
        self.t = s

    def at(self, t, grid, cmds, d):
        return self.through(self.z, self.P, self.t, t, grid, cmds, d)[0]


def arm_motion(ticks, torques, dt=1e-4):
    """q of the arm under u_k over [t_k, t_k+1) (zero command delay), fine semi-implicit Euler; a function of t
    on a fine grid."""
    q, qd = np.array([0.1, -0.2]), np.array([0.0, 0.3])
    fine_t, fine_q = [0.0], [q.copy()]
    sub = int(round(T / dt))
    for k in range(len(ticks)):
        for _ in range(sub):
            qd = qd + dt * ARM.forward_dynamics(q, qd, torques[k])
            q = q + dt * qd
            fine_t.append(fine_t[-1] + dt)
            fine_q.append(q.copy())
    fine_t, fine_q = np.array(fine_t), np.array(fine_q)
    return lambda t: np.array([np.interp(t, fine_t, fine_q[:, j]) for j in range(2)])


def drive_model_based(order, duration=0.6, lag=23, delta=3e-4, idt=4e-4, history_s=0.5, seed=5):
    """The model-based predictor on the arm through the tick kernels, with its own command log: tick k advances,
    takes the measurements arriving (sample time t_j + delta, reported with the command j in force then), then
    sends u_k.  ``order``: "in_sequence" (measurement j arrives at tick j + lag) or "shuffled" (random delays)."""
    rng = np.random.default_rng(seed)
    n_ticks = int(round(duration / T))
    ticks = np.arange(n_ticks + 1) * T
    torques = np.stack([0.05 * np.sin(3 * ticks), 0.02 * np.cos(2 * ticks)], axis=1)
    q_true = arm_motion(ticks, torques)
    samples = ticks[: n_ticks - lag - 40] + delta
    ys = np.array([q_true(s) for s in samples]) + rng.normal(0.0, R, (len(samples), 2))
    if order == "in_sequence":
        arrivals = {j + lag: [j] for j in range(len(samples))}
    else:
        arrivals = shuffled_arrivals(rng, samples, 0.03)
    pred = KalmanPredictor("kfm", 2, model=ARM, process_noise=QC_ARM, measurement_noise=R, history_s=history_s,
                           integration_dt=idt)
    q0, qd0 = np.array([0.0, 0.0]), np.array([0.0, 0.0])
    pred.reset(0.0, q0, qd0)
    cmds = tuple(new_command_log(4096, 2))
    estimates = []
    for k, t in enumerate(ticks):
        tick.advance_row_entry(pred.bank, 0, float(t), np.zeros(2), pred._model, cmds)
        for j in arrivals.get(k, []):
            tick.correct_row_entry(pred.bank, 0, float(samples[j]), ys[j], j, pred._model, cmds)
        estimates.append(pred.x.copy())
        log_entry(cmds, float(t), torques[k])
    return pred, ticks, torques, samples, ys, arrivals, np.array(estimates), q_true, q0, qd0, idt


def test_f_arm_is_the_cloud_model():
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, qd, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        np.testing.assert_allclose(f_arm(q, qd, u), ARM.forward_dynamics(q, qd, u), rtol=1e-13, atol=1e-13)


def test_the_jacobians_are_the_complex_step_ones():
    """The two-link arm's Jacobian as written out (what the filter uses) and by central differences (for any
    other model) against complex steps."""
    rng = np.random.default_rng(1)
    model = ARM.kernel_model
    for _ in range(20):
        x, u = rng.normal(0.0, 1.5, 4), rng.normal(0.0, 1.0, 2)
        exact = jacobian(x, u)
        f, J = ARM.forward_dynamics(x[:2], x[2:], u), np.zeros(8)
        two_link_jacobian(model.params, x[:2].copy(), x[2:].copy(), f, J)
        np.testing.assert_allclose(J.reshape(2, 4), exact, rtol=1e-12, atol=1e-12)
        fd_jacobian(model, x.copy(), 2, u, J, np.zeros(8))
        np.testing.assert_allclose(J.reshape(2, 4), exact, rtol=1e-8, atol=1e-8)


def test_model_based_is_the_extended_kalman_filter():
    """Constant delay, known torques, the commands' delay estimated from the reported ones: the estimate at every
    tick is the numpy EKF's (to 1e-9: rounding, the Jacobian written out against complex steps)."""
    pred, ticks, torques, samples, ys, arrivals, estimates, q_true, q0, qd0, idt = drive_model_based("in_sequence")
    assert pred.stale_measurements == 0
    assert pred.bank.command_delay[0] == pytest.approx(3e-4, abs=1e-15)
    ref = EkfReference(q0, qd0, 0.0, idt)
    cmds = Commands()
    grid = list(ticks)
    d = 0.0  # the delay estimated from the newest measurement (none yet)
    for k, t in enumerate(ticks):
        for j in arrivals.get(k, []):
            d = max(0.0, samples[j] - ticks[j])  # it reports command j in force
            ref.fuse(samples[j], ys[j], grid, cmds, d)
        est = ref.at(t, grid, cmds, d)
        assert np.max(np.abs(estimates[k] - est)) < 1e-9, (k, estimates[k], est)
        cmds.t.append(t)
        cmds.tau.append(torques[k])
    # and it tracks the arm while measurements come, to what the measurement noise allows (the velocity's
    # steady-state std, about 9e-3 rad/s here, times the 23 ms delay)
    late = (ticks > 0.3) & (ticks <= samples[-1] + 23 * T)
    err = np.array([e[:2] - q_true(t) for e, t in zip(estimates[late], ticks[late])])
    assert np.sqrt(np.mean(err**2)) < 3e-4 and np.max(np.abs(err)) < 1e-3


def test_model_based_out_of_sequence_gives_the_in_order_estimate():
    pred, ticks, torques, samples, ys, arrivals, estimates, q_true, q0, qd0, idt = drive_model_based("shuffled")
    assert pred.stale_measurements == 0
    d = pred.bank.command_delay[0]
    ref = EkfReference(q0, qd0, 0.0, idt)
    cmds = Commands()
    cmds.t, cmds.tau = list(ticks[:-1]), list(torques[:-1])  # every command sent before the last tick
    for s, y in zip(samples, ys):
        ref.fuse(s, y, list(ticks), cmds, d)
    np.testing.assert_allclose(estimates[-1], ref.at(ticks[-1], list(ticks), cmds, d), rtol=0, atol=1e-9)


# -- in the loop


KALMAN_SHADOWS = "shadows=[{kind: kalman, name: kf}, {kind: kalman, name: kfm, f: model_based}]"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_in_the_loop_the_kalman_shadows_track(paper_yaml):
    """On the paper's scenario the shadows fuse every measurement the receiver holds, none stale; with the
    ``arrival`` receiver and duplicates, late ones too (tests/test_engines.py holds the engines to each other)."""
    for extra in ([], ["cloud.receiver=arrival", "network.measurement.duplicate=0.2"]):
        res = lockstep.run(scenario.load(paper_yaml, ["duration_s=6", "metrics.transient_s=3", KALMAN_SHADOWS,
                                                      *extra]))
        assert res.metrics["engine"] == "compiled"
        for p in res.cloud.shadows:
            assert p.stale_measurements == 0
            assert res.metrics["shadow"][p.name]["prediction_rms"] < 1e-3, (extra, p.name)
