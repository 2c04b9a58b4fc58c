"""The runtime of one real-time process (robot, shim or cloud): its scenario, link, robots served and files.

Each process (``python -m robot_node``, ``python -m delaylab.shim``, ``python -m cloud_node``) runs the same
node code as the lockstep runner; :func:`run_process` adds what a process needs around it: the scenario, a
zenoh link, liveliness, the robot's epoch, validation of every incoming buffer (:mod:`.validate`), a Rerun
recording, and crash-safe data files (:mod:`.rows`).

Every frame a process publishes is tagged with the run's key and every frame it receives checked
(:mod:`.auth`, ``realtime.authenticate``); a process started by ``up`` also stops when ``up`` dies
(:mod:`.lifeline`).

Files a process writes into ``--out DIR`` (``STEM`` is the role, or ``role-N`` for the N-th restart of that
role in the same folder):

* ``STEM.json``  status: counters, drops, peers seen, traffic; rewritten at exit
* ``STEM.counts.json``  its traffic (messages published per key, taken per key and sender, drops), rewritten
  every :data:`CHECKPOINT_S` while it runs, for when it is killed; removed at a clean exit
* ``STEM.rows``  rows appended as they happen (readable after a SIGKILL)
* ``STEM.npz``   the rows as arrays, written at a clean exit (the .rows go)
* ``STEM.rrd``   its part of the run's Rerun recording
"""

from __future__ import annotations

import argparse
import fcntl
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from delaylab import scenario as scenario_mod
from delaylab.edges import telemetry, wire
from delaylab.edges.sched import set_fifo_priority
from delaylab.edges.transport import Link, key_expressions, make_config
from delaylab.results.divergence import diverged
from delaylab.results.exits import EXIT_BAD_INPUT, EXIT_FAILED
from delaylab.runtime import auth, lifeline
from delaylab.runtime.rows import RowLog, rows_to_npz
from delaylab.runtime.validate import Drops, accept
from delaylab.scenario import build
from delaylab.scenario.realtime import RealtimeSpec

ROLES = ("robot", "shim", "cloud")
# A shim or cloud keeps going this long past the run's duration, then stops by itself
# (what ends them under docker compose, where nobody sends SIGTERM).
END_GRACE_S = 1.0
# The shim keeps going this much longer than the cloud, so that it takes in the cloud's last commands (sent up to
# END_GRACE_S) rather than closing its channels as they arrive.
SHIM_OUTLIVES_S = 0.5
PEER_ROLES = ("robot", "shim", "cloud")  # the roles whose liveliness tokens a process counts
MAX_TOKENS_PER_ROLE = 4  # a role's tokens counted at once: its process, and a restarted one's, overlapping
PEER_EVENTS_KEPT = 200  # the comings and goings of peers logged and kept in status.json's peer_events
CHECKPOINT_S = 0.1  # how often a process rewrites its STEM.counts.json [s]

log = logging.getLogger("delaylab.runtime")


