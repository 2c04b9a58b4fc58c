"""A rogue zenoh session on the machine against a `delaylab up` run: what it can and cannot do.

The rogue connects to the processes' own loopback ports, as any local process can, without the run's key.
It tries each attack in turn: commands straight to the robot and through the shim, a command with the
largest seq, fake measurements to the cloud and to the shim, a fake epoch, and replays of frames it
overheard (on their own key and moved to another).  None of its messages may be applied; each must be
counted (the processes' drops, by reason) and the warnings must come at most once a second.  What the
rogue can do is listen: it receives the run's messages and reads them (they are not encrypted).
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges.transport import Link, key_expressions, make_config
from delaylab.edges.wire import Epoch, decode, encode
from delaylab.runtime.auth import Signer, new_key, write_key
from tests.test_realtime import robot_time, wait_for
from tests.test_restarts import status, up

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
KEYS = key_expressions("arm0")
ROGUE_TAU = np.array([7.5, -7.5])  # torques the cloud never commands
FAKE_Q = np.array([0.9, -0.9])  # positions the robot never reaches
ROLES = ("robot", "shim", "cloud")


def counts(out: Path, stem: str) -> dict:
    """A running process's drops by reason (its checkpoint), or a finished one's."""
    try:
        return json.loads((out / f"{stem}.counts.json").read_text())["drops"]
    except (OSError, ValueError, KeyError):
        return status(out, stem).get("drops", {})




def rogue_session(out: Path) -> Link:
    """A session of its own on every process's listening port (read from their status files)."""
    ends = [e for role in ROLES for e in status(out, role)["listen"]]
    assert ends and all(e.startswith("tcp/127.0.0.1:") for e in ends), ends  # loopback only
    link = Link(make_config(connect=ends, low_latency=True), block_when_congested=True).open()
    wait_for(lambda: link.connected_peers() >= 3, 10, "the rogue to connect to the three processes")
    return link


def forged(message: bytes, i: int) -> bytes:
    """Three ways to fake a frame without the key: the bare message, a made-up tag, another key's tag."""
    kind = i % 3
    if kind == 0:
        return message
    if kind == 1:
        return message + struct.pack("<QQ", 2**63 - 1, i) + os.urandom(32)
    return Signer(new_key(), 2**63 - 1).seal(KEYS.torque, message)


def flood(link: Link, key: str, payloads: list[bytes], rate_hz: float = 2000.0) -> None:
    for i, payload in enumerate(payloads):
        link.publish(key, payload)
        if i % 20 == 19:
            time.sleep(20 / rate_hz)


