"""The cloud process: the lockstep's CloudNode, one per robot served, ticking at ``cloud.rate_hz``.

It waits for a robot's epoch, then ticks at t_j = j / rate_hz on the time base
of the first robot whose epoch arrived, with now = time.time() - epoch for each
robot (a fleet's robots each keep their own epoch; one robot alone ticks exactly
on its own grid, as the lockstep runner does).  A robot that ran without this
cloud (its clock had started when the cloud learned its epoch, or the cloud's
first tick is past the watchdog timeout: ``Member.joins_running``) is being
joined (or rejoined, after a crash): its node starts with ``cloud.start(now,
None)`` and re-initialises its predictors from the next measurement, sending
zero torque until then.  Each command carries this process's incarnation as its
source, so the robot obeys a restarted cloud from its first command.  The cloud
sleeps to its deadlines without spinning: its lateness only adds to a delay the
predictor is there to absorb, and the spare core is the robots'.
"""

from __future__ import annotations

import math
import time
from functools import partial

import numpy as np

from delaylab.core.messages import JointState
from delaylab.edges.transport import Inbox
from delaylab.edges.wire import encode
from delaylab.results.divergence import diverged
from delaylab.results.exits import EXIT_FAILED, EXIT_OK
from delaylab.results.summary import counts_text, overruns_text
from delaylab.runtime.clock import Pacer, RunClock, tune_for_realtime
from delaylab.runtime.process import END_GRACE_S, Member, Process, run_process
from delaylab.scenario import build
from delaylab.scenario.faults import clock_faults, node_time

# Shadows are checked for divergence (and retired) every this many ticks, as in the lockstep runner.
EPOCH_CHECK_EVERY = 1000
# The recording's prediction errors reach back this far at most [s]: older measurements are not set against
# the predictions (a sample's age is bounded by the predictors' history_s anyway).
PREDICTION_TRAIL_S = 5.0


class PredictionTrail:
    """The predictions of the cloud's recent ticks, for the recording's prediction error e1 = q - q_hat.

    Only the robot knows the true q and only the cloud q_hat: they meet here, when a measurement arrives,
    a delay after its sample time.  Its q is set against each predictor's q_hat at the sample time, linear
    between the two ticks around it (as collect merges the cloud's rows onto the robot's steps; across a stall
    of the cloud, where collect holds the last tick or leaves a gap, still linear), and e1 is logged at the
    sample time.  A ring of ``span_s`` of ticks; writing one costs ~1 us per predictor.
    """

    def __init__(self, predictors, rate_hz: float, span_s: float):
        self._predictors = list(predictors)
        self._size = math.ceil(span_s * rate_hz) + 2
        self._t = np.zeros(self._size)
        self._q_hat = np.zeros((self._size, len(self._predictors), len(self._predictors[0].q_hat)))
        self._count = 0  # ticks kept so far; the newest is in slot (count - 1) % size

    def add(self, now: float) -> None:
        """Keep every predictor's q_hat as it stands after the tick at ``now`` (the cloud's rows hold the same)."""
        slot = self._count % self._size
        self._t[slot] = now
        for i, p in enumerate(self._predictors):
            self._q_hat[slot, i] = p.q_hat
        self._count += 1

    def covers(self, t: float) -> bool:
        """Whether ``t`` lies between the oldest tick kept and the newest."""
        if self._count == 0:
            return False
        oldest = self._t[self._count % self._size] if self._count > self._size else self._t[0]
        return oldest <= t <= self._t[(self._count - 1) % self._size]

    def errors(self, t: float, q: np.ndarray) -> np.ndarray:
        """q - q_hat(t) of every predictor, (predictors, n), at a ``t`` the trail :meth:`covers`."""
        count, size, times = self._count, self._size, self._t
        oldest = count % size if count > size else 0
        # The slots in time order are [oldest, size) then [0, oldest): search the part that holds t.
        if oldest and t >= times[0]:
            before = int(np.searchsorted(times[:oldest], t, side="right")) - 1
        else:
            before = oldest + int(np.searchsorted(times[oldest:min(count, size)], t, side="right")) - 1
        after = (before + 1) % size
        q_hat = self._q_hat[before]
        if before != (count - 1) % size and times[after] > times[before]:
            w = (t - times[before]) / (times[after] - times[before])
            q_hat = q_hat + w * (self._q_hat[after] - q_hat)
        return q - q_hat


