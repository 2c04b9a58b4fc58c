"""Authenticated frames (delaylab/runtime/auth.py) against a slow, obvious reference of the same rules."""

from __future__ import annotations

import hashlib
import os
import stat
import struct
import subprocess
import sys

import numpy as np
import pytest

from delaylab.runtime.auth import (
    DOMAIN,
    KEY_BYTES,
    WINDOW,
    FrameError,
    KeyFileError,
    Signer,
    Verifier,
    new_key,
    read_key,
    write_key,
)

KEY_EXPR = "delaylab/arm0/torque"


def reference_frame(key: bytes, key_expr: str, message: bytes, sender: int, counter: int) -> bytes:
    """The frame as the module's docstring describes it, built by hand."""
    body = message + struct.pack("<QQ", sender, counter)
    return body + hashlib.blake2b(key_expr.encode() + b"\0" + body, key=key, digest_size=32, person=DOMAIN).digest()


def reason(verifier: Verifier, frame: bytes) -> str | None:
    try:
        verifier.open(frame)
    except FrameError as exc:
        return exc.reason
    return None


def test_frames_are_what_the_docstring_says_and_open_to_their_message():
    key = new_key()
    signer = Signer(key, sender=1234)
    for counter in range(3):
        frame = signer.seal(KEY_EXPR, b"message %d" % counter)
        assert frame == reference_frame(key, KEY_EXPR, b"message %d" % counter, 1234, counter)
    assert signer.published(KEY_EXPR) == 3 and signer.published("delaylab/arm0/epoch") == 0
    verifier = Verifier(key, KEY_EXPR)
    assert verifier.open(reference_frame(key, KEY_EXPR, b"m", 1234, 7)) == (b"m", 1234)
    assert verifier.received == {1234: 1}


def test_any_change_to_a_frame_or_its_key_is_refused():
    key = new_key()
    frame = Signer(key, sender=99).seal(KEY_EXPR, b"DL\x03 a torque command")
    rng = np.random.default_rng(5)
    for i in range(len(frame)):  # every byte, one bit flipped: message, sender, counter or tag
        bad = bytearray(frame)
        bad[i] ^= 1 << int(rng.integers(8))
        assert reason(Verifier(key, KEY_EXPR), bytes(bad)) == "auth", i
    assert reason(Verifier(key, KEY_EXPR), frame[:-1]) == "auth"
    assert reason(Verifier(key, KEY_EXPR), frame + b"\0") == "auth"
    assert reason(Verifier(key, KEY_EXPR), b"") == "auth"
    assert reason(Verifier(key, "delaylab/arm0/torque/raw"), frame) == "auth"  # moved to another key
    assert reason(Verifier(new_key(), KEY_EXPR), frame) == "auth"  # another run's key
    assert reason(Verifier(key, KEY_EXPR), frame) is None


def reference_window(frames):
    """Decisions of the replay rule, written out: per key the newest sender; from it, a counter is new once,
    and only within WINDOW of the highest counter taken so far."""
    newest, taken, out = -1, set(), []
    for sender, counter in frames:
        if sender < newest:
            out.append("replay")
            continue
        if sender > newest:
            newest, taken = sender, set()
        highest = max(taken, default=-1)
        if counter in taken or counter <= highest - WINDOW:
            out.append("replay")
        else:
            taken.add(counter)
            out.append(None)
    return out


def test_replay_window_decides_as_the_reference():
    key = new_key()
    rng = np.random.default_rng(11)
    for trial in range(30):
        frames, sender, top = [], 10, 0
        for _ in range(400):
            r = rng.random()
            if r < 0.02:
                sender += int(rng.integers(1, 3))  # a restart
                top = 0
            elif r < 0.03:
                frames.append((sender - 1, int(rng.integers(0, 50))))  # an older incarnation
                continue
            top += int(rng.integers(0, 3))
            frames.append((sender, max(0, top - int(rng.integers(0, 2 * WINDOW)) if rng.random() < 0.3 else top)))
        verifier = Verifier(key, KEY_EXPR)
        got = [reason(verifier, reference_frame(key, KEY_EXPR, b"x", s, c)) for s, c in frames]
        assert got == reference_window(frames), trial


