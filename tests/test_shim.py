"""The shim's lanes against a table of arrivals and deliveries: where a message's delay counts from.

The lanes run without zenoh: a stand-in robot gives them a real delay channel and a member that
decodes what arrives, so each case is (sender's stamp, arrival at the shim) in, delivery time out.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from delaylab.core.messages import JointState
from delaylab.edges.sched import set_fifo_priority
from delaylab.edges.wire import decode, encode
from delaylab.network.channel import Channel
from delaylab.network.delay import ConstantDelay
from delaylab.network.shim import BOOKS_PRIORITY, Books, Lane, Scheduler
from delaylab.runtime.validate import Drops

EPOCH = 1000.0  # the robot's t = 0 on the wall clock [s]
DELAY = 0.020  # the channel's constant delay [s]


def lane(delay_from: str) -> Lane:
    def accept(items, kind, now, max_age_s):
        assert max_age_s == 1.0  # realtime.shim_max_age_s: the lane asks Member.accept to drop older samples
        return [(stamp - EPOCH, decode(payload), payload) for stamp, payload in items]

    member = SimpleNamespace(accept=accept, run_time=lambda: 0.0, epoch_unix_s=EPOCH, drops=Drops(logging.getLogger("t")),
                             proc=SimpleNamespace(rt=SimpleNamespace(shim_delay_from=delay_from, shim_max_age_s=1.0)))
    robot = SimpleNamespace(member=member, channels=[Channel(ConstantDelay(DELAY)), None], inputs=("in", None),
                            outputs=("out", None))
    out = Lane(robot, 0, Scheduler())
    out.start()
    return out


def arrive(lane_: Lane, seq: int, t_send: float, t_in: float) -> None:
    """A joint state stamped t_send (= its sample time) reaching the shim at run time t_in."""
    lane_.put((EPOCH + t_in, encode(JointState("arm0", seq, t_send, t_send, np.zeros(2)))))


# (seq, t_send, t_in) in, then per mode (first run time it is due, t_from).  Message 2 left before
# message 1 reached the shim; message 3 is stamped earlier than 2 (a sender's clock step) and keeps
# the lane's send times nondecreasing, as a channel needs; message 4 arrives after its due time and
# leaves at once; message 5 is stamped far ahead of the shim's clock and counts from its arrival, and
# message 6 is not held back by it.
ARRIVALS = [(0, 1.000, 1.004), (1, 1.001, 1.0105), (2, 1.010, 1.0106), (3, 1.009, 1.0107), (4, 1.012, 1.0353),
            (5, 9.000, 1.0354), (6, 1.0355, 1.0356)]
EXPECTED = {
    "send": [(1.020, 1.000), (1.021, 1.001), (1.030, 1.010), (1.030, 1.010), (1.0353, 1.012), (1.0554, 1.0354),
             (1.0555, 1.0355)],
    "arrival": [(1.024, 1.004), (1.0305, 1.0105), (1.0306, 1.0106), (1.0307, 1.0107), (1.0553, 1.0353),
                (1.0554, 1.0354), (1.0556, 1.0356)],
}


@pytest.mark.parametrize("delay_from", ["send", "arrival"])
def test_delay_counts_from_the_senders_stamp_or_the_arrival(delay_from):
    """Arrivals and delivery polls in time order on a 0.1 ms grid, as the shim's callbacks and loop see them."""
    ln = lane(delay_from)
    pending = sorted(ARRIVALS, key=lambda a: a[2])
    delivered = {}
    for t in (np.arange(10000, 10700) * 1e-4).tolist():  # run time 1.0 to 1.07 s
        while pending and pending[0][2] <= t + 1e-12:
            arrive(ln, *pending.pop(0))
        for seq, t_sample, t_in, t_from, _ in ln.channel.deliver(t):
            delivered[seq] = (t, t_sample, t_in, t_from)
    assert sorted(delivered) == [seq for seq, _, _ in ARRIVALS]
    for (seq, t_send, t_in), (due, t_from) in zip(ARRIVALS, EXPECTED[delay_from]):
        t_out, *row = delivered[seq]
        assert t_out == pytest.approx(due, abs=1e-9), f"message {seq}"
        assert row == pytest.approx([t_send, t_in, t_from], abs=1e-9)


def test_what_reaches_a_closed_lane_is_a_counted_drop_not_a_send():
    """After the shim's run has ended (its channels' counts are final) an arrival is the drop after_end."""
    ln = lane("send")
    arrive(ln, 0, 1.0, 1.001)
    ln.closed = True  # as ShimmedRobot.finish does, under the scheduler's lock
    arrive(ln, 1, 1.001, 1.002)
    assert ln.channel.stats()["sent"] == 1 and ln.member.drops.snapshot() == {"after_end": 1}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO is Linux's")
def test_books_thread_runs_in_fifo_at_the_lowest_priority_only_when_asked():
    """The books thread takes the GIL the delivery loop needs: in SCHED_FIFO no ordinary thread preempts it."""
    me = threading.get_native_id()
    try:
        allowed = set_fifo_priority([me], 1) is None
    finally:
        os.sched_setscheduler(me, os.SCHED_OTHER, os.sched_param(0))
    for priority in (BOOKS_PRIORITY, 0):
        books = Books(period_s=0.01, priority=priority)
        try:
            fifo = priority > 0 and allowed
            tid = books._thread.native_id
            deadline = time.monotonic() + 5.0  # the thread sets its own scheduling as it starts
            while fifo and os.sched_getscheduler(tid) != os.SCHED_FIFO and time.monotonic() < deadline:
                time.sleep(0.001)
            time.sleep(0.02)  # and one books period later it is still so
            assert os.sched_getscheduler(tid) == (os.SCHED_FIFO if fifo else os.SCHED_OTHER)
            assert os.sched_getparam(tid).sched_priority == (BOOKS_PRIORITY if fifo else 0)
        finally:
            books.close()
