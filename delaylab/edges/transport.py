"""Zenoh edge: the only module that imports zenoh.

Everything above this layer sees bytes and key strings, so the simulator,
controllers and delay shim stay testable without a network, and a zenoh API
change is fixed in one file.

Data path for one robot (the shim sits between raw and delayed keys)::

    robot --joint_state/raw--> shim --joint_state--> cloud
    robot <--torque---------- shim <--torque/raw---- cloud
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from delaylab.edges.sched import set_fifo_priority
from delaylab.edges.wire import validate_robot_id

log = logging.getLogger(__name__)

MODES = ("peer", "client", "router")
# Zenoh's link limit on a reassembled message [bytes]: a run's largest frame (64 joints) is under 700 bytes.
MAX_MESSAGE_BYTES = 4096
# Python's default 5 ms GIL switch interval lets a busy main thread hold zenoh's
# callback thread off for a whole interval; 0.5 ms keeps that well under a step.
SWITCH_INTERVAL_S = 0.0005
_ROLE = re.compile(r"[A-Za-z0-9_-]{1,64}")
# Names of zenoh's runtime worker threads (its rx, tx, net, acc and app pools): the data path.
_IO_THREAD = re.compile(r"(rx|tx|net|acc|app)-\d+")


@dataclass(frozen=True)
class KeyExpressions:
    """Every key one robot's traffic uses, built in one place so the sides agree."""

    robot_id: str
    joint_state_raw: str  # robot -> shim
    joint_state: str  # shim -> cloud
    torque_raw: str  # cloud -> shim
    torque: str  # shim -> robot
    epoch: str  # robot -> everyone: the run's time base
    alive_any: str  # pattern matching every liveliness token of this robot

    def alive(self, role: str) -> str:
        """Liveliness token key for one participant (``robot``, ``cloud``, ``shim``...)."""
        if _ROLE.fullmatch(role) is None:
            raise ValueError(f"role {role!r} must be 1..64 of [A-Za-z0-9_-]")
        return f"delaylab/{self.robot_id}/alive/{role}"


def key_expressions(robot_id: str) -> KeyExpressions:
    """Keys for ``robot_id``; the id is validated so it cannot inject '/', '*' or '$'."""
    validate_robot_id(robot_id)
    base = f"delaylab/{robot_id}"
    return KeyExpressions(
        robot_id=robot_id,
        joint_state_raw=f"{base}/joint_state/raw",
        joint_state=f"{base}/joint_state",
        torque_raw=f"{base}/torque/raw",
        torque=f"{base}/torque",
        epoch=f"{base}/epoch",
        alive_any=f"{base}/alive/*",
    )


def make_config(
    mode: str | None = None,
    listen: Iterable[str] | None = None,
    connect: Iterable[str] | None = None,
    multicast_scouting: bool | None = None,
    config_file: str | Path | None = None,
    low_latency: bool = False,
) -> zenoh.Config:
    """Build a session config with explicit endpoints.

    Without ``config_file``, unset arguments mean: peer mode, listen nowhere,
    connect nowhere, multicast scouting off, so a session never binds
    ``[::]`` or joins whatever else is on the LAN by accident.  With
    ``config_file`` (JSON5, e.g. holding ``transport.link.tls``), the file is
    the base and only the arguments actually given override it; where the
    file leaves the listen endpoints or multicast scouting at zenoh's defaults
    (listen on every interface, scouting on) they are off as without a file.
    Bad files or endpoints raise ``ValueError`` so callers need not know
    zenoh's error type.

    ``low_latency`` asks for zenoh's low-latency unicast transport, which
    writes each message straight to the link instead of through the batching
    pipeline and its tx thread; it needs QoS off, so priorities are ignored.
    Every session of a run should agree: a mixed pair connects, but in the
    fuzz test it lost most of a 5 k message/s flood that matched pairs carry.
    """
    try:
        config = _make_config(mode, listen, connect, multicast_scouting, config_file)
        # A run's frames are at most a few hundred bytes: zenoh refuses a fragmented message over this before
        # it is reassembled in memory (its default allows 1 GiB); one that fits a batch (64 KiB) reaches the
        # subscriber's length check (Link.subscribe's size).
        config.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))
        if low_latency:
            config.insert_json5("transport/unicast/lowlatency", "true")
            config.insert_json5("transport/unicast/qos/enabled", "false")
        return config
    except zenoh.ZError as exc:
        raise ValueError(f"invalid zenoh config: {exc}") from None


