"""Real-time runs: what the robot, shim and cloud processes share, and ``delaylab up``.

Each process (``python -m robot_node``, ``python -m delaylab.shim``,
``python -m cloud_node``) runs the same node code as the lockstep runner; this
module adds what a process needs around it: the scenario, a zenoh link,
liveliness, the robot's epoch, validation of every incoming buffer (drops
counted by reason), a Rerun recording, and crash-safe data files.

Files a process writes into ``--out DIR`` (``STEM`` is the role, or
``role-N`` for the N-th restart of that role in the same folder):

* ``STEM.json``  status: counters, drops, peers seen; rewritten at exit
* ``STEM.rows``  rows appended as they happen (readable after a SIGKILL)
* ``STEM.npz``   the rows as arrays, written at a clean exit (the .rows go)
* ``STEM.rrd``   its part of the run's Rerun recording

``delaylab up`` starts the three (and optionally a router), waits for the
robot to finish, stops the others, and merges everything onto the robot's time
grid into the same ``metrics.json`` and ``timeseries.npz`` as a lockstep run.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from delaylab import build, wire
from delaylab import scenario as scenario_mod
from delaylab.realtime_schema import RealtimeSpec

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
ROLES = ("robot", "shim", "cloud")
# A shim or cloud keeps going this long past the run's duration, then stops by itself
# (what ends them under docker compose, where nobody sends SIGTERM).
END_GRACE_S = 1.0

log = logging.getLogger("delaylab.realtime")


# ---------------------------------------------------------------- crash-safe rows


class RowLog:
    """Fixed-width float64 rows appended to a file as they happen.

    A JSON header line names the columns; the rest is raw little-endian rows,
    flushed every ``flush_every`` rows, so a process killed mid-run leaves all
    but its last few rows readable by :func:`read_rows`.
    """

    def __init__(self, path: Path, columns: Sequence[tuple[str, int]], flush_every: int = 100):
        self.path = Path(path)
        self.columns = [(str(name), int(width)) for name, width in columns]
        self._slices = []
        start = 0
        for _, width in self.columns:
            stop = start + max(width, 1)
            self._slices.append(slice(start, stop))
            start = stop
        self._row = np.zeros(start, dtype="<f8")
        self._flush_every = int(flush_every)
        header = json.dumps({"columns": self.columns}).encode()
        self._f = open(self.path, "wb")
        self._f.write(header + b" " * ((-(len(header) + 1)) % 8) + b"\n")
        self._f.flush()
        self.n = 0

    def add(self, *values) -> None:
        """One row, values in column order (scalars or arrays of the column's width)."""
        row = self._row
        for s, v in zip(self._slices, values):
            row[s] = v
        self._f.write(row.tobytes())
        self.n += 1
        if self.n % self._flush_every == 0:
            self._f.flush()

    def close(self) -> None:
        self._f.close()


def read_rows(path: Path) -> dict[str, np.ndarray]:
    """Columns of a :class:`RowLog` file; scalar columns come back 1-D.  A torn last row is dropped."""
    with open(path, "rb") as f:
        columns = json.loads(f.readline())["columns"]
        data = f.read()
    width = sum(max(w, 1) for _, w in columns)
    n = len(data) // (8 * width)
    table = np.frombuffer(data[: n * 8 * width], dtype="<f8").reshape(n, width)
    out, start = {}, 0
    for name, w in columns:
        out[name] = table[:, start].copy() if w == 0 else table[:, start : start + w].copy()
        start += max(w, 1)
    return out


def rows_to_npz(out: Path, stem: str, extra: dict | None = None) -> Path | None:
    """Save ``STEM.rows`` and ``STEM.<name>.rows`` (keys prefixed ``<name>_``) as ``STEM.npz``, then remove the rows."""
    parts = sorted(out.glob(f"{stem}.*rows"))
    if not parts:
        return None
    arrays = dict(extra or {})
    for path in parts:
        name = path.name[len(stem) + 1 : -len("rows")].rstrip(".")
        for key, value in read_rows(path).items():
            arrays[f"{name}_{key}" if name else key] = value
    npz, tmp = out / f"{stem}.npz", out / f"{stem}.tmp.npz"
    np.savez(tmp, **arrays)
    tmp.replace(npz)
    for path in parts:
        path.unlink()
    return npz


# ---------------------------------------------------------------- edge validation


class Drops:
    """Incoming buffers refused at a process's edge, counted by reason, warned about at most once per interval."""

    def __init__(self, logger: logging.Logger, interval_s: float = 1.0):
        self.counts: Counter = Counter()
        self._pending: Counter = Counter()
        self._last: str = ""
        self._log = logger
        self._interval = interval_s
        self._next_warn = 0.0

    def add(self, reason: str, detail: str) -> None:
        self.counts[reason] += 1
        self._pending[reason] += 1
        self._last = detail
        now = time.monotonic()
        if now >= self._next_warn:
            self.warn()
            self._next_warn = now + self._interval

    def warn(self) -> None:
        if self._pending:
            parts = ", ".join(f"{r} {n}" for r, n in sorted(self._pending.items()))
            self._log.warning("dropped %d incoming message(s): %s (last: %s)",
                              sum(self._pending.values()), parts, self._last)
            self._pending.clear()


def accept(items: Iterable[tuple[float, bytes]], kind: type, robot_id: str, dof: int, now: float,
           epoch_unix_s: float, future_tolerance_s: float, drops: Drops,
           max_age_s: float = math.inf) -> list[tuple[float, object, bytes]]:
    """Decode stamped buffers; keep ``(arrival run time, message, buffer)`` of the right kind, age and shape.

    Anything else is dropped and counted by :class:`wire.WireError` reason,
    ``kind`` (valid, but not what this key carries), ``future`` (stamped more
    than the tolerance ahead of this process's clock: a message that far ahead
    would shadow every real one) or ``stale`` (older than ``max_age_s``).
    """
    out = []
    for stamp, payload in items:
        try:
            msg = wire.decode(payload, expected_robot_id=robot_id, expected_dof=dof)
        except wire.WireError as exc:
            drops.add(exc.reason, str(exc))
            continue
        if type(msg) is not kind:
            drops.add("kind", f"{type(msg).__name__} where {kind.__name__} was expected")
        elif msg.t_sample > now + future_tolerance_s:
            drops.add("future", f"t_sample {msg.t_sample:.6g} s at t = {now:.6g} s")
        elif msg.t_sample < now - max_age_s:
            drops.add("stale", f"t_sample {msg.t_sample:.6g} s at t = {now:.6g} s")
        else:
            out.append((stamp - epoch_unix_s, msg, payload))
    return out


# ---------------------------------------------------------------- one process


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
    p.add_argument("--viewer", default=None, metavar="URL", help="stream to a Rerun viewer, e.g. rerun+http://host:9876/proxy")
    p.add_argument("--no-recording", action="store_true", help="write no .rrd")
    p.add_argument("--quiet", action="store_true", help="log warnings and errors only")
    return p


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
        from delaylab.transport import key_expressions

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
        self.status: dict = {"role": proc.role, "pid": os.getpid(), "robot_id": self.id, "run_id": proc.run_id,
                             "completed": False, "peer_events": []}
        self.stem: str | None = None
        self._rows: dict[str, RowLog] = {}
        self._alive: set[str] = set()
        self._alive_changed = threading.Condition()

    def run_time(self) -> float | None:
        return None if self.epoch_unix_s is None else time.time() - self.epoch_unix_s

    def open(self) -> None:
        self.stem = claim_stem(self.out, self.proc.role)
        self.write_status()

    def close(self) -> None:
        self.drops.warn()
        self.status["drops"] = dict(self.drops.counts)
        self.status["closed_at_t"] = self.run_time()
        self.status["cpu_s"] = time.process_time()
        self._write_npz()
        self.write_status()

    def write_status(self) -> None:
        if self.stem is not None:
            write_status_file(self.out / f"{self.stem}.json", self.status)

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
        from delaylab import telemetry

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
        role = key.rsplit("/", 1)[-1]
        if role == self.proc.role:
            return
        t = self.run_time()
        when = "" if t is None else f" at t = {t:.3f} s"
        if alive:
            self.log.info("peer %s is up%s", role, when)
        else:
            self.log.warning("peer %s went away%s", role, when)
        self.status["peer_events"].append({"peer": role, "alive": alive, "t": t, "unix": time.time()})
        with self._alive_changed:
            (self._alive.add if alive else self._alive.discard)(role)
            self._alive_changed.notify_all()

    def wait_for_peers(self, roles: Iterable[str], timeout: float) -> bool:
        wanted = set(roles)
        deadline = time.monotonic() + timeout
        with self._alive_changed:
            while not wanted <= self._alive:
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.stop.is_set():
                    return False
                self._alive_changed.wait(min(left, 0.1))
        return True

    def subscribe_stamped(self, key: str, inbox) -> None:
        self.proc.subscribe_stamped(key, inbox)

    def epochs(self, inbox) -> list[float]:
        """The epochs in the robot's announcements received so far; anything else on the key is a counted drop."""
        found = []
        for _, payload in inbox.drain():
            try:
                msg = wire.decode(payload, expected_robot_id=self.id)
            except wire.WireError as exc:
                self.drops.add(exc.reason, f"epoch key: {exc}")
                continue
            if isinstance(msg, wire.Epoch):
                found.append(msg.epoch_unix_s)
            else:
                self.drops.add("kind", f"{type(msg).__name__} on the epoch key")
        return found

    def set_epoch(self, epoch_unix_s: float) -> None:
        self.epoch_unix_s = float(epoch_unix_s)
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
        return accept(items, kind, self.id, self.dof, now, self.epoch_unix_s,
                      self.proc.rt.future_tolerance_s, self.drops, max_age_s)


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
        self.run_id = args.run_id or f"{self.sc.name}-{uuid.uuid4().hex[:12]}"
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

    @property
    def member(self) -> Member:
        """The one robot of a process that serves one."""
        if len(self.members) != 1:
            raise RuntimeError(f"{self.role} serves {len(self.members)} robots, not one")
        return self.members[0]

    # -- lifecycle

    def open(self) -> None:
        from delaylab.transport import make_config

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
        self.log.info("%s for %s up (zenoh %s), files in %s", self.role, ", ".join(m.id for m in self.members),
                      self.link.zid, self.out)

    def _open_link(self, config):
        """Open the session, retrying for ``startup_timeout_s``: in client mode the router may not be up yet."""
        from delaylab.transport import Link

        deadline = time.monotonic() + self.rt.startup_timeout_s
        while True:
            try:
                return Link(config).open()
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

    def close(self) -> None:
        """Undo :meth:`open`: drops warned, rows to npz, status written, recording flushed, link closed."""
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
            from delaylab import telemetry

            telemetry.close_recording(self.rec, timeout=3.0)

    def write_status(self) -> None:
        if self.stem is not None:
            write_status_file(self.out / f"{self.stem}.json", self.status)

    # -- recording

    def open_recording(self, blueprint: bool = False) -> None:
        """Open this process's part of the run's Rerun recording (nothing with ``--no-recording``, or if open).

        ``blueprint``: also send the run's layout (a fleet's gets one tab per robot).
        """
        from delaylab import telemetry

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
        """Put ``(time.time() at arrival, payload)`` in the inbox, stamped on zenoh's thread."""
        now = time.time
        put = inbox.put
        self.link.subscribe(key, lambda payload: put((now(), payload)))


def setup_logging(quiet: bool) -> None:
    logging.basicConfig(level=logging.WARNING if quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s.%(msecs)03d %(name)s %(levelname)s %(message)s", datefmt="%H:%M:%S")


def run_process(role: str, prog: str, description: str, body: Callable[[Process], int],
                argv: list[str] | None = None) -> int:
    """Parse the command line, open the process, run ``body``, always close: exit 0 ok, 1 failed, 2 bad input."""
    args = process_parser(prog, description).parse_args(argv)
    setup_logging(args.quiet)
    logger = logging.getLogger(role)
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


# ---------------------------------------------------------------- merging a run


def _segments(out: Path, role: str) -> list[dict]:
    """Status and arrays of every incarnation of a role, oldest first (a killed one's rows are saved as npz first)."""
    found = []
    for status_path in out.glob(f"{role}*.json"):
        stem = status_path.stem
        if not re.fullmatch(rf"{role}(-\d+)?", stem):
            continue
        try:
            status = json.loads(status_path.read_text())
        except (OSError, json.JSONDecodeError):
            status = {}
        npz = rows_to_npz(out, stem) or out / f"{stem}.npz"
        data = {}
        if npz.exists():
            with np.load(npz) as z:
                data = {k: z[k] for k in z.files}
        index = 0 if stem == role else int(stem.rsplit("-", 1)[1])
        found.append((index, stem, status, data))
    return [{"stem": stem, "status": status, "data": data} for _, stem, status, data in sorted(found)]


def hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, max_age: float) -> np.ndarray:
    """Zero-order hold of ``values`` (rows at ``t_src``, sorted) at times ``t``; NaN before the first row or older than max_age."""
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = np.full((len(t),) + values.shape[1:], np.nan)
    ok = idx >= 0
    ok[ok] = t[ok] - t_src[idx[ok]] <= max_age
    out[ok] = values[idx[ok]]
    return out


def interpolate(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, max_gap: float) -> np.ndarray:
    """Linear interpolation between rows no more than ``max_gap`` apart; held for up to max_gap past the last; NaN elsewhere."""
    out = hold(t_src, values, t, max_gap)
    idx = np.searchsorted(t_src, t, side="right") - 1
    inner = (idx >= 0) & (idx < len(t_src) - 1)
    inner[inner] &= t_src[idx[inner] + 1] - t_src[idx[inner]] <= max_gap
    i = idx[inner]
    w = ((t[inner] - t_src[i]) / (t_src[i + 1] - t_src[i]))
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    out[inner] = values[i] + w * (values[i + 1] - values[i])
    return out


def _first_over(t: np.ndarray, x: np.ndarray, limit: float) -> float | None:
    """First time any |x| exceeds the limit (NaN rows are outages, not divergence)."""
    rows = (np.abs(x) > limit).any(axis=1)
    return float(t[np.argmax(rows)]) if rows.any() else None


def _pct(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}


def _sum_counters(dicts: Iterable[dict]) -> dict:
    """Counters of several incarnations of a process: integer counts add up; statistics (floats) of one are kept."""
    dicts = [d for d in dicts if d]
    if len(dicts) <= 1:
        return dicts[0] if dicts else {}
    total: dict = {}
    for d in dicts:
        for k, v in d.items():
            if isinstance(v, dict):
                total[k] = _sum_counters([total.get(k, {}), v])
            elif isinstance(v, int) and not isinstance(v, bool):
                total[k] = total.get(k, 0) + v
    return total


def collect(sc, out: Path, *, partial: bool = False, extra: dict | None = None) -> tuple[dict, dict]:
    """Merge the per-process files in ``out`` onto the robot's time grid; return (metrics, timeseries).

    Cloud series are interpolated (predictions) or held (the held measurement,
    the command) at the robot's step times, within a gap of 50 ms or five
    cloud periods: across a cloud outage they are NaN, which the metrics skip.
    ``q_desired`` is the reference at the robot's step times.
    """
    from delaylab.metrics import compute_metrics

    robots = [r for r in _segments(out, "robot") if len(r["data"].get("t", ())) > 0]
    if not robots:
        raise RuntimeError(f"no robot data in {out}: the robot never started its clock")
    robot = robots[0]
    r = robot["data"]
    t = r["t"]
    n = r["q"].shape[1]
    trajectory = build.make_trajectory(sc, n)
    ts = {"t": t, "q": r["q"], "qd": r["qd"], "tau": r["tau"], "tau_cmd_received": r["tau_cmd"],
          "watchdog_safe": r["safe"], "tick_lateness": r["lateness"],
          "q_desired": np.array([trajectory(float(x))[0] for x in t]).reshape(len(t), n)}

    clouds = [c for c in _segments(out, "cloud") if len(c["data"].get("t", ())) > 0]
    cloud_names = [sc.predictor.name] + [s.name for s in sc.shadows]
    max_gap = max(0.05, 5.0 / sc.cloud.rate_hz)
    series = {key: [] for key in ["t", "y", "y_t_sample", "tau_cmd"]
              + [f"{p}_{name}" for name in cloud_names for p in ("q_hat", "qd_hat")]}
    for c in clouds:
        for key in series:
            series[key].append(c["data"][key])
    if clouds:
        tc = np.concatenate(series.pop("t"))
        order = np.argsort(tc, kind="stable")
        tc = tc[order]
        for key, parts in series.items():
            values = np.concatenate(parts)[order]
            ts[key] = (interpolate if "_hat_" in key else hold)(tc, values, t, max_gap)
    else:
        for key in series:
            if key != "t":
                ts[key] = np.full((len(t), n) if key != "y_t_sample" else len(t), np.nan)
    ts["effective_delay"] = t - ts["y_t_sample"]

    shims = _segments(out, "shim")
    for channel_index, channel in enumerate(("measurement", "command")):
        parts = [s["data"] for s in shims if len(s["data"].get("channel", ())) > 0]
        # The delay as emulated: delivery minus the time it counted from (realtime.shim_delay_from; a run
        # recorded before the shim kept t_from counted from the arrival, t_in).
        sel = [(d["t_out"][d["channel"] == channel_index], d.get("t_from", d["t_in"])[d["channel"] == channel_index])
               for d in parts]
        t_out = np.concatenate([a for a, _ in sel]) if sel else np.zeros(0)
        t_from = np.concatenate([b for _, b in sel]) if sel else np.zeros(0)
        ts[f"shim_t_{channel}"] = t_out
        ts[f"shim_delay_{channel}"] = t_out - t_from

    limit = sc.metrics.divergence_limit
    diverged = [robot["status"].get("diverged_at"),
                _first_over(t, ts[f"q_hat_{sc.predictor.name}"], limit),
                _first_over(t, ts[f"qd_hat_{sc.predictor.name}"], limit)]
    diverged = [d for d in diverged if d is not None]
    diverged_at = min(diverged) if diverged else None
    retired = {}
    for s in sc.shadows:
        hits = [x for x in (_first_over(t, ts[f"q_hat_{s.name}"], limit),
                            _first_over(t, ts[f"qd_hat_{s.name}"], limit)) if x is not None]
        if hits:
            retired[s.name] = min(hits)
            ts[f"q_hat_{s.name}"][t >= retired[s.name]] = np.nan
            ts[f"qd_hat_{s.name}"][t >= retired[s.name]] = np.nan

    counters = {
        "channels": _sum_counters(s["status"].get("channels", {}) for s in shims) or
        {"measurement": {}, "command": {}},
        "receiver": _sum_counters(c["status"].get("counters", {}).get("receiver", {}) for c in clouds),
        "robot": robot["status"].get("counters", {}).get("robot", {}),
    }
    periods = np.diff(r["t_wake"])
    dt = sc.physics.dt
    realtime = {
        "processes": {role: [{"stem": seg["stem"], "completed": seg["status"].get("completed", False),
                              "stopped_by": seg["status"].get("stopped_by"), "error": seg["status"].get("error"),
                              "drops": seg["status"].get("drops", {})}
                             for seg in segs]
                      for role, segs in (("robot", robots), ("shim", shims), ("cloud", clouds))},
        "robot_sched_fifo_priority": robot["status"].get("sched_fifo_priority"),
        "cloud_sched_fifo_priority": clouds[-1]["status"].get("sched_fifo_priority") if clouds else None,
        "robot_tick_lateness_s": _pct(r["lateness"]),
        "robot_tick_period_jitter_s": _pct(np.abs(periods - dt)),
        "robot_overruns": robot["status"].get("counters", {}).get("overruns"),
        "cloud_overruns": sum(c["status"].get("counters", {}).get("overruns", 0) or 0 for c in clouds),
        "shim_delay": {ch: _pct(ts[f"shim_delay_{ch}"]) for ch in ("measurement", "command")},
        # Published by the sender but never seen by the shim: zenoh drops rather than queues when congested.
        # (A killed cloud wrote no counters; it published one command per tick row.)
        "lost_before_shim": {
            ch: sum(seg["status"].get("counters", {}).get("published", len(seg["data"]["t"])) for seg in senders)
            - counters["channels"].get(ch, {}).get("sent", 0)
            for ch, senders in (("measurement", robots[:1]), ("command", clouds))
        },
    }
    if extra:
        realtime.update(extra)
    wall = robot["status"].get("wall_time_s") or float(t[-1] + dt)
    metrics = compute_metrics(sc, ts, counters, in_loop=sc.predictor.name, shadows=[s.name for s in sc.shadows],
                              retired=retired, diverged_at=diverged_at, wall_time_s=wall, steps=len(t))
    ended = robot["status"].get("completed", False) or robot["status"].get("diverged_at") is not None
    metrics["partial"] = bool(partial or not ended)
    metrics["realtime"] = realtime
    return metrics, ts


# ---------------------------------------------------------------- delaylab up


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_OUTPUTS = re.compile(r"(robot|shim|cloud|router|idle_poll)(-\d+)?(\.[a-z]+)?\.(json|rows|npz|rrd|log|tmp\.npz|json\.tmp)"
                      r"|metrics\.json|timeseries\.npz|recording\.rrd")


def clear_outputs(out: Path, robot_ids: Iterable[str] = ()) -> None:
    """Remove a previous run's files from ``out`` and its robots' folders (only names a run writes), so merging never mixes two runs."""
    for folder in (out, *(out / rid for rid in robot_ids)):
        if folder.is_dir():
            for path in folder.iterdir():
                if path.is_file() and _OUTPUTS.fullmatch(path.name):
                    path.unlink()


class Child:
    """One subprocess in its own session (so a signal to its group reaches everything it started), output teed to a log."""

    def __init__(self, role: str, cmd: list[str], log_path: Path, quiet: bool, ready: str | None = None):
        self.role = role
        self.cmd = cmd
        self.ready = threading.Event()
        self._ready_text = ready
        self._log = open(log_path, "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, env=env)
        self._quiet = quiet
        self._tee = threading.Thread(target=self._copy, daemon=True)
        self._tee.start()

    def _copy(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            if self._ready_text is not None and self._ready_text.encode() in line:
                self.ready.set()
            if not self._quiet:
                sys.stderr.buffer.write(line)
                sys.stderr.flush()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def signal_group(self, signum: int) -> None:
        try:
            os.killpg(self.proc.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass

    def finish(self) -> None:
        self._tee.join(timeout=2.0)
        self._log.close()


def stop_children(children: Sequence[Child], grace_s: float) -> None:
    """SIGTERM every group, wait up to ``grace_s``, SIGKILL whatever is left, reap everything."""
    for child in children:
        if child.poll() is None:
            child.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for child in children:
        try:
            child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s (pid %d) ignored SIGTERM for %.1f s: SIGKILL", child.role, child.pid, grace_s)
    for child in children:
        child.signal_group(signal.SIGKILL)
        child.proc.wait()
        child.finish()


def endpoints(rt: RealtimeSpec, ports: dict[str, int], names: Sequence[str] = ROLES) -> dict[str, list[str]]:
    """Per participant, the command-line flags that wire it into the run's topology (a full mesh, or a router)."""
    host_listen, host_connect = ("127.0.0.1", "localhost") if rt.protocol == "tls" else ("127.0.0.1", "127.0.0.1")
    proto = rt.protocol
    if rt.transport == "router":
        router = f"{proto}/{host_connect}:{ports['router']}"
        return {name: ["--mode", "client", "--connect", router] for name in names}
    flags = {}
    for name in names:
        flags[name] = ["--listen", f"{proto}/{host_listen}:{ports[name]}"]
        for other in names:
            if other != name:
                flags[name] += ["--connect", f"{proto}/{host_connect}:{ports[other]}"]
    return flags


MODULES = {"robot": "robot_node", "shim": "delaylab.shim", "cloud": "cloud_node"}


def participants(sc) -> list[tuple[str, str | None]]:
    """``(role, robot id)`` of every process of a run: one robot process per robot, then the shim and the cloud.

    The id is None for a scenario without a fleet (the processes then need no ``--robot``).
    """
    if not sc.fleet:
        return [("robot", None), ("shim", None), ("cloud", None)]
    return [("robot", r.id) for r in sc.fleet] + [("shim", None), ("cloud", None)]


def run_up(sc, rt: RealtimeSpec, scenario_path: str, overrides: Sequence[str], out: Path, *,
           recording: bool = True, viewer: str | None = None, quiet: bool = False) -> tuple[int, dict | None]:
    """Start the run's processes, wait for the robots to finish, stop the rest, merge: (exit code, metrics)."""
    out.mkdir(parents=True, exist_ok=True)
    clear_outputs(out, [r.id for r in sc.fleet])
    run_id = f"{sc.name}-{uuid.uuid4().hex[:12]}"
    config = str(sc.resolve(rt.zenoh_config)) if rt.zenoh_config else None
    who = participants(sc)
    names = [role if rid is None else f"{role}:{rid}" for role, rid in who]
    ports = {name: free_port() for name in (*names, "router")}
    flags = endpoints(rt, ports, names)
    common = [str(scenario_path), *(f"--set={o}" for o in overrides), "--out", str(out), "--run-id", run_id]
    if config:
        common += ["--zenoh-config", config]
    if viewer:
        common += ["--viewer", viewer]
    if not recording:
        common.append("--no-recording")
    if quiet:
        common.append("--quiet")

    def start(name: str) -> Child:
        role, _, rid = name.partition(":")
        cmd = [sys.executable, "-m", MODULES[role], *common, *flags[name], *(["--robot", rid] if rid else [])]
        folder = out / rid if rid else out
        folder.mkdir(parents=True, exist_ok=True)
        return Child(name, cmd, folder / f"{role}.log", quiet)

    robots = [n for n in names if n.startswith("robot")]
    children: dict[str, Child] = {}
    restarts = Counter()
    failure = None
    stop = threading.Event()
    signalled: list[str] = []
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}

    def on_signal(signum, frame) -> None:
        # A flag, not an exception: raised inside Popen it could leave a started child unrecorded.
        signalled.append(signal.Signals(signum).name)
        stop.set()

    for s in previous:
        signal.signal(s, on_signal)
    wall0 = time.monotonic()
    pollers = []
    try:
        if rt.idle_poll:
            if hasattr(os, "sched_setaffinity"):
                for cpu in sorted(os.sched_getaffinity(0)):
                    name = f"idle_poll:{cpu}"
                    cmd = [sys.executable, "-m", "delaylab.idle_poll", "--cpu", str(cpu), "--parent", str(os.getpid())]
                    children[name] = Child(name, cmd, out / "idle_poll.log", quiet)
                    pollers.append(name)
            else:
                log.warning("realtime.idle_poll: needs Linux (sched_setaffinity, SCHED_IDLE); running without")
        if rt.transport == "router":
            router_cmd = [sys.executable, "-m", "delaylab.transport", "router", "--listen",
                          f"{rt.protocol}/127.0.0.1:{ports['router']}"] + (["--config", config] if config else []) \
                + ["--low-latency"] * rt.zenoh_low_latency
            children["router"] = Child("router", router_cmd, out / "router.log", quiet, ready="ready")
            ready_by = time.monotonic() + 15.0
            while not (children["router"].ready.wait(0.05) or stop.is_set()):
                if time.monotonic() > ready_by or children["router"].poll() is not None:
                    failure = "the zenoh router did not come up (see router.log)"
                    break
        if failure is None:
            for name in names:
                if not stop.is_set():
                    children[name] = start(name)
        longest = max(m.duration_s for m in scenario_mod.fleet_members(sc))
        deadline = time.monotonic() + 2 * rt.startup_timeout_s + longest + 10.0
        while (failure is None and not stop.is_set() and all(n in children for n in names)
               and any(children[r].poll() is None for r in robots)):
            if time.monotonic() > deadline:
                failure = "the robots did not finish in time" if sc.fleet else "the robot did not finish in time"
            for role in ("shim", "cloud"):
                code = children[role].poll()
                if code is None or failure:
                    continue
                if code == EXIT_BAD_INPUT:
                    failure = f"{role} refused its input (exit code 2, see {role}.log)"
                elif restarts[role] >= rt.max_restarts:
                    failure = f"{role} exited with code {code} and was restarted {restarts[role]} times already"
                else:
                    restarts[role] += 1
                    log.warning("%s exited with code %s mid-run: restarting it (%d/%d)", role, code,
                                restarts[role], rt.max_restarts)
                    children[role].finish()
                    children[role] = start(role)
            stop.wait(0.05)
    finally:
        for s in previous:
            signal.signal(s, signal.SIG_IGN)
        order = [children[r] for r in (*robots, "shim", "cloud", "router", *pollers) if r in children]
        stop_children(order, rt.stop_grace_s)
        for s, handler in previous.items():
            signal.signal(s, handler)
    interrupted = bool(signalled)
    if interrupted:
        log.warning("%s: stopped the run", signalled[0])
    if failure:
        log.error("%s", failure)
    codes = {r.partition(":")[2] or "robot": children[r].proc.returncode for r in robots if r in children}
    extra = {"transport": f"{rt.transport}/{rt.protocol}", "idle_pollers": len(pollers), "restarts": dict(restarts),
             "interrupted": interrupted,
             "failure": failure, "up_wall_time_s": time.monotonic() - wall0}
    extra.update({"robot_exit_codes": codes} if sc.fleet else {"robot_exit_code": codes.get("robot")})
    try:
        metrics = collect_run(sc, out, partial=interrupted or failure is not None, extra=extra)
    except RuntimeError as exc:
        log.error("%s", exc)
        return EXIT_FAILED, None
    if recording:
        merge_recordings(out, [r.id for r in sc.fleet])
    code = EXIT_OK if metrics["verdict"] == "ok" and not metrics["partial"] else EXIT_FAILED
    return code, metrics


def collect_run(sc, out: Path, *, partial: bool = False, extra: dict | None = None) -> dict:
    """:func:`collect` a run and write its ``metrics.json`` and ``timeseries.npz``; a fleet's per robot, plus its summary."""
    from delaylab import fleet
    from delaylab.cli import write_outputs

    if not sc.fleet:
        metrics, ts = collect(sc, out, partial=partial, extra=extra)
        write_outputs(out, metrics, ts)
        return metrics
    per_robot = {}
    for member in scenario_mod.fleet_members(sc):
        folder = member_folder(out, sc, member)
        try:
            metrics, ts = collect(member, folder, partial=partial)
        except RuntimeError as exc:
            log.error("robot %s: %s", member.robot.id, exc)
            metrics = fleet.missing_robot(member, str(exc))
        else:
            write_outputs(folder, metrics, ts)
        per_robot[member.robot.id] = metrics
    metrics = fleet.fleet_metrics(sc, per_robot)
    cloud_status = out / "cloud.json"
    metrics["realtime"] = dict(extra or {})
    if cloud_status.exists():
        metrics["realtime"]["cloud_cpu_s"] = json.loads(cloud_status.read_text()).get("cpu_s")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    return metrics


def merge_recordings(out: Path, robot_ids: Sequence[str] = ()) -> Path | None:
    """DIR/recording.rrd from every process's .rrd, the fleet's robots' folders included (warn and go on if the rerun binary cannot merge)."""
    from delaylab import telemetry

    found = [*out.glob("*.rrd"), *(p for rid in robot_ids for p in (out / rid).glob("*.rrd"))]
    parts = sorted(p for p in found if p.name != "recording.rrd")
    if not parts:
        return None
    try:
        return telemetry.merge_rrd(parts, out / "recording.rrd")
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        log.warning("could not merge %s: %s", ", ".join(p.name for p in parts), exc)
        return None


def main(args) -> int:
    """``delaylab up``: args.scenario, args.out, args.overrides, args.no_recording, args.viewer, args.quiet."""
    setup_logging(args.quiet)
    sc = scenario_mod.load(args.scenario, args.overrides)
    rt = sc.realtime
    build.make_cloud(sc, build.make_robot(sc, build.make_plant(sc)).dof)
    if rt.zenoh_config is not None:
        from delaylab.transport import make_config

        try:
            make_config(config_file=sc.resolve(rt.zenoh_config))
        except ValueError as exc:
            raise scenario_mod.ScenarioError(f"realtime.zenoh_config: {exc}") from None
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-rt"
    viewer = args.viewer
    if viewer == "spawn":
        from delaylab import telemetry

        rec = telemetry.open_recording("delaylab", f"{sc.name}-viewer", viewer="spawn")
        viewer = None if rec is None else f"rerun+http://127.0.0.1:{telemetry.DEFAULT_VIEWER_PORT}/proxy"
        telemetry.close_recording(rec)
    code, metrics = run_up(sc, rt, args.scenario, args.overrides, out, recording=not args.no_recording,
                           viewer=viewer, quiet=args.quiet)
    if metrics is not None and not args.quiet and sc.fleet:
        from delaylab import fleet

        print(fleet.summary(metrics))
        print(f"  real time: {'PARTIAL, ' if metrics['partial'] else ''}restarts "
              f"{metrics['realtime']['restarts'] or 'none'}")
        print(f"  wrote {out}/metrics.json and, per robot, {out}/<robot>/metrics.json, timeseries.npz"
              + ("" if args.no_recording else f"; {out}/recording.rrd"))
    elif metrics is not None and not args.quiet:
        from delaylab.cli import summary

        print(summary(metrics))
        rt_m = metrics["realtime"]
        lat = rt_m["robot_tick_lateness_s"]
        print(f"  real time: {'PARTIAL, ' if metrics['partial'] else ''}restarts {rt_m['restarts'] or 'none'}, "
              f"robot tick lateness p99 {_ms(lat['p99'])}, watchdog entries "
              f"{metrics['robot'].get('watchdog_entries')} ({_ms(metrics['robot'].get('watchdog_safe_s'))} safe)")
        print(f"  wrote {out}/metrics.json, timeseries.npz" + ("" if args.no_recording else ", recording.rrd"))
    return code


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.3g} ms"


def tool_main(argv: list[str] | None = None) -> int:
    """``python -m delaylab.realtime collect|clear``: for runs whose processes were started by hand (or by compose)."""
    p = argparse.ArgumentParser(prog="python -m delaylab.realtime")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="merge per-process files into metrics.json, timeseries.npz, recording.rrd")
    c.add_argument("scenario")
    c.add_argument("--out", required=True)
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    c.add_argument("--quiet", action="store_true")
    k = sub.add_parser("clear", help="remove a previous run's files from a folder before starting the processes")
    k.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if args.command == "clear":
        # A fleet's robot folders are the subfolders holding a robot's status: never another run's results.
        out = Path(args.out)
        robots = [d.name for d in out.iterdir() if d.is_dir() and (d / "robot.json").exists()] if out.is_dir() else []
        clear_outputs(out, robots)
        return EXIT_OK
    setup_logging(args.quiet)
    try:
        sc = scenario_mod.load(args.scenario, args.overrides)
    except scenario_mod.ScenarioError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out)
    try:
        metrics = collect_run(sc, out)
    except RuntimeError as exc:
        print(f"delaylab: {exc}", file=sys.stderr)
        return EXIT_FAILED
    merge_recordings(out, [r.id for r in sc.fleet])
    if not args.quiet:
        from delaylab import fleet
        from delaylab.cli import summary

        print(fleet.summary(metrics) if sc.fleet else summary(metrics))
    return EXIT_OK if metrics["verdict"] == "ok" and not metrics["partial"] else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(tool_main())
