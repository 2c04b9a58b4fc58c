"""A process's view of its peers from their liveliness tokens: a rogue's tokens can neither erase a real peer
nor grow the count without bound, and tokens of no role of a run are dropped, counted."""

import logging
import threading
from collections import Counter
from types import SimpleNamespace

from delaylab.runtime.process import MAX_TOKENS_PER_ROLE, PEER_EVENTS_KEPT, Member
from delaylab.runtime.validate import Drops


def member(role: str = "robot") -> SimpleNamespace:
    """What Member._on_peer and wait_for_peers use of a member, without a process around it."""
    m = SimpleNamespace(proc=SimpleNamespace(role=role, stop=threading.Event()), drops=Drops(logging.getLogger("t")),
                        _alive=Counter(), _alive_changed=threading.Condition(), log=logging.getLogger("t"),
                        status={"peer_events": []}, sc=SimpleNamespace(duration_s=60.0), run_time=lambda: 1.0)
    m.on_peer = lambda key, alive: Member._on_peer(m, key, alive)
    m.up = lambda *roles: Member.wait_for_peers(m, roles, 0.0)
    return m


def test_a_departing_rogue_token_does_not_erase_the_real_peer(caplog):
    m = member()
    m.on_peer("delaylab/arm0/alive/cloud", True)  # the real cloud
    m.on_peer("delaylab/arm0/alive/cloud", True)  # a rogue's token on the same key
    with caplog.at_level(logging.INFO):
        m.on_peer("delaylab/arm0/alive/cloud", False)  # the rogue leaves
    assert m.up("cloud") and "went away" not in caplog.text
    m.on_peer("delaylab/arm0/alive/cloud", False)  # the real one leaves
    assert not m.up("cloud") and [e["alive"] for e in m.status["peer_events"]] == [True, False]
    m.on_peer("delaylab/arm0/alive/cloud", False)  # a departure never announced: not below zero
    m.on_peer("delaylab/arm0/alive/cloud", True)
    assert m.up("cloud")


def test_only_the_runs_roles_count_at_most_a_few_tokens_each_and_events_stay_bounded():
    m = member()
    m.on_peer("delaylab/arm0/alive/evil", True)
    m.on_peer("delaylab/arm0/alive/robot", True)  # its own role: not a peer
    assert m.drops.counts["liveliness"] == 1 and not m.up("evil") and not m._alive["robot"]
    for _ in range(1000):
        m.on_peer("delaylab/arm0/alive/shim", True)
    assert m._alive["shim"] == MAX_TOKENS_PER_ROLE and m.drops.counts["liveliness"] == 1 + 1000 - MAX_TOKENS_PER_ROLE
    for _ in range(MAX_TOKENS_PER_ROLE):
        m.on_peer("delaylab/arm0/alive/shim", False)
    assert not m.up("shim")

def test_a_toggling_token_is_logged_a_bounded_number_of_times(caplog):
    m = member()
    with caplog.at_level(logging.INFO):
        for _ in range(10 * PEER_EVENTS_KEPT):  # a rogue toggling a token
            m.on_peer("delaylab/arm0/alive/cloud", True)
            m.on_peer("delaylab/arm0/alive/cloud", False)
    assert len(m.status["peer_events"]) == PEER_EVENTS_KEPT + 1
    assert len(caplog.records) == PEER_EVENTS_KEPT + 1 and "no longer logged" in caplog.records[-1].message
    m.on_peer("delaylab/arm0/alive/cloud", True)
    assert m.up("cloud")  # still counted
