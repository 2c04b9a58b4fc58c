"""Authenticated frames (delaylab/runtime/auth.py) against a slow, obvious reference of the same rules."""

from __future__ import annotations

import hashlib
import os
import stat
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delaylab.runtime.auth import (
    DOMAIN,
    KEY_BYTES,
    ROLE_KEYS,
    WINDOW,
    FrameError,
    KeyFileError,
    Keyring,
    Signer,
    Verifier,
    derive_key,
    new_key,
    read_key,
    role_keyring,
    write_key,
    write_keyring,
)

KEY_EXPR = "delaylab/arm0/torque"
REPO = Path(__file__).resolve().parents[1]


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
    master = new_key()
    key = derive_key(master, "run 1", KEY_EXPR)
    signer = Signer(Keyring("run 1", master), sender=1234)
    for counter in range(3):
        frame = signer.seal(KEY_EXPR, b"message %d" % counter)
        assert frame == reference_frame(key, KEY_EXPR, b"message %d" % counter, 1234, counter)
    assert signer.published(KEY_EXPR) == 3 and signer.published("delaylab/arm0/epoch") == 0
    verifier = Verifier(key, KEY_EXPR)
    assert verifier.open(reference_frame(key, KEY_EXPR, b"m", 1234, 7)) == (b"m", 1234)
    assert verifier.received == {1234: 1}


def test_any_change_to_a_frame_or_its_key_is_refused():
    ring = Keyring("run 1", new_key())
    key = ring.key(KEY_EXPR)
    frame = Signer(ring, sender=99).seal(KEY_EXPR, b"DL\x03 a torque command")
    rng = np.random.default_rng(5)
    for i in range(len(frame)):  # every byte, one bit flipped: message, sender, counter or tag
        bad = bytearray(frame)
        bad[i] ^= 1 << int(rng.integers(8))
        assert reason(Verifier(key, KEY_EXPR), bytes(bad)) == "auth", i
    assert reason(Verifier(key, KEY_EXPR), frame[:-1]) == "auth"
    assert reason(Verifier(key, KEY_EXPR), frame + b"\0") == "auth"
    assert reason(Verifier(key, KEY_EXPR), b"") == "auth"
    assert reason(Verifier(key, "delaylab/arm0/torque/raw"), frame) == "auth"  # moved to another key
    assert reason(Verifier(new_key(), KEY_EXPR), frame) == "auth"  # another master's key
    assert reason(Verifier(Keyring("run 2", ring.master).key(KEY_EXPR), KEY_EXPR), frame) == "auth"  # another run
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
    key = verifier.key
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
    ring = read_key(path)
    assert len(ring.master) == KEY_BYTES and ring.run_id and ring != read_key(write_key(tmp_path / "other.key"))
    write_key(path)  # replaced, still private
    assert read_key(path) != ring and stat.S_IMODE(path.stat().st_mode) == 0o600
    # A process's own file: its derived keys, no master.
    mine = ring.only([KEY_EXPR])
    assert read_key(write_keyring(tmp_path / "cloud.key", mine)) == mine and mine.master is None
    assert mine.key(KEY_EXPR) == ring.key(KEY_EXPR) and mine.key("delaylab/arm0/epoch") is None
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match="readable by others"):
        read_key(path)
    (tmp_path / "short.key").write_text('{"run_id": "r", "master": "abcd"}\n')
    os.chmod(tmp_path / "short.key", 0o600)
    with pytest.raises(KeyFileError, match="master: 2 bytes"):
        read_key(tmp_path / "short.key")
    (tmp_path / "hex.key").write_text(ring.master.hex() + "\n")
    os.chmod(tmp_path / "hex.key", 0o600)
    with pytest.raises(KeyFileError, match="not a key file"):
        read_key(tmp_path / "hex.key")
    with pytest.raises(KeyFileError, match="missing.key"):
        read_key(tmp_path / "missing.key")
    cli = subprocess.run([sys.executable, "-m", "delaylab.runtime.auth", str(tmp_path / "cli.key")], timeout=60)
    assert cli.returncode == 0 and len(read_key(tmp_path / "cli.key").master) == KEY_BYTES


