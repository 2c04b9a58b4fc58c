"""The network shim process: the scenario's delay channels, in wall-clock time, between robot and cloud.

    joint_state/raw --(network.measurement)--> joint_state
    torque/raw      --(network.command)------> torque

The channels are the lockstep's (``build.make_fault_channels(sc)``, without the shim's own restarts), a pair
per robot served (a fleet's robots each have their own delay processes and
epoch; times are each robot's own).  A message enters its channel at its
sender's stamp t_send (``realtime.shim_delay_from: send``, the default; never
later than its arrival), so it leaves at t_send + delay as in lockstep and the
link into the shim costs nothing unless it takes longer than the delay; or at
the instant it reached the shim (``arrival``), for peers without a shared clock.  Each buffer is decoded only to validate it (drops are counted by
reason); the original bytes are forwarded.

Arrivals go into their channel on zenoh's callback thread, so the loop never
polls: it sleeps until the earliest delivery any channel holds, and a callback
that queues an earlier one wakes it.  At 1 kHz each way that is one wake-up per
delivery, on time, where a fixed poll wakes more often and delivers up to a
poll period late.  The loop and zenoh's I/O threads run in SCHED_FIFO
(``realtime.shim_priority``, ``realtime.io_priority``) when allowed, so the
emulated network keeps its timing while the cloud computes; rows and the
recording are written on a thread of their own, at the lowest SCHED_FIFO priority.
Run as ``python -m delaylab.shim SCENARIO ...``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges import telemetry
from delaylab.edges.sched import set_fifo_priority
from delaylab.edges.transport import Inbox
from delaylab.results.exits import EXIT_FAILED, EXIT_OK
from delaylab.results.summary import channel_table
from delaylab.runtime.clock import tune_for_realtime
from delaylab.runtime.process import END_GRACE_S, SHIM_OUTLIVES_S, Member, Process, run_process
from delaylab.scenario import build

CHANNELS = ("measurement", "command")
KINDS = (JointState, TorqueCommand)
DELAY_KEYS = tuple(telemetry.shim_path(name, "delay") for name in CHANNELS)
# The cumulative impairment counters the recording shows per channel, as lockstep's (runners.python_loop.IMPAIRMENTS).
IMPAIRMENTS = ("lost", "duplicated", "reordered")
COUNT_KEYS = tuple(tuple((c, telemetry.shim_counts_path(name, c)) for c in IMPAIRMENTS) for name in CHANNELS)
# The loop wakes at least this often to notice a stop, a robot's end or epoch, and epoch re-announcements [s].
MAX_WAIT_S = 0.02
EPOCH_CHECK_S = 1.0
BOOKS_PERIOD_S = 0.05  # how often the books thread writes the deliveries queued meanwhile [s]
BOOKS_PRIORITY = 1  # the books thread's SCHED_FIFO priority when the loop has one (see Books._run)


class Scheduler:
    """The lock every channel is used under, and the loop's timed wait on it.

    ``wake_at`` is the wall-clock time (``time.time()``) the loop sleeps until,
    -inf while it is busy, so an arrival wakes it only when due sooner.
    """

    def __init__(self) -> None:
        self.cond = threading.Condition(threading.Lock())
        self.wake_at = -math.inf


class Lane:
    """One direction of one robot through the shim: raw key in, delay channel, delayed key out.

    It is the subscriber's inbox: :meth:`put` runs on zenoh's thread and sends
    the message into the channel at once.  Until the robot's epoch is known
    (:meth:`start`) arrivals are only queued.
    """

    def __init__(self, robot: ShimmedRobot, c: int, sched: Scheduler):
        self.robot, self.c, self.sched = robot, c, sched
        self.member = robot.member
        self.kind = KINDS[c]
        self.channel = robot.channels[c]
        self.key_in, self.key_out = robot.inputs[c], robot.outputs[c]
        self.delay_key = DELAY_KEYS[c]
        self.live = False
        self.closed = False  # the shim's run has ended: its channels' counts are final
        self._backlog: list[tuple[float, bytes]] = []
        self._from_send = robot.member.proc.rt.shim_delay_from == "send"
        self.max_age_s = robot.member.proc.rt.shim_max_age_s  # older on arrival: dropped as stale
        self._last_from = -math.inf

    def start(self) -> None:
        with self.sched.cond:
            self.live = True
            backlog, self._backlog = self._backlog, []
            self._send(backlog)

    def put(self, item: tuple[float, bytes]) -> None:
        """Subscriber callback: ``(time.time() at arrival, payload)`` into the channel."""
        with self.sched.cond:
            if self.closed:
                self.member.drops.add("after_end", f"{self.key_in}: reached the shim after its run ended")
            elif self.live:
                self._send([item])
            else:
                self._backlog.append(item)

    def _send(self, items: list[tuple[float, bytes]]) -> None:
        if not items:
            return
        member, channel = self.member, self.channel
        from_send = self._from_send
        for t_in, msg, payload in member.accept(items, self.kind, member.run_time(), self.max_age_s):
            # Never from later than the arrival (a stamp ahead of the shim's clock would hold this message, and,
            # through the next line, every later one); nondecreasing, as channels need (zenoh may run callbacks
            # on several threads).
            t_from = self._last_from = max(min(msg.t_send, t_in) if from_send else t_in, self._last_from)
            channel.send((msg.seq, msg.t_sample, t_in, t_from, payload), t_from)
        arrival = channel.next_arrival()
        sched = self.sched
        if arrival is not None and arrival + member.epoch_unix_s < sched.wake_at:
            sched.wake_at = -math.inf
            sched.cond.notify()


class ShimmedRobot:
    """One robot's two channels (its own delay processes, seeded by its scenario), lanes and rows."""

    def __init__(self, proc: Process, member: Member, sched: Scheduler):
        self.member = member
        self.sched = sched
        keys = member.keys
        # The scenario's partitions and delay spikes are this channel's to emulate; its restarts are `up`'s kills.
        self.channels = build.make_fault_channels(member.sc, restarts=False)
        self.inputs, self.outputs = (keys.joint_state_raw, keys.torque_raw), (keys.joint_state, keys.torque)
        self.lanes = [Lane(self, c, sched) for c in (0, 1)]
        if member.sc.faults:  # in its checkpoints too: a shim killed later still counts them
            member.more_traffic = lambda: {"faults_lost": {name: {str(i): int(n) for i, n in enumerate(ch.faults_lost)}
                                                           for name, ch in zip(CHANNELS, self.channels)}}
        for lane in self.lanes:
            member.subscribe_stamped(lane.key_in, lane)
        self.epochs = Inbox(maxlen=8)
        member.subscribe_stamped(keys.epoch, self.epochs)
        self.logger = proc.live_logger(member=member)
        self.recording = proc.rec is not None
        self.rows = member.rows("", [("channel", 0), ("seq", 0), ("t_sample", 0), ("t_in", 0), ("t_from", 0), ("t_out", 0)])
        self.end = member.sc.duration_s + END_GRACE_S + SHIM_OUTLIVES_S
        self.started = False
        self.finished = False
        member.go_live()  # last, ready: the robot starts its clock once it sees the shim and the cloud

    def start(self, epoch_unix_s: float) -> None:
        self.member.set_epoch(epoch_unix_s)
        for lane in self.lanes:
            lane.start()
        self.started = True

    def log_counts(self) -> None:
        """The channels' cumulative impairment counts into the recording, at the robot's run time now."""
        if not (self.started and self.recording):
            return
        now = self.member.run_time()
        with self.sched.cond:  # the channels are used under it (counting the reordered copies updates the book)
            counts = {key: getattr(channel, c) for channel, keys in zip(self.channels, COUNT_KEYS) for c, key in keys}
        self.logger.log_tick(now, **counts)

    def finish(self) -> None:
        """The channels' final counts; under the scheduler's lock, so that a message arriving later is counted
        (a drop for ``after_end``) and not sent into a channel whose counts are written."""
        for lane in self.lanes:
            lane.closed = True
        stats = {name: ch.stats() for name, ch in zip(CHANNELS, self.channels)}
        self.member.status.update(completed=self.finished and self.started, channels=stats)
        self.member.log.info("shim done:\n%s", channel_table(stats))


