"""The robot's epoch announcements as the shim and the cloud take them: one too far ahead, or sent longer ago
than a start may take (an old one replayed), is dropped and counted."""

import logging
import time
from types import SimpleNamespace

from delaylab.edges.wire import Epoch, encode
from delaylab.runtime.process import Member
from delaylab.runtime.validate import Drops
from delaylab.scenario.realtime import RealtimeSpec


class Inbox(list):
    def drain(self):
        items, self[:] = list(self), []
        return items


def test_epochs_too_far_ahead_or_sent_too_long_ago_are_dropped():
    rt = RealtimeSpec()
    m = SimpleNamespace(proc=SimpleNamespace(rt=rt), id="arm0", drops=Drops(logging.getLogger("t")))
    now = time.time()
    fresh = Epoch("arm0", 3, 2.0, 2.0, now - 2.0)  # the robot's, sent at its t = 2 s, which is now
    ahead = Epoch("arm0", 0, 0.0, 0.0, now + 1000.0)
    replayed = Epoch("arm0", 0, -rt.start_lead_s, -rt.start_lead_s, now - 2 * rt.startup_timeout_s)
    late_join = Epoch("arm0", 9, 50.0, 50.0, now - 50.0)  # a robot 50 s into its run: its epoch is old, not stale
    inbox = Inbox((0.0, encode(e)) for e in (fresh, ahead, replayed, late_join))
    assert Member.epochs(m, inbox) == [fresh.epoch_unix_s, late_join.epoch_unix_s]
    assert m.drops.counts == {"future": 1, "stale": 1}