def test_each_role_holds_only_the_keys_of_what_it_signs_and_checks():
    """A process given its role's keys cannot make a frame that another role's key expression accepts: the
    cloud cannot command the robot past the shim, the robot cannot feed the cloud, and a fleet's robot cannot
    speak for another robot."""
    from delaylab.edges.transport import key_expressions

    master = Keyring("run 1", new_key())
    fleet = [key_expressions(r) for r in ("arm0", "arm1")]
    rings = {"robot": role_keyring(master, "robot", fleet[:1]), "shim": role_keyring(master, "shim", fleet),
             "cloud": role_keyring(master, "cloud", fleet)}
    every = [getattr(k, name) for k in fleet for name in ("joint_state_raw", "joint_state", "torque_raw", "torque",
                                                          "epoch")]
    for role, ring in rings.items():
        may_sign = {getattr(k, n) for k in (fleet[:1] if role == "robot" else fleet) for n in ROLE_KEYS[role]["signs"]}
        checks = {getattr(k, n) for k in (fleet[:1] if role == "robot" else fleet) for n in ROLE_KEYS[role]["checks"]}
        assert set(ring.keys) == may_sign | checks and ring.master is None
        for target in every:
            if target in may_sign | checks:
                continue
            # Whatever key it holds, its frames on a key expression it has no key for are refused.
            genuine = Verifier(master.key(target), target)
            for held in ring.keys.values():
                forged = Signer(Keyring("run 1", None, {target: held}), 2**62).seal(target, b"m" * 40)
                assert reason(genuine, forged) == "auth", (role, target)
            with pytest.raises(KeyError):
                Signer(ring, 1).seal(target, b"m")
    # The cloud signs its robots' commands for the shim, never the robot's own command key.
    assert fleet[0].torque_raw in rings["cloud"].keys and fleet[0].torque not in rings["cloud"].keys
    assert fleet[1].torque not in rings["robot"].keys and fleet[1].joint_state_raw not in rings["robot"].keys


def test_the_keys_tool_gives_each_process_its_own_keys_in_a_folder_of_its_own(tmp_path):
    """`python -m delaylab.realtime keys` (compose's `key` service): each process's keys, as `up` gives them,
    in a folder only its owner enters, one per process (a fleet's robots each their own); no master anywhere."""
    from delaylab import scenario
    from delaylab.edges.transport import key_expressions

    fleet = scenario.load(REPO / "scenarios" / "fleet4.yaml")
    ids = [r.id for r in fleet.fleet]
    res = subprocess.run([sys.executable, "-m", "delaylab.realtime", "keys", str(REPO / "scenarios" / "fleet4.yaml"),
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert res.returncode == 0, res.stderr
    folders = {p.name for p in tmp_path.iterdir()}
    assert folders == {f"robot-{i}" for i in ids} | {"shim", "cloud"}
    rings = {name: read_key(tmp_path / name / "run.key") for name in folders}
    assert len({ring.run_id for ring in rings.values()}) == 1 and all(r.master is None for r in rings.values())
    for name in folders:
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o700
        assert "master" not in (tmp_path / name / "run.key").read_text()
    every = [key_expressions(i) for i in ids]
    for i, k in zip(ids, every):
        names = ROLE_KEYS["robot"]["signs"] + ROLE_KEYS["robot"]["checks"]
        assert set(rings[f"robot-{i}"].keys) == {getattr(k, n) for n in names}
    for role in ("shim", "cloud"):
        names = ROLE_KEYS[role]["signs"] + ROLE_KEYS[role]["checks"]
        assert set(rings[role].keys) == {getattr(k, n) for k in every for n in names}
    # The keys agree: what the cloud signs for arm1's shim lane, the shim checks with the same key.
    lane = every[1].torque_raw
    assert rings["cloud"].keys[lane] == rings["shim"].keys[lane]


def test_clear_hands_the_folder_to_a_user_and_refuses_an_unknown_one(tmp_path):
    import pwd

    me = pwd.getpwuid(os.getuid()).pw_name
    run = lambda *a: subprocess.run([sys.executable, "-m", "delaylab.realtime", "clear", *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=60)
    assert run("--out", str(tmp_path / "runs"), "--owner", me).returncode == 0
    assert (tmp_path / "runs").stat().st_uid == os.getuid()
    bad = run("--out", str(tmp_path / "runs"), "--owner", "no-such-user-here")
    assert bad.returncode == 2 and "--owner: no user 'no-such-user-here'" in bad.stderr
