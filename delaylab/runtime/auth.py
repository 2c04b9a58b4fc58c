"""Authenticated frames: every message of a real-time run carries a MAC with the run's key and a counter.

Why messages and not zenoh's own mechanisms: a tag on each message protects the same way whatever carries
it (a peer mesh on loopback, a router, compose's network, several machines) and needs no zenoh
configuration; and because this code checks it, every refused message is counted and logged (zenoh's
user/password or mutual TLS refuse a session without telling the process, and need certificates or a
password dictionary per run).  What it does not do is hide anything: a session that can reach the ports
still receives every message.  TLS (``realtime.protocol: tls``) is what encrypts.

A frame is a wire message (:mod:`delaylab.edges.wire`) followed by::

    sender   u64  the publishing process's incarnation (time.time_ns() at its start, or one more than the
                  run folder's last if the clock stepped back: runtime.process.next_incarnation)
    counter  u64  per key expression, 0, 1, 2, ... for each message that process published on it
    tag      32 bytes  BLAKE2b-256 keyed with the key expression's key, personalised DOMAIN, over
                       key expression + NUL + message + sender + counter
                       (only with ``realtime.authenticate``, the default)

Each key expression has a key of its own in each run, derived from the run's master key and run id
(:func:`derive_key`), and each process holds only the keys of what it signs and checks (:data:`ROLE_KEYS`):
`up` writes each process a key file with those alone.  A key file of an earlier run (another run id) opens
none of this run's frames.

Keyed BLAKE2b is the MAC BLAKE2 was designed to be (RFC 7693), from ``hashlib``; HMAC-SHA256 would do as
well, at ten times the cost here (5 us a frame against 0.6 us, and a frame is tagged or checked four times
on its way from the robot to the cloud).

The key expression is inside the tag, so a message cannot be moved to another key (a command the cloud sent
to the shim replayed straight to the robot, past the emulated delay): the shim tags what it forwards anew.
A receiver refuses a frame of any length but its key's (``size``: checked before the frame is copied out of
zenoh or hashed, so a sender without the key causes no more work than a length check), one whose tag is
wrong (``auth``), and then, per key, any frame that is not new
(``replay``): one from a sender older than the newest it has seen there (a previous incarnation), or a
counter it has seen, or one more than :data:`WINDOW` below the highest (IPsec's and DTLS's anti-replay
window: zenoh may run two callbacks of one key on two threads, so frames can swap places).  A counter
:data:`WINDOW` or more above the highest starts a fresh window (the memory stays WINDOW bits).  One process
publishes on each key, so a restarted one (a later sender) takes over its keys at once.

Run ``python -m delaylab.runtime.auth FILE`` to write a fresh master key and run id (0600) for processes
started by hand; each holds every key of the run then.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import os
import secrets
import stat
import struct
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

KEY_BYTES = 32
TAG_BYTES = 32
KDF_DOMAIN = b"delaylab key 1"  # BLAKE2b's personalisation of derive_key (at most 16 bytes)
WINDOW = 64  # how far below the highest counter seen a frame may still arrive (once)
DOMAIN = b"delaylab frame 1"  # BLAKE2b's personalisation (16 bytes): these tags are for nothing else
_FIELDS = struct.Struct("<QQ")
_MASK = (1 << WINDOW) - 1


class FrameError(ValueError):
    """A frame refused: ``reason`` is ``size`` (not the length of a frame on its key), ``auth`` (no valid tag)
    or ``replay`` (not new)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class KeyFileError(ValueError):
    """A run key that cannot be used; the message names the file and what is wrong."""


def new_key() -> bytes:
    return secrets.token_bytes(KEY_BYTES)


def new_run_id() -> str:
    return secrets.token_hex(8)


def derive_key(master: bytes, run_id: str, key_expr: str) -> bytes:
    """The key of one key expression in one run: BLAKE2b keyed with the run's master key over the run id and
    the key expression (BLAKE2's keyed mode as a KDF, personalised KDF_DOMAIN).  A process given the keys of
    some key expressions learns nothing of the others' (nor of another run's)."""
    data = run_id.encode("utf-8") + b"\0" + key_expr.encode("ascii")
    return hashlib.blake2b(data, key=master, digest_size=KEY_BYTES, person=KDF_DOMAIN).digest()


