"""Which delivered measurement the cloud holds.

Every message carries its own sample time, so the receiver reasons about the
age of data rather than about arrival order (dm_control's observation buffer
does the same).
"""

from __future__ import annotations

from math import isfinite


class MeasurementReceiver:
    """Holds one joint-state message for the predictors.

    * ``freshest``: the message with the newest sample time; older, duplicate
      and out-of-order arrivals are dropped as stale.
    * ``arrival``: the last message to arrive, whatever its sample time: the
      paper's y = q(t - tau(t)) read literally.  Only exact duplicates are dropped.

    A duplicate is a message whose seq was accepted or dropped among the last
    ``SEEN`` messages offered; the network may deliver a copy after newer
    messages, so comparing with the held seq alone would let ``arrival`` take it.
    Messages for another robot, of the wrong size or with non-finite values are
    dropped and counted as rejected.
    """

    SEEN = 4096  # how many recent seqs are remembered for duplicate detection

    def __init__(self, policy: str, robot_id: str, dof: int):
        if policy not in ("freshest", "arrival"):
            raise ValueError(f"receiver: expected 'freshest' or 'arrival', got {policy!r}")
        self.freshest = policy == "freshest"
        self.robot_id = robot_id
        self.dof = dof
        self._shape = (dof,)
        self.held = None
        self.accepted = 0
        self.stale = 0
        self.duplicate = 0
        self.rejected = 0
        self._seen: set = set()
        self._ring = [None] * self.SEEN
        self._n_seen = 0

    def offer(self, inbox) -> object | None:
        """Consider the messages delivered this tick; return the newly held one, or None if unchanged."""
        new = None
        held = self.held
        seen = self._seen
        for msg in inbox:
            robot_id, seq, t_sample, _, q = msg
            # The sum of the elements is finite exactly when all of them are (short of overflow at 1e308).
            if robot_id != self.robot_id or q.shape != self._shape or not isfinite(sum(q.tolist())):
                self.rejected += 1
                continue
            if seq in seen:
                self.duplicate += 1
                continue
            # Remember seq, forgetting the one offered SEEN messages ago.
            ring, i = self._ring, self._n_seen % self.SEEN
            old = ring[i]
            if old is not None:
                seen.discard(old)
            ring[i] = seq
            seen.add(seq)
            self._n_seen += 1
            if self.freshest and held is not None and t_sample <= held.t_sample:
                self.stale += 1
            else:
                if new is not None:
                    self.stale += 1
                new = held = msg
        if new is not None:
            self.accepted += 1
            self.held = new
        return new

    def counters(self) -> dict:
        return {"accepted": self.accepted, "stale": self.stale, "duplicate": self.duplicate, "rejected": self.rejected}