class ServedRobot:
    """One robot's CloudNode with its inboxes, rows and logger; started once its epoch is known."""

    def __init__(self, proc: Process, member: Member):
        sc, n = member.sc, member.dof
        self.member = member
        self.cloud = build.make_cloud(sc, n)
        self.names = [p.name for p in self.cloud.predictors]
        # A sample older than the shortest predictor history cannot be placed on it: stale.
        self.max_age = min(getattr(spec, "history_s", math.inf) for spec in (sc.predictor, *sc.shadows))
        self.end = sc.duration_s + END_GRACE_S
        self.measurements = Inbox()
        self.epochs = Inbox(maxlen=8)
        member.subscribe_stamped(member.keys.joint_state, self.measurements)
        member.subscribe_stamped(member.keys.epoch, self.epochs)
        # Flushing costs milliseconds per robot whatever it carries (one send per entity): once a second,
        # as the robot does, so the viewer lags by up to 1 s.
        self.logger = proc.live_logger(self.names, self.cloud.predictor.name, flush_interval=1.0, member=member,
                                       blueprint=bool(proc.sc.fleet))
        # The recording's predicted and delayed arms and prediction errors: the cloud knows q_hat and, late, q.
        recording = proc.rec is not None
        self.chain_points = build.make_plant(sc).chain_points if recording else None
        self.trail = PredictionTrail(self.cloud.predictors, sc.cloud.rate_hz,
                                     min(self.max_age, PREDICTION_TRAIL_S)) if recording else None
        self.error_keys = [f"e1_{name}" for name in self.names]
        columns = [("t", 0), ("q_desired", n), ("y", n), ("y_t_sample", 0), ("tau_cmd", n), ("lateness", 0)]
        columns += [(f"{p}_{name}", n) for name in self.names for p in ("q_hat", "qd_hat")]
        self.ticks = member.rows("", columns)
        self.arrivals = member.rows("arrival", [("t", 0), ("t_tick", 0), ("seq", 0), ("t_sample", 0)])
        self.nan_y = np.full(n, np.nan)
        self.hat_keys = [(f"{attr}_{p.name}", p, attr) for p in self.cloud.predictors for attr in ("q_hat", "qd_hat")]
        self.offset: float | None = None  # this robot's run time minus the cloud's base run time [s]
        self.started = self.finished = False  # finished: done with (reached the end, or gave up on)
        self.completed = False  # reached the end of its run
        self.ticks_done = 0
        self.clock = clock_faults(sc.faults, "cloud")  # its clock_offset faults

    def node_time(self, now: float) -> float:
        """This cloud's clock at run time ``now`` (the scenario's clock_offset faults): the node ticks at its
        clock's reading; validation, rows and pacing stay on the shared time base."""
        return node_time(self.clock, "cloud", now)

    def declare_series(self) -> None:
        """Send the recording's styles now, so the first tick does not (~20 ms, far more on a loaded machine)."""
        self.logger.declare(**self._series(self.nan_y, 0.0), **{key: self.nan_y for key in self.error_keys})
        self.logger.declare_arm("predicted", "delayed")

    def _series(self, y, effective_delay: float) -> dict:
        """What the live recording shows of this robot at a tick, by LiveLogger key."""
        cloud = self.cloud
        return dict(q_desired=cloud.q_d, y=y, tau_cmd=cloud.u, effective_delay=effective_delay,
                    **{key: getattr(p, attr) for key, p, attr in self.hat_keys})

    def learn_epoch(self, epoch_unix_s: float, base_epoch_unix_s: float) -> None:
        self.member.set_epoch(epoch_unix_s)
        self.offset = base_epoch_unix_s - epoch_unix_s

    def start(self, now: float) -> None:
        """Start at this robot's run time ``now``: from the scenario's guess at t = 0, from data when joining late."""
        sc, log = self.member.sc, self.member.log
        if self.member.joins_running(now):
            initial = None
            log.info("joining a running robot at t = %.3f s: predictors start from the next measurement", now)
        else:
            n = self.member.dof
            initial = build.initial_predictions(sc, n) if sc.cloud.initialise == "scenario" else None
        self.cloud.start(self.node_time(now), initial)
        self.member.status["started_at_t"] = now
        self.started = True

    def tick(self, now: float, lateness: float, publish) -> None:
        """Measurements in, one CloudNode tick, the command out, rows and the recording written."""
        member, cloud = self.member, self.cloud
        items = self.measurements.drain()
        inbox = []
        if items:
            for t_arrival, m, _ in member.accept(items, JointState, now, self.max_age):
                self.arrivals.add(t_arrival, now, m.seq, m.t_sample)
                inbox.append(m)
        for c in cloud.tick(self.node_time(now), inbox):
            publish(member.keys.torque_raw, encode(c._replace(source=member.proc.incarnation)))
        held = cloud.receiver.held
        y, y_t = (self.nan_y, np.nan) if held is None else (held.q, held.t_sample)
        self.ticks.add(now, cloud.q_d, y, y_t, cloud.u, lateness,
                       *(v for p in cloud.predictors for v in (p.q_hat, p.qd_hat)))
        self.logger.log_tick(now, **self._series(y, now - y_t))
        if self.trail is not None:
            self._record_arms_and_errors(now, y, inbox)
        self.ticks_done += 1
        limit = member.sc.metrics.divergence_limit
        for p in cloud.shadows:
            if p.name not in cloud.retired and (diverged(p.q_hat, limit) or diverged(p.qd_hat, limit)):
                cloud.retire(p.name, now)
                member.log.warning("shadow %s diverged at t = %.3f s: retired", p.name, now)
        if self.ticks_done % EPOCH_CHECK_EVERY == 0:
            member.check_epoch(self.epochs)

    def _record_arms_and_errors(self, now: float, y: np.ndarray, measurements: list) -> None:
        """The predicted and delayed arms at ``now``, and each measurement's prediction errors at its sample time.

        The arms are callables, which the logger calls only when they are due, at its rate (chain_points
        ~17 us); the errors are computed only when due too (the predictors share one interpolation).
        """
        chain = self.chain_points
        self.logger.log_arm(now, predicted=partial(chain, self.cloud.predictor.q_hat), delayed=partial(chain, y))
        trail, logger, keys = self.trail, self.logger, self.error_keys
        trail.add(now)
        for m in measurements:
            if logger.due(m.t_sample, keys[0]) and trail.covers(m.t_sample):
                logger.log_tick(m.t_sample, **dict(zip(keys, trail.errors(m.t_sample, m.q))))

    def finish(self, overruns: int) -> None:
        cloud = self.cloud
        self.member.status.update(completed=self.completed, ticks=self.ticks_done, retired=cloud.retired,
                                  counters={"receiver": cloud.receiver.counters(), "overruns": overruns,
                                            "published": cloud.seq + 1})
        self.member.log.info("cloud done: %d ticks; measurements %s; %s", self.ticks_done,
                             counts_text(cloud.receiver.counters()),
                             overruns_text(overruns, self.ticks_done, 1.0 / self.member.sc.cloud.rate_hz, "tick",
                                           "it skipped to the latest tick due"))