@dataclass(frozen=True)
class Keyring:
    """The keys one process holds for one run: the master (every key of the run, derived on demand), or only
    the derived keys of the key expressions it signs and checks (what `up` gives each process)."""

    run_id: str
    master: bytes | None = None
    keys: dict[str, bytes] = field(default_factory=dict)

    def key(self, key_expr: str) -> bytes | None:
        """The key of ``key_expr``, or None where this process holds none for it."""
        if key_expr in self.keys:
            return self.keys[key_expr]
        return None if self.master is None else derive_key(self.master, self.run_id, key_expr)

    def only(self, key_exprs) -> "Keyring":
        """The derived keys of ``key_exprs`` alone, without the master."""
        missing = [k for k in key_exprs if self.key(k) is None]
        if missing:
            raise KeyError(f"no key for {', '.join(missing)}")
        return Keyring(self.run_id, None, {k: self.key(k) for k in key_exprs})


def write_key(path: Path, key: bytes | None = None, run_id: str | None = None) -> Path:
    """Write a run's master key (default: a fresh one) and its run id (default: a fresh one) to ``path``, as
    JSON readable by its owner only; atomic."""
    key = new_key() if key is None else key
    return _write_private(path, {"run_id": new_run_id() if run_id is None else run_id, "master": key.hex()})


def write_keyring(path: Path, keyring: Keyring) -> Path:
    """Write the derived keys of ``keyring`` (not its master) to ``path``, readable by its owner only."""
    return _write_private(path, {"run_id": keyring.run_id, "keys": {k: v.hex() for k, v in keyring.keys.items()}})


def _write_private(path: Path, content: dict) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(content) + "\n")
    tmp.replace(path)
    return path