def process_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scenario field (repeatable)")
    p.add_argument("--out", default=None, help="folder for this process's files (default: runs/<scenario>-rt)")
    p.add_argument("--run-id", default=None, help="Rerun recording id shared by the run's processes")
    p.add_argument("--robot", dest="robots", action="append", default=[], metavar="ID",
                   help="with a fleet: the robot to step (robot process), or a robot to serve (shim, cloud; "
                   "repeatable, default all)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="a peer or router (repeatable)")
    p.add_argument("--mode", choices=["peer", "client"], default=None, help="zenoh mode (default: peer, or the config file's)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="zenoh JSON5 config (TLS, auth, ACL); --listen/--connect/--mode override it")
    p.add_argument("--key-file", default=None, metavar="FILE",
                   help="the run's key (realtime.authenticate): every process of a run needs the same one; "
                   "`delaylab up` makes one per run, `python -m delaylab.runtime.auth FILE` writes one")
    p.add_argument("--viewer", default=None, metavar="URL", help="stream to a Rerun viewer, e.g. rerun+http://host:9876/proxy")
    p.add_argument("--no-recording", action="store_true", help="write no .rrd")
    p.add_argument("--quiet", action="store_true", help="log warnings and errors only")
    return p


def next_incarnation(out: Path) -> int:
    """A sender id later than every earlier process's of this run folder, whatever the wall clock does.

    ``time.time_ns()``, unless the clock has stepped back since the last process of the run took one: then one
    more than that (kept in ``out/.incarnation``, under a lock, so that two processes starting at once differ).
    A receiver refuses a sender older than the newest it has seen (auth.Verifier), so a process restarted
    after the clock stepped back would otherwise be refused for the rest of the run.  Processes in separate
    folders (on separate machines) have only their clocks to go by.
    """
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".incarnation", "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        text = f.read().strip()
        last = int(text) if text.isdigit() else -1
        mine = max(time.time_ns(), last + 1)
        f.seek(0)
        f.truncate()
        f.write(f"{mine}\n")
        f.flush()
    return mine


def claim_stem(out: Path, role: str) -> str:
    """``role``, or ``role-N`` for the first N whose status file does not exist yet (atomic, so restarts never clash)."""
    out.mkdir(parents=True, exist_ok=True)
    n = 0
    while True:
        stem = role if n == 0 else f"{role}-{n}"
        try:
            with open(out / f"{stem}.json", "x") as f:
                f.write("{}\n")
            return stem
        except FileExistsError:
            n += 1


def scenario_robot_shape(sc) -> tuple[int, list[str]]:
    """DOF and joint names of the scenario's robot, from its MJCF: every process needs them to validate and record."""
    plant = build.make_plant(sc)
    return plant.dof, plant.joint_names


def write_status_file(path: Path, status: dict) -> None:
    """A status JSON, replaced atomically: a reader never sees half a file."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(status, indent=2, default=float) + "\n")
    tmp.replace(path)


def predictor_names(sc) -> list[str]:
    """The in-loop predictor's name, then the shadows'."""
    return [sc.predictor.name] + [s.name for s in sc.shadows]


def member_folder(out: Path, sc, member) -> Path:
    """Where a robot's files go: the run folder itself, or ``<out>/<robot id>`` when the scenario has a fleet."""
    return out / member.robot.id if sc.fleet else out


class Member:
    """One robot a process serves: its scenario, namespace, epoch, drops, status and files.

    A robot process has one; the shim and the cloud have one per robot of the
    fleet (all of them, or those named with ``--robot``), each writing into the
    robot's own folder the same files a single-robot run writes.
    """

    def __init__(self, proc: "Process", sc, out: Path):

        self.proc = proc
        self.sc = sc
        self.id = sc.robot.id
        self.keys = key_expressions(self.id)
        self.dof, self.joint_names = scenario_robot_shape(sc)
        self.out = out
        self.prefix = f"robots/{self.id}/" if proc.sc.fleet else ""  # recording entity-path prefix
        self.log = logging.getLogger(proc.role if not proc.sc.fleet else f"{proc.role}[{self.id}]")
        self.drops = Drops(self.log)
        self.epoch_unix_s: float | None = None
        # Whether the robot's clock had started when this process learned the epoch: it joins a running robot
        # (a restart, or a late start), so its scenario's guesses for t = 0 are out of date.
        self.joined_running = False
        self.status: dict = {"role": proc.role, "pid": os.getpid(), "robot_id": self.id, "run_id": proc.run_id,
                             "incarnation": proc.incarnation, "completed": False, "peer_events": []}
        self.stem: str | None = None
        self._verifiers: dict[str, auth.Verifier] = {}
        self.accepted: Counter = Counter()  # messages past every check, by kind
        # Each data key of this robot, to the name its traffic is counted under.
        self.key_names = {getattr(self.keys, f): f for f in ("joint_state_raw", "joint_state", "torque_raw",
                                                              "torque", "epoch")}
        self._rows: dict[str, RowLog] = {}
        # What else the role counts for :meth:`traffic` (the shim: the copies its channels lost to each fault).
        self.more_traffic: Callable[[], dict] | None = None
        self._alive: Counter = Counter()  # role -> its liveliness tokens now (_on_peer)
        self._alive_changed = threading.Condition()

    def run_time(self) -> float | None:
        return None if self.epoch_unix_s is None else time.time() - self.epoch_unix_s

    def open(self) -> None:
        self.stem = claim_stem(self.out, self.proc.role)
        self.write_status()

    def close(self) -> None:
        self.drops.warn()
        self.status["drops"] = self.drops.snapshot()
        self.status["traffic"] = self.traffic()
        self.status["closed_at_t"] = self.run_time()
        self.status["cpu_s"] = time.process_time()
        self._write_npz()
        self.write_status()
        if self.stem is not None:
            (self.out / f"{self.stem}.counts.json").unlink(missing_ok=True)

    def write_status(self) -> None:
        if self.stem is not None:
            write_status_file(self.out / f"{self.stem}.json", self.status)

    def traffic(self) -> dict:
        """What went through this robot's keys here: published per key, taken per key and sender, accepted by kind.

        Read downstream first (published, then accepted, then taken): a frame is taken before it is accepted,
        and a shim accepts a message before it delivers it, so a snapshot never shows more out than in.
        """
        signer = self.proc.signer
        published = {name: signer.published(key) for key, name in self.key_names.items() if signer.published(key)}
        accepted = dict(self.accepted)
        received = {self.key_names.get(key, key): {str(sender): n for sender, n in dict(v.received).items()}
                    for key, v in list(self._verifiers.items())}
        out = {"sender": self.proc.incarnation, "published": published, "received": received,
               "accepted": accepted, "drops": self.drops.snapshot()}
        if self.more_traffic is not None:
            out.update(self.more_traffic())
        return out

    def write_counts(self) -> None:
        """The crash-safe copy of :meth:`traffic`, ``STEM.counts.json``."""
        if self.stem is not None:
            write_status_file(self.out / f"{self.stem}.counts.json", self.traffic())

    def rows(self, name: str, columns: Sequence[tuple[str, int]]) -> RowLog:
        """A crash-safe row log, saved into this member's npz at exit (``name`` prefixes its keys, '' for none)."""
        suffix = f".{name}" if name else ""
        log_ = RowLog(self.out / f"{self.stem}{suffix}.rows", columns)
        self._rows[name] = log_
        return log_

    def _write_npz(self) -> None:
        if not self._rows:
            return
        for rows in self._rows.values():
            rows.close()
        rows_to_npz(self.out, self.stem, {f"status_{k}": np.array(json.dumps(v)) for k, v in self.status.items()
                                          if k in ("channels", "counters")})

    def live_logger(self, predictor_names: Sequence[str] = (), in_loop: str | None = None,
                    flush_interval: float = 0.2):
        """A decimated Rerun logger for this robot on the process's recording (a no-op one without recording).

        Each flush costs a few milliseconds, whatever it carries, in the calling
        thread: a loop that must not stall flushes rarely (the viewer lags by that).
        """

        return telemetry.live_logger(self.proc.rec, rate_hz=self.proc.rt.log_rate_hz, flush_interval=flush_interval,
                                     joint_names=self.joint_names, predictor_names=predictor_names,
                                     in_loop=in_loop, prefix=self.prefix)

    # -- liveliness and epoch

    def go_live(self) -> None:
        """Declare what this role publishes for the robot, watch the other participants, then announce this one."""
        link = self.proc.link
        k = self.keys
        for key in {"robot": (k.joint_state_raw, k.epoch), "shim": (k.joint_state, k.torque),
                    "cloud": (k.torque_raw,)}.get(self.proc.role, ()):
            link.declare_publisher(key)
        link.watch_liveliness(k.alive_any, self._on_peer)
        link.declare_liveliness(k.alive(self.proc.role))

    def _on_peer(self, key: str, alive: bool) -> None:
        """A liveliness token of a peer came or went.  A role is present while it has a token: tokens are
        counted per role, so one that leaves (a rogue's, or a restarted peer's old one) does not erase another's;
        only the run's roles count, at most MAX_TOKENS_PER_ROLE each, and the rest are drops (``liveliness``)."""
        role = key.rsplit("/", 1)[-1]
        if role == self.proc.role:
            return
        if role not in PEER_ROLES:
            self.drops.add("liveliness", f"{key}: a token of no role of a run")
            return
        with self._alive_changed:
            before = self._alive[role]
            if alive and before >= MAX_TOKENS_PER_ROLE:
                self.drops.add("liveliness", f"{key}: more than {MAX_TOKENS_PER_ROLE} tokens of one role")
                return
            if not alive and before == 0:
                return  # the departure of a token it never counted
            self._alive[role] = before + (1 if alive else -1)
            changed = (before > 0) != (self._alive[role] > 0)
            self._alive_changed.notify_all()
        if not changed:
            return
        events = self.status["peer_events"]
        if len(events) >= PEER_EVENTS_KEPT:  # a token toggling: bounded in the status and in the log
            if len(events) == PEER_EVENTS_KEPT:
                events.append({"peer": role, "alive": None, "t": self.run_time(), "unix": time.time(),
                               "note": "more comings and goings, no longer logged"})
                self.log.warning("more than %d comings and goings of peers (a token toggling?): no longer logged",
                                 PEER_EVENTS_KEPT)
            return
        t = self.run_time()
        when = "" if t is None else f" at t = {t:.3f} s"
        # Peers leave when the run is over, or when this process is being stopped: news, not a warning.
        over = self.proc.stop.is_set() or (t is not None and t >= self.sc.duration_s - 0.01)
        if alive:
            self.log.info("peer %s is up%s", role, when)
        elif over:
            self.log.info("peer %s left at the end of the run%s", role, when)
        else:
            self.log.warning("peer %s went away%s", role, when)
        events.append({"peer": role, "alive": alive, "t": t, "unix": time.time()})

    def wait_for_peers(self, roles: Iterable[str], timeout: float) -> bool:
        wanted = set(roles)
        deadline = time.monotonic() + timeout
        with self._alive_changed:
            while not all(self._alive[r] > 0 for r in wanted):
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.stop.is_set():
                    return False
                self._alive_changed.wait(min(left, 0.1))
        return True

    def subscribe_stamped(self, key: str, inbox) -> None:
        """Put ``(time.time() at arrival, message)`` in the inbox for each frame on ``key`` that passes
        :class:`auth.Verifier` (stamped before the check, on zenoh's thread); count and warn about the others."""
        keyring = self.proc.keyring
        verifier = self._verifiers[key] = auth.Verifier(None if keyring is None else self._key_to_check(key), key,
                                                        self.message_size(key))
        now, put, check, drops = time.time, inbox.put, verifier.open, self.drops

        def on_frame(frame: bytes) -> None:
            t = now()
            try:
                message, _ = check(frame)
            except auth.FrameError as exc:
                drops.add(exc.reason, f"{key}: {exc}")
                return
            put((t, message))

        def wrong_size(n: int) -> None:
            drops.add("size", f"{key}: {n} bytes, a frame on this key has {verifier.frame_size}")

        self.proc.link.subscribe(key, on_frame, verifier.frame_size, wrong_size)

    def _key_to_check(self, key: str) -> bytes:
        found = self.proc.keyring.key(key)
        if found is None:
            raise auth.KeyFileError(f"--key-file: holds no key to check {key} (a key file of another role?)")
        return found

    def message_size(self, key: str) -> int:
        """The length of every wire message on this robot's ``key``."""
        name = self.key_names[key]
        kind = (wire.KIND_EPOCH if name == "epoch" else
                wire.KIND_JOINT_STATE if name.startswith("joint_state") else wire.KIND_TORQUE_COMMAND)
        return wire.message_size(kind, self.id, self.dof)

    def epochs(self, inbox) -> list[float]:
        """The epochs in the robot's announcements received so far; anything else on the key is a counted drop,
        and so is an epoch further ahead than the robot announces one (``future``: it would stop this process),
        and an announcement sent longer ago than realtime.startup_timeout_s (``stale``)."""
        found = []
        rt = self.proc.rt
        for _, payload in inbox.drain():
            try:
                msg = wire.decode(payload, expected_robot_id=self.id)
            except wire.WireError as exc:
                self.drops.add(exc.reason, f"epoch key: {exc}")
                continue
            if not isinstance(msg, wire.Epoch):
                self.drops.add("kind", f"{type(msg).__name__} on the epoch key")
            elif msg.epoch_unix_s > time.time() + rt.start_lead_s + rt.future_tolerance_s:
                self.drops.add("future", f"epoch {msg.epoch_unix_s:.6f} is {msg.epoch_unix_s - time.time():.3f} s "
                               f"ahead; the robot announces one {rt.start_lead_s:g} s ahead")
            elif time.time() - (msg.epoch_unix_s + msg.t_send) > rt.startup_timeout_s:
                # An announcement sent longer ago than a start may take: an old one replayed, not the robot's.
                self.drops.add("stale", f"epoch announcement sent {time.time() - msg.epoch_unix_s - msg.t_send:.3f} s "
                               f"ago (more than realtime.startup_timeout_s, {rt.startup_timeout_s:g} s)")
            else:
                found.append(msg.epoch_unix_s)
        return found

    def joins_running(self, now: float) -> bool:
        """Whether a process starting at run time ``now`` joins a running robot, whose state its scenario's
        guesses for t = 0 no longer describe: it learned the epoch after t = 0 (a restart, a late start), or
        starts later than the watchdog timeout (the robot has gone safe without it)."""
        return self.joined_running or now > self.sc.robot.watchdog.timeout_s

    def set_epoch(self, epoch_unix_s: float) -> None:
        self.epoch_unix_s = float(epoch_unix_s)
        self.joined_running = self.run_time() > 0.0
        self.status["epoch_unix_s"] = self.epoch_unix_s
        self.status["cpu_s_at_epoch"] = time.process_time()
        self.write_status()
        self.log.info("epoch %.6f (run time now %.3f s)", self.epoch_unix_s, self.run_time())

    def check_epoch(self, inbox) -> None:
        """Warn (once per new value) if the robot announces a different epoch: times would no longer agree."""
        for epoch in self.epochs(inbox):
            if abs(epoch - self.epoch_unix_s) > 1e-3 and self.status.get("foreign_epoch") != epoch:
                self.log.warning("robot announced another epoch %.6f (ours %.6f): was it restarted? keeping ours",
                                 epoch, self.epoch_unix_s)
                self.status["foreign_epoch"] = epoch

    def accept(self, items, kind: type, now: float, max_age_s: float = math.inf) -> list[tuple[float, object, bytes]]:
        out = accept(items, kind, self.id, self.dof, now, self.epoch_unix_s,
                     self.proc.rt.future_tolerance_s, self.drops, max_age_s)
        if out:
            self.accepted[kind.__name__] += len(out)
        return out


class Process:
    """One real-time participant: scenario, link, recording, and the :class:`Member` robots it serves.

    Use :func:`run_process`, which opens it, runs a body and always closes it,
    so a process stopped by SIGTERM or SIGINT, or one that crashes, still
    leaves its rows, npz, status and recording behind.  A process serving
    several robots (a fleet's shim or cloud) also writes ``<out>/<role>.json``
    with what it served, and its recording goes to ``<out>/<role>.rrd``.
    """

    def __init__(self, role: str, args: argparse.Namespace):
        self.role = role
        self.args = args
        self.sc = scenario_mod.load(args.scenario, args.overrides)
        self.rt: RealtimeSpec = self.sc.realtime
        self.out = Path(args.out) if args.out else Path("runs") / f"{self.sc.name}-rt"
        # This process among the incarnations of its role: a restarted one is later (see auth.Verifier).
        self.incarnation = next_incarnation(self.out)
        self.log = logging.getLogger(role)
        self.stop = threading.Event()
        all_members = scenario_mod.fleet_members(self.sc)
        wanted = list(getattr(args, "robots", None) or [])
        ids = [m.robot.id for m in all_members]
        unknown = [r for r in wanted if r not in ids]
        if unknown:
            raise scenario_mod.ScenarioError(f"--robot {unknown[0]}: not a robot of this scenario; robots: "
                                             f"{', '.join(ids)}")
        chosen = [m for m in all_members if not wanted or m.robot.id in wanted]
        if role == "robot" and len(chosen) != 1:
            raise scenario_mod.ScenarioError(f"a robot process steps one robot: name it with --robot "
                                             f"(one of {', '.join(ids)})")
        self.keyring = self._keyring(args.key_file) if self.rt.authenticate else None
        # The run's id (the recording's): --run-id, else the key file's, else one of this process's own.  The
        # keys are derived with the key file's run id, whatever this one is.
        self.run_id = args.run_id or (self.keyring.run_id if self.keyring is not None else None) \
            or f"{self.sc.name}-{uuid.uuid4().hex[:12]}"
        self.members = [Member(self, m, member_folder(self.out, self.sc, m)) for m in chosen]
        self.multi = bool(self.sc.fleet) and role != "robot"  # serves a fleet: has process-level files too
        if self.multi:
            self.status: dict = {"role": role, "pid": os.getpid(), "run_id": self.run_id,
                                 "robots": [m.id for m in self.members], "completed": False}
        else:
            self.status = self.member.status  # one robot: its status is the process's
        self.stem: str | None = None  # of the process-level files (a fleet's shim and cloud only)
        self.link = None
        self.rec = None
        self._loggers: list = []
        self._checkpoints = threading.Thread(target=self._write_counts, name="counts", daemon=True)
        self.signer = auth.Signer(self.keyring, self.incarnation)

    def _keyring(self, key_file: str | None) -> auth.Keyring:
        if key_file is None:
            raise ValueError("realtime.authenticate is on: give the run's key with --key-file FILE (`delaylab up` "
                             "makes one per run; `python -m delaylab.runtime.auth FILE` writes one), or "
                             "--set realtime.authenticate=false to let anyone who reaches the ports in")
        return auth.read_key(Path(key_file))

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel this process's loop calls, before it goes live:
        that first call would stall a tick."""
        for m in self.members:
            build.warm_up(m.sc)
        diverged(np.zeros(1), 1.0)

    @property
    def member(self) -> Member:
        """The one robot of a process that serves one."""
        if len(self.members) != 1:
            raise RuntimeError(f"{self.role} serves {len(self.members)} robots, not one")
        return self.members[0]

    # -- lifecycle

    def open(self) -> None:

        config_file = self.args.zenoh_config
        if config_file is None and self.rt.zenoh_config is not None:
            config_file = self.sc.resolve(self.rt.zenoh_config)
        keep = None if config_file is not None else []  # endpoints not given: the file's, else none
        config = make_config(mode=self.args.mode, listen=self.args.listen or keep, connect=self.args.connect or keep,
                             config_file=config_file, low_latency=self.rt.zenoh_low_latency)
        transport = dict(mode=self.args.mode, listen=self.args.listen, connect=self.args.connect,
                         zenoh_config=None if config_file is None else str(config_file))
        self.status.update(transport)
        for m in self.members:
            m.status.update(transport)
        if self.multi:
            self.stem = claim_stem(self.out, self.role)
        for m in self.members:
            m.open()
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, self._on_signal)
        self.link = self._open_link(config)
        self.write_status()
        for m in self.members:
            m.write_status()
        self._checkpoints.start()
        self.log.info("%s for %s up (zenoh %s), files in %s", self.role, ", ".join(m.id for m in self.members),
                      self.link.zid, self.out)

    def _open_link(self, config):
        """Open the session, retrying for ``startup_timeout_s``: in client mode the router may not be up yet."""

        deadline = time.monotonic() + self.rt.startup_timeout_s
        while True:
            try:
                return Link(config, seal=self.signer.seal).open()
            except ConnectionError as exc:
                if time.monotonic() > deadline or self.stop.is_set():
                    raise
                self.log.warning("%s: retrying", exc)
                self.stop.wait(0.5)

    def _on_signal(self, signum, frame) -> None:
        if not self.stop.is_set():
            self.log.info("%s: stopping", signal.Signals(signum).name)
            for m in self.members:
                m.status["stopped_by"] = signal.Signals(signum).name
            self.status["stopped_by"] = signal.Signals(signum).name
        self.stop.set()

    def _write_counts(self) -> None:
        """Every member's STEM.counts.json, every CHECKPOINT_S until the process stops.

        At SCHED_FIFO 1 where the process may (as the shim's books thread): it takes the GIL, and a thread under
        normal scheduling preempted while it holds it would hold back the process's real-time threads.
        """
        if self.rt.io_priority > 0:
            set_fifo_priority([0], 1)
        while not self.stop.wait(CHECKPOINT_S):
            for m in self.members:
                try:
                    m.write_counts()
                except OSError as exc:  # a full disk must not end the run; the last good copy stays
                    self.log.warning("cannot write %s.counts.json: %s", m.stem, exc)

    def close(self) -> None:
        """Undo :meth:`open`: drops warned, rows to npz, status written, recording flushed, link closed."""
        self.stop.set()
        if self._checkpoints.is_alive():
            self._checkpoints.join()
        if self.link is not None:
            self.link.close()
        for m in self.members:
            m.close()
        if self.multi:
            self.status["completed"] = all(m.status.get("completed") for m in self.members)
            self.status["cpu_s"] = time.process_time()
            self.write_status()
        for logger in self._loggers:
            logger.close()
        if self.rec is not None:
            telemetry.close_recording(self.rec, timeout=3.0)

    def write_status(self) -> None:
        if self.stem is not None:
            write_status_file(self.out / f"{self.stem}.json", self.status)

    # -- recording

    def open_recording(self, blueprint: bool = False) -> None:
        """Open this process's part of the run's Rerun recording (nothing with ``--no-recording``, or if open).

        ``blueprint``: also send the run's layout (a fleet's gets one tab per robot).
        """

        if self.args.no_recording or self.rec is not None:
            return
        save = self.out / f"{self.stem}.rrd" if self.multi else self.member.out / f"{self.member.stem}.rrd"
        self.rec = telemetry.open_recording("delaylab", self.run_id, save=save, viewer=self.args.viewer)
        if blueprint:
            if self.sc.fleet:
                telemetry.send_fleet_blueprint(self.rec, [(m.prefix, m.dof, m.joint_names, predictor_names(m.sc))
                                                          for m in self.members])
            else:
                telemetry.send_blueprint(self.rec, self.member.dof, predictor_names(self.member.sc),
                                         joint_names=self.member.joint_names)

    def live_logger(self, predictor_names: Sequence[str] = (), in_loop: str | None = None,
                    flush_interval: float = 0.2, member: Member | None = None, blueprint: bool = False):
        """A live logger for ``member`` (default: the only one), opening the recording first if need be."""
        self.open_recording(blueprint)
        logger = (member or self.member).live_logger(predictor_names, in_loop, flush_interval)
        self._loggers.append(logger)
        return logger

    def subscribe_stamped(self, key: str, inbox) -> None:
        """:meth:`Member.subscribe_stamped` of the robot whose key this is."""
        for m in self.members:
            if key in m.key_names:
                return m.subscribe_stamped(key, inbox)
        raise ValueError(f"{key} is not a key of a robot this {self.role} serves")


def setup_logging(quiet: bool) -> None:
    logging.basicConfig(level=logging.WARNING if quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s.%(msecs)03d %(name)s %(levelname)s %(message)s", datefmt="%H:%M:%S")


def run_process(role: str, prog: str, description: str, body: Callable[[Process], int],
                argv: list[str] | None = None) -> int:
    """Parse the command line, open the process, run ``body``, always close: exit 0 ok, 1 failed, 2 bad input."""
    args = process_parser(prog, description).parse_args(argv)
    setup_logging(args.quiet)
    logger = logging.getLogger(role)
    if not lifeline.follow_parent():
        logger.error("the delaylab up that started this %s is gone: not starting", role)
        return EXIT_FAILED
    try:
        proc = Process(role, args)
    except (scenario_mod.ScenarioError, ValueError) as exc:
        logger.error("%s", exc)
        return EXIT_BAD_INPUT
    try:
        try:
            proc.open()
        except (ValueError, ConnectionError) as exc:
            logger.error("%s", exc)
            return EXIT_BAD_INPUT
        try:
            return body(proc)
        except Exception as exc:
            logger.exception("crashed")
            for m in proc.members:
                m.status["error"] = f"{type(exc).__name__}: {exc}"
            proc.status["error"] = f"{type(exc).__name__}: {exc}"
            return EXIT_FAILED
    finally:
        proc.close()