def _make_config(
    mode: str | None,
    listen: Iterable[str] | None,
    connect: Iterable[str] | None,
    multicast_scouting: bool | None,
    config_file: str | Path | None,
) -> zenoh.Config:
    if config_file is not None:
        config = zenoh.Config.from_file(str(config_file))
        default = zenoh.Config()
        for key, safe in (("listen/endpoints", "[]"), ("scouting/multicast/enabled", "false")):
            if config.get_json(key) == default.get_json(key):
                config.insert_json5(key, safe)
    else:
        config = zenoh.Config()
        mode = "peer" if mode is None else mode
        listen = () if listen is None else listen
        connect = () if connect is None else connect
        multicast_scouting = False if multicast_scouting is None else multicast_scouting
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {MODES}")
        config.insert_json5("mode", json.dumps(mode))
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if multicast_scouting is not None:
        config.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    return config


class Inbox:
    """Thread-safe mailbox a subscriber callback fills and a control loop drains.

    ``deque.append``/``popleft`` are atomic under the GIL, so the zenoh thread
    never takes a lock the control loop holds.  With ``maxlen`` the oldest
    payloads are discarded first, which is what a controller wants from stale
    measurements.
    """

    def __init__(self, maxlen: int | None = None) -> None:
        self._items: deque[bytes] = deque(maxlen=maxlen)
        self._ready = threading.Event()

    def put(self, payload: bytes) -> None:
        """Subscriber callback: store one payload."""
        self._items.append(payload)
        self._ready.set()

    __call__ = put

    def drain(self) -> list[bytes]:
        """Remove and return everything received so far, oldest first."""
        self._ready.clear()
        out = []
        pop = self._items.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out

    def wait(self, timeout: float | None = None) -> bool:
        """Block until something may be there (wake-ups can be spurious); False on timeout."""
        return self._ready.wait(timeout)

    def __len__(self) -> int:
        return len(self._items)


_open_links: set[Link] = set()
_exit_hook_lock = threading.Lock()
_exit_hook_installed = False


def _close_open_links() -> None:
    for link in list(_open_links):
        link.close()


# A forked child (a sweep's local worker) inherits the parent's sessions but not zenoh's threads: closing one at
# its exit would wait for them forever.  They are the parent's to close.
os.register_at_fork(after_in_child=_open_links.clear)


def _install_exit_hook() -> None:
    """Close forgotten sessions before the interpreter joins threads.

    zenoh-python runs Python callbacks on non-daemon threads, and the
    interpreter joins those *before* ``atexit`` handlers run, so a process
    that leaves a session open hangs forever at exit.  ``threading._register_atexit``
    runs ahead of that join (it is what ``concurrent.futures`` uses).
    """
    global _exit_hook_installed
    with _exit_hook_lock:
        if _exit_hook_installed:
            return
        register = getattr(threading, "_register_atexit", None)
        if register is not None:
            try:
                register(_close_open_links)
            except RuntimeError:
                return
        _exit_hook_installed = True


def io_thread_ids() -> list[int]:
    """Native ids of this process's zenoh runtime threads (Linux; empty elsewhere)."""
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return []
    found = []
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        if _IO_THREAD.fullmatch(name):
            found.append(int(tid))
    return found