def read_key(path: Path) -> Keyring:
    """The keyring in a file :func:`write_key` or :func:`write_keyring` wrote; refuses one that others may read
    (as ssh does)."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text()
    except OSError as exc:
        raise KeyFileError(f"--key-file {path}: {exc.strerror}") from None
    if os.name == "posix" and mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"--key-file {path}: readable by others (mode {stat.filemode(mode)}); chmod 600 it")
    try:
        content = json.loads(text)
        run_id = content["run_id"]
        master = bytes.fromhex(content["master"]) if "master" in content else None
        keys = {k: bytes.fromhex(v) for k, v in content.get("keys", {}).items()}
    except (ValueError, KeyError, TypeError, AttributeError):
        raise KeyFileError(f"--key-file {path}: not a key file (`python -m delaylab.runtime.auth FILE` writes "
                           f"one)") from None
    for name, key in ([("master", master)] if master is not None else []) + list(keys.items()):
        if len(key) != KEY_BYTES:
            raise KeyFileError(f"--key-file {path}: {name}: {len(key)} bytes, a key has {KEY_BYTES}")
    if not isinstance(run_id, str) or not run_id:
        raise KeyFileError(f"--key-file {path}: no run id")
    return Keyring(run_id, master, keys)


def _mac(key: bytes, key_expr: str):
    """The MAC of the key expression's frames (``key``: its key), fed what precedes each message: copied per
    frame, so the key and the key expression are hashed once, not once per message."""
    return hashlib.blake2b(key_expr.encode("ascii") + b"\0", key=key, digest_size=TAG_BYTES, person=DOMAIN)


# What each role signs and what it checks, by the field names of transport.key_expressions: a process of the
# role holds the keys of these alone.  The robot cannot sign what the cloud reads, nor the cloud the robot's
# commands (only the shim's lane reaches the robot); a fleet's robot holds its own robot's keys only.
ROLE_KEYS = {
    "robot": {"signs": ("joint_state_raw", "epoch"), "checks": ("torque",)},
    "shim": {"signs": ("joint_state", "torque"), "checks": ("joint_state_raw", "torque_raw", "epoch")},
    "cloud": {"signs": ("torque_raw",), "checks": ("joint_state", "epoch")},
}


def role_keyring(keyring: Keyring, role: str, robot_keys) -> Keyring:
    """The keys a process of ``role`` serving robots with key expressions ``robot_keys`` (one
    transport.key_expressions each) holds, and no others."""
    names = ROLE_KEYS[role]["signs"] + ROLE_KEYS[role]["checks"]
    return keyring.only([getattr(k, name) for k in robot_keys for name in names])


class Signer:
    """Makes the frames one process publishes: its sender id, a counter per key, the tag with the key of each
    key expression from ``keyring`` (None: no tag)."""

    def __init__(self, keyring: Keyring | None, sender: int):
        self.keyring = keyring
        self.sender = int(sender)
        self._published: dict[str, int] = {}
        self._macs: dict = {}
        self._lock = threading.Lock()

    def seal(self, key_expr: str, message: bytes) -> bytes:
        mac = None
        if self.keyring is not None:
            mac = self._macs.get(key_expr)
            if mac is None:
                key = self.keyring.key(key_expr)
                if key is None:
                    raise KeyError(f"this process holds no key to sign {key_expr}")
                mac = self._macs[key_expr] = _mac(key, key_expr)
        with self._lock:
            counter = self._published.get(key_expr, 0)
            self._published[key_expr] = counter + 1
        body = message + _FIELDS.pack(self.sender, counter)
        if mac is None:
            return body
        mac = mac.copy()
        mac.update(body)
        return body + mac.digest()

    def published(self, key_expr: str) -> int:
        """Messages published on ``key_expr`` so far."""
        return self._published.get(key_expr, 0)


class Verifier:
    """Checks the frames arriving on one key: the tag, then that each is new; counts them by sender.

    Safe to call from several threads (zenoh's); ``received`` maps a sender to its frames taken.
    """

    def __init__(self, key: bytes | None, key_expr: str, message_size: int | None = None):
        self.key = key  # of this key expression (Keyring.key); None: frames carry no tag
        self._mac = None if key is None else _mac(key, key_expr)
        self._trailer = _FIELDS.size + (TAG_BYTES if key is not None else 0)
        # Every frame on a key has one length (wire.message_size): any other is refused before it is hashed.
        self.frame_size = None if message_size is None else message_size + self._trailer
        self._sender = -1
        self._highest = -1
        self._seen = 0  # bit i: counter highest - i taken
        self.received: dict[int, int] = {}
        self._lock = threading.Lock()

    def open(self, frame: bytes) -> tuple[bytes, int]:
        """(the wire message, its sender), or :class:`FrameError`."""
        if self.frame_size is not None and len(frame) != self.frame_size:
            raise FrameError("size", f"{len(frame)} bytes, a frame on this key has {self.frame_size}")
        n = len(frame) - self._trailer
        if n < 0:
            raise FrameError("auth", f"{len(frame)} bytes, shorter than a frame's trailer")
        if self._mac is not None:
            end = n + _FIELDS.size
            mac = self._mac.copy()
            mac.update(frame[:end])
            if not hmac.compare_digest(mac.digest(), frame[end:]):
                raise FrameError("auth", "the tag does not match the run's key")
        sender, counter = _FIELDS.unpack_from(frame, n)
        with self._lock:
            if self.key is not None:
                self._admit(sender, counter)
            self.received[sender] = self.received.get(sender, 0) + 1
        return frame[:n], sender

    def _admit(self, sender: int, counter: int) -> None:
        if sender < self._sender:
            raise FrameError("replay", f"sender {sender} is older than sender {self._sender}")
        if sender > self._sender:
            self._sender, self._highest, self._seen = sender, counter, 1
            return
        if counter > self._highest:
            jump = counter - self._highest
            # A jump past the window forgets it: shifting by the jump would make an int as long as the jump.
            self._seen = 1 if jump >= WINDOW else ((self._seen << jump) | 1) & _MASK
            self._highest = counter
            return
        back = self._highest - counter
        if back >= WINDOW or (self._seen >> back) & 1:
            raise FrameError("replay", f"counter {counter} of sender {sender} (highest {self._highest}) is not new")
        self._seen |= 1 << back


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m delaylab.runtime.auth",
                                description="Write a fresh run key (for processes started by hand: --key-file).")
    p.add_argument("file", help="where to write it (mode 0600, replaced if it exists)")
    args = p.parse_args(argv)
    write_key(Path(args.file))
    return 0


if __name__ == "__main__":
    sys.exit(main())
