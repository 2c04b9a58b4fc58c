"""Scenario fields of a real-time run (``delaylab up`` and the robot, shim and cloud processes).

Kept apart from ``scenario.py`` so lockstep runs never depend on them; the
scenario carries them as ``realtime: RealtimeSpec``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from delaylab.scenario.fields import Strict as _Strict

NonNegFloat = Annotated[float, Field(ge=0.0)]
PosFloat = Annotated[float, Field(gt=0.0)]


class RealtimeSpec(_Strict):
    # peer: each process listens on its own loopback port and connects to the others (full mesh);
    # router: `up` also starts `python -m delaylab.transport router` and every process connects to it.
    transport: Literal["peer", "router"] = "peer"
    protocol: Literal["tcp", "tls"] = "tcp"  # endpoint scheme `up` gives the processes (tls needs zenoh_config)
    # Every message carries a MAC with the run's key (`up` makes one per run; by hand: --key-file) and
    # a per-sender counter, so nobody without the key can command the robot, feed the cloud or set the epoch
    # (delaylab/runtime/auth.py); false: anyone who reaches the zenoh ports can.  Not encryption: TLS is.
    authenticate: bool = True
    zenoh_config: str | None = None  # zenoh JSON5 file (TLS, auth, ACL), relative to the scenario's folder
    # zenoh's low-latency unicast transport (each message written straight to the link, QoS priorities off): on
    # loopback it cuts a hop's p50 from ~150 to ~110-140 us; false leaves zenoh's default (or the zenoh_config
    # file's).  Every session of a run must agree: a mixed pair connects, but drops most of a flood.
    zenoh_low_latency: bool = True
    start_lead_s: PosFloat = 0.5  # the robot announces its epoch this long before its t = 0 [s]
    epoch_period_s: PosFloat = 0.2  # the robot re-announces the epoch this often, for late joiners [s]
    startup_timeout_s: PosFloat = 30.0  # how long the robot waits for its peers, and they for the epoch [s]
    spin_s: NonNegFloat = 0.0002  # the robot's pacer sleeps until this long before a step, then spins [s]
    # SCHED_FIFO priority of the robot's stepping thread, best effort (needs root or CAP_SYS_NICE, else normal
    # scheduling); 0 = never ask.  Under load it cuts the tick jitter p99 from ~0.5-1 ms to ~40 us.
    robot_priority: Annotated[int, Field(ge=0, le=99)] = 50
    shim_priority: Annotated[int, Field(ge=0, le=99)] = 45  # the shim's delivery loop, SCHED_FIFO as robot_priority
    # SCHED_FIFO priority of the cloud's tick loop, as robot_priority.  Its receive callbacks run on FIFO I/O threads
    # and need the GIL the loop holds while it ticks: a loop under normal scheduling, preempted by other processes
    # while it holds the GIL, would hold them back for a whole time slice (milliseconds).  A cloud that cannot keep
    # up (never sleeps) then takes a CPU from ordinary processes, which the kernel's RT throttling leaves 5 %.
    cloud_priority: Annotated[int, Field(ge=0, le=99)] = 40
    # SCHED_FIFO priority of every process's zenoh I/O threads, best effort; 0 = never ask.  Each hop wakes a tx
    # thread in the sender and an rx thread in the receiver: at 45 they no longer queue behind the cloud's tick.
    io_priority: Annotated[int, Field(ge=0, le=99)] = 45
    # What the shim counts a message's delay from: "send", the sender's stamp t_send on the shared time base, so
    # the real link's latency is inside the emulated delay (delivery at t_send + delay, as in lockstep) whenever
    # it is shorter; "arrival", the instant it reached the shim, so the link's latency adds to the delay (for
    # peers whose clocks are not synchronised, where t_send is off by their skew).
    shim_delay_from: Literal["send", "arrival"] = "send"
    # `up` also runs a busy loop in SCHED_IDLE on every CPU for the run (delaylab/idle_poll.py), so no CPU halts
    # between messages: on a VM whose idle vCPUs the host deschedules, each wake-up costs ~0.1 ms and the tail
    # comes in episodes of milliseconds.  SCHED_IDLE takes only time no other thread wants, but the machine (and
    # its host) sees every CPU 100 % busy, so it is off unless asked for.  Linux only.
    idle_poll: bool = False
    future_tolerance_s: NonNegFloat = 0.05  # a message stamped further ahead than this is dropped (clock skew) [s]
    # the shim drops a message whose sample is older than this when it arrives (a replayed one, or one held up
    # by a stall: either way not the network the scenario emulates); honest arrivals are milliseconds old [s]
    shim_max_age_s: PosFloat = 1.0
    log_rate_hz: PosFloat = 50.0  # live recording rate of each quantity [Hz]
    stop_grace_s: PosFloat = 5.0  # `up`: SIGTERM, then SIGKILL after this long [s]
    max_restarts: Annotated[int, Field(ge=0)] = 3  # `up` restarts a shim or cloud that exits mid-run this often

    @model_validator(mode="after")
    def _possible(self):
        if self.protocol == "tls" and self.zenoh_config is None:
            raise ValueError("realtime.protocol tls needs realtime.zenoh_config: a zenoh config with the "
                             "certificates (transport.link.tls)")
        if self.epoch_period_s > self.startup_timeout_s:
            raise ValueError(f"realtime.epoch_period_s ({self.epoch_period_s:g} s) must not exceed "
                             f"realtime.startup_timeout_s ({self.startup_timeout_s:g} s): a late joiner would give "
                             "up before the next announcement")
        return self