def _first_epoch(proc: Process, robots: list[ServedRobot]) -> tuple[ServedRobot, float] | None:
    """Wait for the first epoch any robot announces, up to the startup timeout; None on timeout or a stop."""
    for r in robots:
        r.member.log.info("waiting for the robot's epoch on %s", r.member.keys.epoch)
    deadline = time.monotonic() + proc.rt.startup_timeout_s
    while not proc.stop.is_set() and time.monotonic() < deadline:
        for r in robots:
            epochs = r.member.epochs(r.epochs)
            if epochs:
                return r, epochs[0]
        proc.stop.wait(0.01)
    return None


def run(proc: Process) -> int:
    proc.warm_up()
    robots = [ServedRobot(proc, m) for m in proc.members]
    period = 1.0 / proc.sc.cloud.rate_hz  # the fleet shares it (scenario.FLEET_SHARED)
    # Before the epoch, which comes only realtime.start_lead_s (0.5 s) ahead of t = 0: a loaded machine has taken
    # over a second for the first styles.  And before SCHED_FIFO: a thread the recording starts now would inherit it.
    for r in robots:
        r.declare_series()
    # Announced only now, ready to tick: the robot starts its clock once it sees the shim and the cloud.
    for r in robots:
        r.member.go_live()
    first = _first_epoch(proc, robots)
    if first is None:
        if proc.stop.is_set():
            return EXIT_OK
        proc.log.error("no epoch from %s within %.0f s", ", ".join(m.id for m in proc.members),
                       proc.rt.startup_timeout_s)
        return EXIT_FAILED
    leader, base_epoch = first
    leader.learn_epoch(base_epoch, base_epoch)

    refused = tune_for_realtime(fifo_priority=proc.rt.cloud_priority)
    if refused:
        proc.log.info("%s: ticking with normal scheduling", refused)
    for m in proc.members:
        m.status["sched_fifo_priority"] = 0 if refused else proc.rt.cloud_priority
    refused = proc.link.raise_io_priority(proc.rt.io_priority)
    if refused:
        proc.log.info("%s: zenoh I/O threads under normal scheduling", refused)
    for m in proc.members:
        m.status["io_fifo_priority"] = 0 if refused else proc.rt.io_priority
    clock = RunClock(base_epoch)
    now = clock()
    # A robot already running is joined at the next tick; otherwise the first tick is at its t = 0.
    j = math.ceil(now / period) if leader.member.joins_running(now) else 0
    pacer = Pacer(clock, spin_s=0.0)
    publish = proc.link.publish
    epoch_given_up = time.monotonic() + proc.rt.startup_timeout_s
    overruns = 0
    while not proc.stop.is_set():
        deadline = j * period
        now = pacer.wait_until(deadline)
        waiting = False
        for i, r in enumerate(robots):
            if r.finished:
                continue
            if r.offset is None:
                epochs = r.member.epochs(r.epochs)
                if epochs:
                    r.learn_epoch(epochs[0], base_epoch)
                elif time.monotonic() < epoch_given_up:
                    waiting = True
                    continue
                else:
                    r.member.log.error("no epoch from robot %s within %.0f s", r.member.id,
                                       proc.rt.startup_timeout_s)
                    r.finished = True
                    r.member.status["error"] = "no epoch"
                    continue
            # A fleet's robots are ticked one after another: each at the time its own tick starts.
            t = (now if i == 0 else clock()) + r.offset
            if t > r.end:
                r.finished = r.completed = True
                continue
            if not r.started:
                if t < 0.0:
                    waiting = True
                    continue
                r.start(t)
            r.tick(t, t - r.offset - deadline, publish)
        if not waiting and all(r.finished for r in robots):
            break
        j += 1
        late = clock() - j * period
        if late > period:
            j += math.floor(late / period)  # skip to the latest tick that is due, as a late process must
            overruns += 1
    for r in robots:
        r.finish(overruns)
    return EXIT_OK if all(r.started for r in robots) or proc.stop.is_set() else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    return run_process("cloud", "python -m cloud_node", "The cloud: predictors and controller, over Zenoh.", run, argv)