class Books:
    """Rows and the live recording of every delivery, and the channels' impairment counts, written on a thread
    of their own.

    A Rerun flush takes milliseconds (and a row-file flush up to one): in the
    loop it would hold back every delivery due meanwhile.  The loop only
    appends ``(lane, seq, t_sample, t_in, t_from, t_out)`` to a deque: t_in is when the message
    reached the shim, t_from the time its delay counts from (t_send or t_in), t_out its delivery.
    The counts are read once a period (20 Hz, as lockstep samples them), under the channels' lock.
    """

    def __init__(self, period_s: float = BOOKS_PERIOD_S, priority: int = 0, robots: Iterable[ShimmedRobot] = ()):
        self._robots = list(robots)
        self._period_s = period_s
        self._priority = priority
        self._queue: deque = deque()
        self.add = self._queue.append
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="shim-books", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        # SCHED_FIFO at the lowest priority (best effort): still below the loop and the I/O threads, but never
        # preempted by other processes' ordinary threads while it holds the GIL they wait for.
        if self._priority > 0:
            set_fifo_priority([0], self._priority)
        while not self._stop.wait(self._period_s):
            self._write()
        self._write()

    def _write(self) -> None:
        pop = self._queue.popleft
        while self._queue:
            lane, seq, t_sample, t_in, t_from, t_out = pop()
            robot = lane.robot
            robot.rows.add(lane.c, seq, t_sample, t_in, t_from, t_out)
            robot.logger.log_tick(t_out, **{lane.delay_key: t_out - t_from})
        for robot in self._robots:
            robot.log_counts()

    def close(self) -> None:
        """Write what is queued and stop the thread."""
        self._stop.set()
        self._thread.join()


