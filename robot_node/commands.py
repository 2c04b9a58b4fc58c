"""The robot's command handling: which torque command it applies, its watchdog, and the actuator clamp.

Commands are ordered by (source, seq): the incarnation of the cloud that computed them, then its sequence
number.  An older command is never applied after a newer one, whatever order they arrive in, and a restarted
cloud (a later incarnation, numbering from 0 again) is obeyed from its first command, whatever the watchdog
timeout.  A command for another robot, of the wrong size or with non-finite torque is dropped; one not newer
than the last applied, or older than the watchdog timeout, is stale.  The watchdog counts the age of the newest
accepted command from its own stamp (t_sample), not from its arrival: when that command is ``watchdog_timeout``
old the robot goes safe (zero torque, or -damping * qd) until fresh commands return, from any (source, seq):
freshness (t_sample within the timeout) is what guards against old commands then.  So a command that arrives
0.9 timeouts old holds the robot for the remaining 0.1, never for one more timeout.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from delaylab.core.kernels import kernel


class RobotState(NamedTuple):
    watchdog_timeout: float  # [s]
    safe_damping: float  # the safe mode's -damping * qd gain [N m s/rad]; 0 for zero torque
    tau_low: np.ndarray  # (n,) actuator limits [N m] (-inf where unlimited)
    tau_high: np.ndarray  # (n,)
    inside_low: float  # a torque within [inside_low, inside_high] is inside every joint's range
    inside_high: float
    cmd_seq: np.ndarray  # (1,) int64: seq of the newest accepted command; -1: none since start or safe mode
    cmd_source: np.ndarray  # (1,) int64: the source of that command; -1: none since start or safe mode
    last_command_t: np.ndarray  # (1,) the newest accepted command's stamp (never after its arrival), or the start [s]
    safe: np.ndarray  # (1,) int64: 1 in safe mode
    safe_entries: np.ndarray  # (1,) int64
    safe_steps: np.ndarray  # (1,) int64: physics steps spent in safe mode
    dropped: np.ndarray  # (1,) int64
    stale: np.ndarray  # (1,) int64


def new_robot_state(watchdog_timeout, safe_damping, tau_low, tau_high) -> RobotState:
    one = lambda: np.zeros(1, dtype=np.int64)  # noqa: E731
    low, high = np.asarray(tau_low, float), np.asarray(tau_high, float)
    return RobotState(float(watchdog_timeout), float(safe_damping), low, high, float(low.max()), float(high.min()),
                      np.full(1, -1, dtype=np.int64), np.full(1, -1, dtype=np.int64), np.zeros(1), one(), one(), one(),
                      one(), one())


@kernel(inline=True)
def clamp_into(tau, r, out):
    """out = tau limited to the actuators' range; a non-finite element (NaN or inf, as -damping * qd gives for a
    velocity that is no longer a number) becomes zero torque, limited in turn, so nothing non-finite reaches ctrl.
    A copy when every element is finite and inside every range (the common case, one pass)."""
    lo, hi, s = tau[0], tau[0], 0.0
    for v in tau:
        lo = min(lo, v)
        hi = max(hi, v)
        s += v  # finite exactly when every element is (short of overflow, which takes the loop below)
    if s - s == 0.0 and lo >= r.inside_low and hi <= r.inside_high:
        out[:] = tau
        return
    for i in range(tau.shape[0]):
        a = tau[i]
        a = a if a - a == 0.0 else 0.0
        a = a if a >= r.tau_low[i] else r.tau_low[i]
        out[i] = a if a <= r.tau_high[i] else r.tau_high[i]


@kernel(inline=True)
def torque_after_limit(tau, gravity, low, high, out):
    """The torque MuJoCo applies of ``tau`` under the robot's gravity compensation: it adds the gravity torque
    (``gravity``, qfrc_gravcomp) and limits the sum to each joint's range, so out = clip(tau + g, low, high) - g,
    and tau itself, bit for bit, where the sum is inside."""
    for i in range(tau.shape[0]):
        total = tau[i] + gravity[i]
        if total > high[i]:
            out[i] = high[i] - gravity[i]
        elif total < low[i]:
            out[i] = low[i] - gravity[i]
        else:
            out[i] = tau[i]


@kernel(inline=True)
def accept_command(r, source, seq, t_sample, tau, valid, now):
    """One delivered command: True when it is accepted as the newest (the caller applies the batch's newest)."""
    s = 0.0
    for v in tau:
        s += v  # finite exactly when every element is (short of overflow at 1e308)
    if not valid or not np.isfinite(s):
        r.dropped[0] += 1
        return False
    newer = source > r.cmd_source[0] or (source == r.cmd_source[0] and seq > r.cmd_seq[0])
    if not newer or now - t_sample > r.watchdog_timeout:
        r.stale[0] += 1
        return False
    r.cmd_source[0] = source
    r.cmd_seq[0] = seq
    # Its age counts from its stamp; a stamp ahead of the robot's clock (skew between hosts) counts from arrival.
    r.last_command_t[0] = min(t_sample, now)
    r.safe[0] = 0
    return True


@kernel(inline=True)
def watchdog(r, now, qd, tau_applied):
    """Safe mode when no fresh command came for the timeout: the safe torque clamped into ``tau_applied``."""
    if now - r.last_command_t[0] <= r.watchdog_timeout:
        return
    if r.safe[0] == 0:
        r.safe[0] = 1
        r.safe_entries[0] += 1
        r.cmd_seq[0] = -1
        r.cmd_source[0] = -1
    r.safe_steps[0] += 1
    safe = np.empty(qd.shape[0])
    for i in range(qd.shape[0]):
        safe[i] = -r.safe_damping * qd[i]
    clamp_into(safe, r, tau_applied)


@kernel
def accept_entry(state, source, seq, t_sample, tau, valid, now):
    return accept_command(RobotState(*state), source, seq, t_sample, tau, valid, now)


@kernel
def clamp_entry(state, tau, out):
    clamp_into(tau, RobotState(*state), out)


@kernel
def watchdog_entry(state, now, qd, tau_applied):
    watchdog(RobotState(*state), now, qd, tau_applied)


@kernel
def torque_after_limit_entry(tau, gravity, low, high, out):
    torque_after_limit(tau, gravity, low, high, out)
