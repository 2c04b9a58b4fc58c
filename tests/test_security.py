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
from delaylab.runtime.auth import Keyring, Signer, new_key, write_key
from tests.test_realtime import robot_time, wait_for
from tests.test_restarts import status, up

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
KEYS = key_expressions("arm0")
ROGUE_TAU = np.array([7.5, -7.5])  # torques the cloud never commands
FAKE_Q = np.array([0.9, -0.9])  # positions the robot never reaches
ROLES = ("robot", "shim", "cloud")
COUNTED_AS = {"auth": ("auth", "size"), "replay": ("replay",)}  # an expected reason: the drops that count for it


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
    return Signer(Keyring("another run", new_key()), 2**63 - 1).seal(KEYS.torque, message)


def flood(link: Link, key: str, payloads: list[bytes], rate_hz: float = 2000.0) -> None:
    for i, payload in enumerate(payloads):
        link.publish(key, payload)
        if i % 20 == 19:
            time.sleep(20 / rate_hz)


def assert_none_applied(out: Path) -> None:
    """The robot never commanded the rogue's torque, and the cloud never held its measurement."""
    robot = np.load(out / "robot.npz")
    assert not np.isclose(robot["tau_cmd"], ROGUE_TAU).all(axis=1).any()
    cloud = np.load(out / "cloud.npz")
    assert not np.isclose(cloud["y"], FAKE_Q).all(axis=1).any()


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
            # A forged frame of the wrong length is refused for it (size) before its tag is checked (auth).
            got = {role: sum(counts(out, role).get(r, 0) - before[role].get(r, 0) for r in COUNTED_AS[reason])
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
    # None applied, and the shim and the cloud kept the robot's epoch.
    assert_none_applied(out)
    assert status(out, "shim")["epoch_unix_s"] == status(out, "cloud")["epoch_unix_s"] == epoch
    assert m["robot"]["watchdog_safe_s"] < 0.3 and m["receiver"]["rejected"] == 0
    refused = m["realtime"]["refused"]
    assert refused["auth"] + refused["size"] == sum(sent for _, _, sent, _, e in figures for r in e.values()
                                                    if r == "auth")
    assert refused["size"] > 0  # the bare messages of forged()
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


def lateness_p99(out: Path, lo: float, hi: float) -> float:
    """The robot's tick lateness p99 [s] over its steps in [lo, hi) of run time (its rows)."""
    robot = np.load(out / "robot.npz")
    t = robot["t"]
    return float(np.percentile(robot["lateness"][(t >= lo) & (t < hi)], 99))


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_flood_without_the_key_costs_the_robot_no_lateness_and_applies_nothing(tmp_path):
    """A rogue floods the robot's and the cloud's keys: for 10 s with frames of the right length and a made-up
    tag, at up to 20 kHz (each costs a hash), then for 3 s with 1 MB frames as fast as it can (zenoh drops them
    before reassembly).  Over the first, the robot's tick lateness p99 stays within 2x that of an unflooded
    run of the same length, measured here first; no rogue frame is applied in either.  The second is
    reported, not bounded: its cost is the kernel's and zenoh's receiving hundreds of MB/s, before any of
    delaylab's code (measured 4.6 ms -> 22 ms p99 on a 2-core VM); only keeping the rogue off the port (mutual
    TLS, a firewall) prevents that.

    The rogue runs under normal scheduling, as a process without privileges would: beside the run's SCHED_FIFO
    threads on this 2-core VM it reaches about 1 kHz of the 20 kHz it asks for (a rogue in SCHED_FIFO would
    share the kernel's real-time budget with the run, and its throttling delays the robot by tens of ms
    whatever the frames are)."""
    sets = ["duration_s=16", "metrics.transient_s=2"]
    quiet = tmp_path / "quiet"
    run = up(quiet, sets)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 0, err[-3000:]

    out = tmp_path / "flooded"
    run = up(out, sets)
    sent = {"small": 0, "big": 0}
    windows = {}
    try:
        wait_for(lambda: robot_time(out) > 1.5, 60, "the robot's clock")
        rogue = rogue_session(out)
        epoch = status(out, "robot")["epoch_unix_s"]
        t = time.time() - epoch
        small = {KEYS.torque: forged(encode(TorqueCommand("arm0", 2**40, t, t, ROGUE_TAU, 2**63 - 1)), 1),
                 KEYS.joint_state: forged(encode(JointState("arm0", 2**40, t, t, FAKE_Q)), 1)}
        big = os.urandom(1_000_000)

        def flood_for(seconds: float, name: str, frames_per_ms: int, payloads: dict) -> None:
            start = time.time() - epoch  # the run's time
            until = time.monotonic() + seconds
            while time.monotonic() < until:
                for _ in range(frames_per_ms):
                    for key, frame in payloads.items():
                        rogue.publish(key, frame)
                        sent[name] += 1
                if frames_per_ms:
                    time.sleep(0.001)
            windows[name] = (start, time.time() - epoch)

        flood_for(10.0, "small", 10, small)  # 2 keys x 10 a millisecond: 20 kHz at most
        flood_for(3.0, "big", 1, {k: big for k in small})
        rogue.close()
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    m = json.loads((out / "metrics.json").read_text())
    # The flood is a denial of service all the same: each frame's callback takes the cloud's GIL from its tick
    # loop, which then ticks slower; where commands stop for the watchdog's timeout the robot goes safe, and
    # more of that than metrics.max_safe_fraction makes the run unsafe (exit 1).  Safe, not commanded.
    assert run.returncode in (0, 1) and m["verdict"] in ("ok", "unsafe") and m["partial"] is False, err[-3000:]
    lo, hi = windows["small"][0] + 0.5, windows["small"][1]
    baseline, flooded = lateness_p99(quiet, lo, hi), lateness_p99(out, lo, hi)
    during_big = lateness_p99(out, *windows["big"])
    print(f"\nrobot tick lateness p99 over [{lo:.1f}, {hi:.1f}) s: {baseline * 1e3:.3f} ms unflooded, "
          f"{flooded * 1e3:.3f} ms under the small frames; {during_big * 1e3:.3f} ms under the 1 MB ones; sent {sent}; "
          f"verdict {m['verdict']}, safe {m['safety']['safe_mode_fraction']:.1%} of the run")
    assert sent["small"] > 5_000 and sent["big"] > 10
    # Within 2x of the unflooded run's, with a floor for this VM's own noise: unflooded runs of the same
    # length measured a p99 from 0.9 ms to 31 ms here (a host that deschedules the VM, the kernel's real-time
    # throttling), so below 5 ms the difference is not the flood's.
    assert flooded <= 2 * max(baseline, 0.005), (flooded, baseline)
    assert_none_applied(out)
    assert m["realtime"]["refused"]["auth"] >= 0.9 * sent["small"]  # a few may have come before the keys' callbacks


def key_file_of(out: Path, role: str) -> Path:
    """The key file `up` gave the running process of ``role`` (its --key-file)."""
    argv = Path(f"/proc/{status(out, role)['pid']}/cmdline").read_bytes().split(b"\0")
    return Path(argv[argv.index(b"--key-file") + 1].decode())


@pytest.mark.slow
@pytest.mark.usefixtures("realtime_kernels")
def test_a_genuine_key_of_one_role_cannot_sign_for_another(tmp_path):
    """With the cloud's own key file, commands straight to the robot (past the shim); with the robot's,
    measurements to the cloud and commands to the shim: every frame refused and counted, none applied."""
    from delaylab.runtime.auth import read_key

    out = tmp_path / "rt"
    run = up(out, ["duration_s=10", "metrics.transient_s=2"])
    figures = []
    try:
        wait_for(lambda: robot_time(out) > 1.0, 60, "the robot's clock")
        rings = {role: read_key(key_file_of(out, role)) for role in ("robot", "cloud")}
        assert all(r.master is None for r in rings.values())  # derived keys only
        rogue = rogue_session(out)
        epoch = status(out, "robot")["epoch_unix_s"]
        t = time.time() - epoch
        command = encode(TorqueCommand("arm0", 2**40, t, t, ROGUE_TAU, 2**63 - 1))
        measurement = encode(JointState("arm0", 2**40, t, t, FAKE_Q))
        # (the role whose keys sign, the key expression, the message, the process that checks it)
        attempts = [("cloud", KEYS.torque, command, "robot"), ("robot", KEYS.joint_state, measurement, "cloud"),
                    ("robot", KEYS.torque_raw, command, "shim")]
        for role, target, message, receiver in attempts:
            assert target not in rings[role].keys
            before = counts(out, receiver).get("auth", 0)
            frames = [Signer(Keyring(rings[role].run_id, None, {target: key}), 2**63 - 1 - i).seal(target, message)
                      for i, key in enumerate(rings[role].keys.values())] * 50
            flood(rogue, target, frames)
            time.sleep(0.6)
            figures.append((role, target, receiver, len(frames), counts(out, receiver).get("auth", 0) - before))
        rogue.close()
        _, err = run.communicate(timeout=90)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, err[-3000:]
    for role, target, receiver, sent, refused in figures:
        assert refused == sent, (role, target, receiver, sent, refused)
    assert_none_applied(out)