def run(proc: Process) -> int:
    proc.warm_up()
    rt = proc.rt
    sched = Scheduler()
    robots = [ShimmedRobot(proc, m, sched) for m in proc.members]
    # Wait for the first robot's epoch; the others' are picked up as they come.
    first = None
    deadline = time.monotonic() + rt.startup_timeout_s
    while first is None and not proc.stop.is_set() and time.monotonic() < deadline:
        for r in robots:
            epochs = r.member.epochs(r.epochs)
            if epochs:
                first = epochs[0]
                r.start(first)
                break
        else:
            proc.stop.wait(0.01)
    if first is None:
        if proc.stop.is_set():
            return EXIT_OK
        proc.log.error("no epoch from %s within %.0f s", ", ".join(m.id for m in proc.members), rt.startup_timeout_s)
        return EXIT_FAILED

    books = Books(priority=BOOKS_PRIORITY if rt.shim_priority > 0 else 0, robots=robots)
    try:
        deliver(proc, robots, sched, books)
    finally:
        books.close()
    with sched.cond:
        for r in robots:
            r.finish()
    return EXIT_OK if all(r.started for r in robots) or proc.stop.is_set() else EXIT_FAILED


def deliver(proc: Process, robots: list[ShimmedRobot], sched: Scheduler, books: Books) -> None:
    """The loop: deliver what is due, sleep until the next delivery, until every robot's run has ended."""
    rt = proc.rt
    # Last, after the books thread started: threads started from now on would inherit SCHED_FIFO.
    refused = tune_for_realtime(fifo_priority=rt.shim_priority)
    if refused:
        proc.log.info("%s: delivering with normal scheduling", refused)
    proc.status["shim_fifo_priority"] = 0 if refused else rt.shim_priority
    refused = proc.link.raise_io_priority(rt.io_priority)
    if refused:
        proc.log.info("%s: zenoh I/O threads under normal scheduling", refused)
    proc.status["io_fifo_priority"] = 0 if refused else rt.io_priority
    publish, add, cond, clock = proc.link.publish, books.add, sched.cond, time.time
    next_epoch_check = clock() + EPOCH_CHECK_S
    epoch_given_up = time.monotonic() + rt.startup_timeout_s  # for a fleet's robots that never announce one
    while not proc.stop.is_set():
        wall = clock()
        for r in robots:
            if not r.started and not r.finished:
                epochs = r.member.epochs(r.epochs)
                if epochs:
                    r.start(epochs[0])
                elif time.monotonic() > epoch_given_up:
                    r.member.log.error("no epoch from robot %s within %.0f s", r.member.id, rt.startup_timeout_s)
                    r.member.status["error"] = "no epoch"
                    r.finished = True
            elif not r.finished and wall - r.member.epoch_unix_s > r.end:
                r.finished = True
        if all(r.finished for r in robots):
            break
        lanes = [lane for r in robots if r.started and not r.finished for lane in r.lanes]
        if wall > next_epoch_check:
            for r in robots:
                if r.started:
                    r.member.check_epoch(r.epochs)
            next_epoch_check = wall + EPOCH_CHECK_S
        with cond:
            wall = clock()
            due = []
            wake = wall + MAX_WAIT_S
            for lane in lanes:
                epoch = lane.member.epoch_unix_s
                now = wall - epoch
                batch = lane.channel.deliver(now)
                if batch:
                    due.append((lane, now, batch))
                arrival = lane.channel.next_arrival()
                if arrival is not None and arrival + epoch < wake:
                    wake = arrival + epoch
            if not due:
                sched.wake_at = wake
                cond.wait(wake - wall)
                sched.wake_at = -math.inf
        for lane, now, batch in due:
            key = lane.key_out
            for seq, t_sample, t_in, t_from, payload in batch:
                publish(key, payload)
                add((lane, seq, t_sample, t_in, t_from, now))


def main(argv: list[str] | None = None) -> int:
    return run_process("shim", "python -m delaylab.network.shim", "The network shim: delay channels over Zenoh.", run, argv)


if __name__ == "__main__":
    sys.exit(main())