def dropped_warnings(out: Path, role: str) -> list[float]:
    """Times of day [s] of the role's 'dropped' warnings, from its log."""
    times = []
    for line in (out / f"{role}.log").read_text().splitlines():
        if "dropped" in line and "WARNING" in line:
            h, m, s = line.split()[0].split(":")
            times.append(3600 * int(h) + 60 * int(m) + float(s))
    return times


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_rogue_session_cannot_command_feed_or_set_the_epoch_and_is_counted(tmp_path):
    out = tmp_path / "rt"
    run = up(out, ["duration_s=25", "metrics.transient_s=2"])
    figures = []
    try:
        wait_for(lambda: robot_time(out) > 0.5, 60, "the robot's clock")
        # Eavesdropping: nothing stops it.  Briefly only: a session that reads slowly holds the publishers up
        # (zenoh's low-latency transport waits for a full socket), which is a denial of service of its own.
        # Until it has heard enough of each key (the session's discovery took 1.3 s once), 10 s at most.
        listener = rogue_session(out)
        heard: dict[str, list[bytes]] = {k: [] for k in (KEYS.torque, KEYS.torque_raw, KEYS.joint_state,
                                                         KEYS.joint_state_raw, KEYS.epoch)}
        for key, frames in heard.items():
            listener.subscribe(key, frames.append)
        wait_for(lambda: len(heard[KEYS.epoch]) >= 2 and all(len(v) > 150 for k, v in heard.items() if k != KEYS.epoch),
                 10, "the rogue to overhear every key")
        listener.close()
        rogue = rogue_session(out)
        epoch = status(out, "robot")["epoch_unix_s"]

        def now() -> float:
            return time.time() - epoch

        n = 600
        def command(seq: int) -> bytes:
            return encode(TorqueCommand("arm0", seq, now(), now(), ROGUE_TAU, 2**63 - 1))

        def measurement(seq: int) -> bytes:
            return encode(JointState("arm0", seq, now(), now(), FAKE_Q))

        def fake_epoch(seq: int) -> bytes:
            return encode(Epoch("arm0", seq, 0.0, 0.0, time.time() + 1000.0))

        # (attack, key, payloads, {process: the reason it must count each of them under})
        attacks = [
            ("commands straight to the robot", KEYS.torque,
             [forged(command(2**40 + i), i) for i in range(n)], {"robot": "auth"}),
            ("commands through the shim", KEYS.torque_raw,
             [forged(command(2**40 + i), i) for i in range(n)], {"shim": "auth"}),
            ("a command with seq 2^64-1, to the robot and the shim", KEYS.torque,
             [forged(encode(TorqueCommand("arm0", 2**64 - 1, now(), now(), ROGUE_TAU, 2**64 - 1)), i)
              for i in range(n // 6)], {"robot": "auth"}),
            ("", KEYS.torque_raw,
             [forged(encode(TorqueCommand("arm0", 2**64 - 1, now(), now(), ROGUE_TAU, 2**64 - 1)), i)
              for i in range(n // 6)], {"shim": "auth"}),
            ("fake measurements to the cloud", KEYS.joint_state,
             [forged(measurement(2**40 + i), i) for i in range(n)], {"cloud": "auth"}),
            ("fake measurements through the shim", KEYS.joint_state_raw,
             [forged(measurement(2**40 + i), i) for i in range(n)], {"shim": "auth"}),
            ("a fake epoch 1000 s ahead", KEYS.epoch,
             [forged(fake_epoch(i), i) for i in range(n)], {"shim": "auth", "cloud": "auth"}),
        ]
        # Replays of what it overheard: on the same key (not new), and a command the cloud sent to the shim
        # moved straight to the robot (its tag is for another key).
        replays = [
            ("replayed commands, to the robot", KEYS.torque, heard[KEYS.torque][:n], {"robot": "replay"}),
            ("the cloud's commands moved past the shim", KEYS.torque, heard[KEYS.torque_raw][:n],
             {"robot": "auth"}),
            ("replayed measurements, to the cloud", KEYS.joint_state, heard[KEYS.joint_state][:n],
             {"cloud": "replay"}),
            ("replayed measurements, to the shim", KEYS.joint_state_raw, heard[KEYS.joint_state_raw][:n],
             {"shim": "replay"}),
            ("replayed epochs", KEYS.epoch, heard[KEYS.epoch][:n], {"shim": "replay", "cloud": "replay"}),
        ]
        assert all(len(frames) >= 2 for _, _, frames, _ in replays), {k: len(v) for k, v in heard.items()}
        for name, key, payloads, expect in attacks + replays:
            before = {role: counts(out, role) for role in expect}
            flood(rogue, key, payloads)
            time.sleep(0.6)  # the processes' checkpoints (every 0.1 s)
            got = {role: counts(out, role).get(reason, 0) - before[role].get(reason, 0)
                   for role, reason in expect.items()}
            figures.append((name or figures[-1][0], key, len(payloads), got, expect))
        assert robot_time(out) > 0, "the run ended before the attacks did"
        rogue.close()
        _, err = run.communicate(timeout=90)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, err[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "ok" and m["partial"] is False and m["realtime"]["authenticated"] is True

    print("\nattack | key | sent | counted (process: reason n)")
    for name, key, sent, got, expect in figures:
        print(f"{name} | {key} | {sent} | {got}")
    for name, key, sent, got, expect in figures:
        for role, reason in expect.items():
            assert got[role] == sent, (name, role, reason, got, sent)
    # None applied: the robot never commanded the rogue's torque, the cloud never held its measurement, and
    # the shim and the cloud kept the robot's epoch.
    robot = np.load(out / "robot.npz")
    assert not np.isclose(robot["tau_cmd"], ROGUE_TAU).all(axis=1).any()
    cloud = np.load(out / "cloud.npz")
    assert not np.isclose(cloud["y"], FAKE_Q).all(axis=1).any()
    assert status(out, "shim")["epoch_unix_s"] == status(out, "cloud")["epoch_unix_s"] == epoch
    assert m["robot"]["watchdog_safe_s"] < 0.3 and m["receiver"]["rejected"] == 0
    refused = m["realtime"]["refused"]
    assert refused["auth"] == sum(sent for _, _, sent, _, e in figures for r in e.values() if r == "auth")
    assert refused["replay"] == sum(sent for _, _, sent, _, e in figures for r in e.values() if r == "replay")
    # Logged at most once a second by each process (and at least once).
    for role in ROLES:
        warned = dropped_warnings(out, role)
        assert warned and all(b - a >= 0.99 for a, b in zip(warned, warned[1:])), (role, warned)
    # What is not protected: the rogue hears the run, and reads it (messages are not encrypted).
    assert len(heard[KEYS.torque]) > 100 and len(heard[KEYS.joint_state_raw]) > 100
    overheard = decode(heard[KEYS.torque_raw][-1][:-48])
    assert isinstance(overheard, TorqueCommand) and np.isfinite(overheard.tau).all()


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_without_authentication_the_same_rogue_commands_the_robot(tmp_path):
    """The test above fails without the protection: realtime.authenticate=false lets the rogue in."""
    out = tmp_path / "rt"
    run = up(out, ["duration_s=4", "metrics.transient_s=1", "realtime.authenticate=false"])
    try:
        wait_for(lambda: robot_time(out) > 0.5, 60, "the robot's clock")
        rogue = rogue_session(out)
        epoch = status(out, "robot")["epoch_unix_s"]
        frames = []
        for i in range(300):
            t = time.time() - epoch
            frames.append(encode(TorqueCommand("arm0", i, t, t, ROGUE_TAU, 2**63 - 1)) + struct.pack("<QQ", 1, i))
            rogue.publish(KEYS.torque, frames[-1])
            time.sleep(0.001)
        rogue.close()
        run.communicate(timeout=90)
    finally:
        if run.poll() is None:
            run.kill()
    robot = np.load(out / "robot.npz")
    assert np.isclose(robot["tau_cmd"], ROGUE_TAU).all(axis=1).sum() > 100  # the rogue drove the robot


@pytest.mark.usefixtures("realtime_kernels")
@pytest.mark.parametrize("role, module", [("robot", "robot_node"), ("shim", "delaylab.shim"), ("cloud", "cloud_node")])
def test_processes_refuse_to_start_without_a_private_key(tmp_path, role, module):
    base = [sys.executable, "-m", module, str(PAPER), "--out", str(tmp_path / role), "--no-recording"]
    res = subprocess.run(base, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--key-file" in res.stderr, res.stderr[-2000:]
    key = write_key(tmp_path / f"{role}.key")
    os.chmod(key, 0o644)
    res = subprocess.run([*base, "--key-file", str(key)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "readable by others" in res.stderr, res.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_fake_epoch_does_not_stop_a_restarted_cloud(tmp_path):
    """The cloud killed while a rogue floods a fake epoch: the restarted one keeps the robot's and ticks."""
    out = tmp_path / "rt"
    run = up(out, ["duration_s=25", "metrics.transient_s=2", "metrics.max_safe_fraction=0.9"])
    try:
        wait_for(lambda: robot_time(out) > 2.0, 60, "the robot to reach t = 2 s")
        rogue = rogue_session(out)
        fake = encode(Epoch("arm0", 0, 0.0, 0.0, time.time() + 1000.0))
        os.kill(status(out, "cloud")["pid"], signal.SIGKILL)
        # Flooding until the restarted cloud has an epoch, and a second more (a loaded machine restarts slowly).
        deadline, i, adopted = time.monotonic() + 20.0, 0, None
        while time.monotonic() < (deadline if adopted is None else min(deadline, adopted + 1.0)):
            rogue.publish(KEYS.epoch, forged(fake, i))
            i += 1
            time.sleep(0.001)
            if adopted is None and i % 100 == 0 and "epoch_unix_s" in status(out, "cloud-1"):
                adopted = time.monotonic()
        rogue.close()
        _, err = run.communicate(timeout=90)
    finally:
        if run.poll() is None:
            run.kill()
    m = json.loads((out / "metrics.json").read_text())
    assert m["realtime"]["restarts"] == {"cloud": 1} and m["partial"] is False, err[-3000:]
    restarted = status(out, "cloud-1")
    assert restarted["epoch_unix_s"] == status(out, "robot")["epoch_unix_s"]
    assert restarted["ticks"] > 1000 and restarted["drops"]["auth"] > 0
    assert run.returncode == 0, err[-3000:]


@pytest.mark.usefixtures("realtime_kernels")
def test_sessions_listen_nowhere_and_never_scout_unless_told(tmp_path):
    """Not even with a config file that leaves zenoh's defaults (listen on every interface, multicast on)."""
    from delaylab.edges.transport import run_router

    path = tmp_path / "plain.json5"
    path.write_text('{ mode: "peer" }')
    for config in (make_config(), make_config(config_file=path)):
        assert json.loads(config.get_json("listen/endpoints")) == []
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    told = make_config(listen=["tcp/127.0.0.1:7447"], config_file=path)
    assert json.loads(told.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    with pytest.raises(ValueError, match="listens nowhere"):
        run_router([], [], str(path))