class Link:
    """One zenoh session, closed on exit of the ``with`` block.

    Publishers are declared once per key and reused: a declared publisher
    skips the key lookup ``Session.put`` does on every call.  Data go out
    ``express`` (not batched) at real-time priority, because this link
    carries control traffic where a millisecond of batching is a delay the
    experiment did not ask for.

    By default a congested link drops (zenoh's queue holds 2 batches and waits
    1 ms before dropping), which suits fresh-beats-complete control data but
    can lose part of a back-to-back burst when the sending thread is starved.
    ``block_when_congested=True`` makes ``publish`` wait instead, for traffic
    where every message counts.  ``seal(key, payload)``, when given, makes
    what is sent of each payload (the runtime's authenticated frame).
    """

    def __init__(self, config: zenoh.Config | None = None, *, block_when_congested: bool = False,
                 seal: Callable[[str, bytes], bytes] | None = None) -> None:
        self._config = make_config() if config is None else config
        self._seal = seal
        self._congestion = (
            zenoh.CongestionControl.BLOCK if block_when_congested else zenoh.CongestionControl.DROP
        )
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._handles: list[Any] = []
        self._lock = threading.Lock()

    def open(self) -> Link:
        """Open the session; ``ConnectionError`` if it cannot bind or (client mode) reach a router."""
        if self._session is not None:
            return self
        if sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        _install_exit_hook()
        try:
            self._session = zenoh.open(self._config)
        except zenoh.ZError as exc:
            raise ConnectionError(f"cannot open zenoh session: {exc}") from None
        _open_links.add(self)
        return self

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        with self._lock:
            session, self._session = self._session, None
            handles, self._handles = self._handles, []
            self._publishers.clear()
        _open_links.discard(self)
        if session is None:
            return
        for handle in reversed(handles):
            try:
                handle.undeclare()
            except zenoh.ZError:
                pass
        session.close()

    def __enter__(self) -> Link:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._session is not None

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("link is not open")
        return self._session

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    def connected_peers(self) -> int:
        """Number of routers and peers this session currently has a transport to."""
        info = self.session.info
        return len(info.routers_zid()) + len(info.peers_zid())

    def raise_io_priority(self, priority: int) -> str | None:
        """Put zenoh's runtime threads of this process in SCHED_FIFO ``priority`` (Linux, best effort).

        Every hop wakes a tx thread in the sender and an rx thread in the
        receiver (which also runs the subscriber callbacks); under normal
        scheduling each wake-up waits behind whatever else the two cores run,
        which is most of a hop's tail.  Returns why it failed, or None.
        """
        if priority <= 0:
            return None
        return set_fifo_priority(io_thread_ids(), priority)

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key``, through ``seal(key, payload)`` when the link was given one."""
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._declare_publisher(key)
        publisher.put(payload if self._seal is None else self._seal(key, payload))

    def declare_publisher(self, key: str) -> None:
        """Declare the publisher for ``key`` now, not at its first :meth:`publish`.

        A declaration goes through zenoh's runtime and its peers: at a run's first message it once held a
        shim's deliveries back for 55 ms.
        """
        self._declare_publisher(key)

    def _declare_publisher(self, key: str) -> zenoh.Publisher:
        with self._lock:
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = self.session.declare_publisher(
                    key,
                    express=True,
                    priority=zenoh.Priority.REAL_TIME,
                    congestion_control=self._congestion,
                )
                self._publishers[key] = publisher
                self._handles.append(publisher)
            return publisher

    def subscribe(self, key: str, callback: Callable[[bytes], None], size: int | None = None,
                  wrong_size: Callable[[int], None] | None = None) -> Any:
        """Call ``callback(payload)`` on zenoh's rx thread for each sample; returns the subscriber.

        With ``size``, a sample of any other length is not copied out of zenoh: ``wrong_size(its length)`` is
        called instead (the work a sender without the key can cause stays that of a length check).

        The callback runs on the receiving thread itself (``indirect=False``),
        not handed on to a Python thread of zenoh's: that hand-off is one more
        thread wake-up per message.  So it must be quick and must not block
        (e.g. :meth:`Inbox.put`); an exception in it is logged and the
        subscription keeps going.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                payload = sample.payload
                if size is not None and len(payload) != size:
                    if wrong_size is not None:
                        wrong_size(len(payload))
                    return
                callback(payload.to_bytes())
            except Exception:
                log.exception("subscriber callback for %s failed", key)

        return self._keep(self.session.declare_subscriber(key, zenoh.handlers.Callback(on_sample, indirect=False)))

    def declare_liveliness(self, token_key: str) -> Any:
        """Announce this participant; the token vanishes when the session closes or dies."""
        return self._keep(self.session.liveliness().declare_token(token_key))

    def watch_liveliness(self, key_pattern: str, on_change: Callable[[str, bool], None]) -> Any:
        """Call ``on_change(key, alive)`` for tokens matching the pattern, including ones already up.

        On zenoh's rx thread, as :meth:`subscribe` (so quick, never blocking): on a Python thread of
        zenoh's own, under normal scheduling, a callback preempted while it holds the GIL would hold
        back every SCHED_FIFO thread of the process that needs it.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness callback for %s failed", key_pattern)

        return self._keep(
            self.session.liveliness().declare_subscriber(
                key_pattern, zenoh.handlers.Callback(on_sample, indirect=False), history=True)
        )

    def _keep(self, handle: Any) -> Any:
        with self._lock:
            self._handles.append(handle)
        return handle


def run_router(listen: list[str], connect: list[str], config_file: str | None, low_latency: bool = False,
               io_priority: int = 0) -> None:
    """Serve as a zenoh router until SIGTERM or SIGINT, then close the session.

    Every hop of a run that connects to the router passes through its I/O threads, so they go to SCHED_FIFO
    ``io_priority`` (best effort, 0 = never ask) as the nodes' own do: under normal scheduling a busy
    machine delays each forwarded message by up to a time slice (measured: tens of ms beside one CPU hog).
    """
    config = make_config(
        mode="router",
        listen=listen if listen or config_file is None else None,
        connect=connect if connect or config_file is None else None,
        config_file=config_file,
        low_latency=low_latency,
    )
    if not json.loads(config.get_json("listen/endpoints")):
        raise ValueError("the router listens nowhere: give --listen, or listen endpoints in its config file")
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    with Link(config) as link:
        refused = link.raise_io_priority(io_priority)
        if refused:
            print(f"delaylab router: I/O threads under normal scheduling ({refused})", flush=True)
        print(f"delaylab router {link.zid} ready", flush=True)
        while not stop.wait(1.0):
            pass
    print("delaylab router closed", flush=True)


def init_log() -> None:
    """zenoh's own log: errors only, unless RUST_LOG says otherwise."""
    zenoh.init_log_from_env_or("error")