def test_a_frame_of_another_length_is_refused_for_its_size_before_its_tag():
    key = new_key()
    good = reference_frame(key, KEY_EXPR, b"m" * 40, 3, 0)
    verifier = Verifier(key, KEY_EXPR, message_size=40)
    assert verifier.frame_size == len(good) == 40 + 16 + 32
    assert reason(verifier, good) is None
    for frame in (good[:-1], good + b"\0", b"x" * 1_000_000, reference_frame(key, KEY_EXPR, b"m" * 41, 3, 1)):
        assert reason(verifier, frame) == "size"
    assert reason(verifier, good[:-1] + bytes([good[-1] ^ 1])) == "auth"  # the right length: the tag decides


def test_a_counter_jump_past_the_window_resets_it_in_bounded_memory():
    """A key holder sending counter 2**62 must not make the window an int of 2**62 bits: a jump of WINDOW or
    more starts a fresh window, deciding as the reference does."""
    key = new_key()
    frames = [(5, 0), (5, 1), (5, 2**62), (5, 2**62 - 1), (5, 2**62 - WINDOW), (5, 1), (5, 2**62 + WINDOW),
              (5, 2**62 + 1), (5, 2**62)]
    verifier = Verifier(key, KEY_EXPR)
    got = [reason(verifier, reference_frame(key, KEY_EXPR, b"x", s, c)) for s, c in frames]
    assert got == reference_window(frames) == [None, None, None, None, "replay", "replay", None, None, "replay"]
    assert verifier._seen.bit_length() <= WINDOW


def test_incarnations_increase_when_the_wall_clock_steps_back(tmp_path, monkeypatch):
    from delaylab.runtime import process

    clock = iter([5_000, 4_000, 4_000, 9_000])  # a step back, and two processes in the same nanosecond
    monkeypatch.setattr(process.time, "time_ns", lambda: next(clock))
    got = [process.next_incarnation(tmp_path) for _ in range(4)]
    assert got == [5_000, 5_001, 5_002, 9_000]
    verifier = Verifier(new_key(), KEY_EXPR)
    key = verifier.run_key
    # Each later incarnation takes over the key; none is refused as older than the one before it.
    assert [reason(verifier, reference_frame(key, KEY_EXPR, b"x", s, 0)) for s in got] == [None] * 4


def test_without_a_key_frames_carry_no_tag_and_nothing_is_refused_as_a_replay():
    frame = Signer(None, sender=5).seal(KEY_EXPR, b"m")
    assert frame == b"m" + struct.pack("<QQ", 5, 0)
    verifier = Verifier(None, KEY_EXPR)
    assert verifier.open(frame) == (b"m", 5) and verifier.open(frame) == (b"m", 5)
    assert verifier.received == {5: 2}


def test_key_files(tmp_path):
    path = write_key(tmp_path / "run.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = read_key(path)
    assert len(key) == KEY_BYTES and key != read_key(write_key(tmp_path / "other.key"))
    write_key(path)  # replaced, still private
    assert read_key(path) != key and stat.S_IMODE(path.stat().st_mode) == 0o600
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match="readable by others"):
        read_key(path)
    (tmp_path / "short.key").write_text("abcd\n")
    os.chmod(tmp_path / "short.key", 0o600)
    with pytest.raises(KeyFileError, match="2 bytes"):
        read_key(tmp_path / "short.key")
    with pytest.raises(KeyFileError, match="missing.key"):
        read_key(tmp_path / "missing.key")
    cli = subprocess.run([sys.executable, "-m", "delaylab.runtime.auth", str(tmp_path / "cli.key")], timeout=60)
    assert cli.returncode == 0 and len(read_key(tmp_path / "cli.key")) == KEY_BYTES
