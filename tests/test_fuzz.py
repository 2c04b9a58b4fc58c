"""Random and mutated messages at the robot's, the shim's and the cloud's inputs, over Zenoh.

Every mutation is built to be invalid in one way (bytes, version, kind, id, size, value, time), so a
receiver that applied any of them is wrong: the robot must apply no torque, the cloud must accept no
measurement, and each refusal must be counted under its reason.  The fuzzer holds the run's key (its frames
pass authentication, tests/test_security.py has the sessions without it): what is fuzzed is the message.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges.transport import Inbox, Link, key_expressions, make_config
from delaylab.edges.wire import Epoch, decode, encode
from delaylab.runtime.auth import Keyring, Signer, Verifier, read_key, write_key

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.yaml"
KEYS = key_expressions("arm0")
# What the fuzzer's buffers are refused for, every time: a buffer of another length than the key's frames for
# its size, before it is decoded (the mutants of another robot id, dof or length: the decoder's "robot_id",
# "dof", "truncated" and "trailing" are reached only by a random flip that keeps the length); the rest, of the
# right length, by the decoder.
WIRE_REASONS = {"size", "magic", "version", "kind", "non_finite"}


def keyed(tmp_path: Path) -> tuple[Path, Keyring]:
    """A run's master key for the processes (--key-file) and the fuzzer."""
    path = write_key(tmp_path / "run.key")
    return path, read_key(path)


def opened(keyring: Keyring, key_expr: str, frame: bytes):
    """The message in a frame the processes published."""
    return decode(Verifier(keyring.key(key_expr), key_expr).open(frame)[0])


def peer_config(connect: list[str]):
    """A session that joins the processes as one of their own: with the scenario's zenoh transport."""
    from delaylab import scenario

    return make_config(connect=connect, low_latency=scenario.load(PAPER).realtime.zenoh_low_latency)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def mutants(msg, rng: np.random.Generator) -> list[bytes]:
    """One buffer per defect, derived from a valid ``msg`` stamped now."""
    good = encode(msg)
    field = "q" if isinstance(msg, JointState) else "tau"
    values = getattr(msg, field)
    nan_payload = bytearray(good)
    nan_payload[-8:] = struct.pack("<d", float("nan"))
    t_sample_at = 5 + len(msg.robot_id) + 2 + 8
    inf_time = bytearray(good)
    inf_time[t_sample_at : t_sample_at + 8] = struct.pack("<d", float("inf"))
    flipped = bytearray(good)
    flipped[int(rng.integers(0, 5))] ^= 1 << int(rng.integers(0, 8))  # magic, version, kind or id length
    other = (TorqueCommand if isinstance(msg, JointState) else JointState)(*msg[:5])
    return [
        rng.bytes(int(rng.integers(0, 80))),
        good[: int(rng.integers(0, len(good)))],
        good + rng.bytes(int(rng.integers(1, 9))),
        b"XX" + good[2:],
        good[:2] + bytes([2]) + good[3:],
        good[:3] + bytes([9]) + good[4:],
        bytes(flipped),
        encode(msg._replace(robot_id="intruder")),
        encode(msg._replace(**{field: np.zeros(len(values) + 1)})),
        bytes(nan_payload),
        bytes(inf_time),
        encode(other),
        encode(Epoch(msg.robot_id, msg.seq, msg.t_sample, msg.t_send, 1.0)),
        encode(msg._replace(seq=2**64 - 1, t_sample=msg.t_sample + 100.0)),  # from the future
        encode(msg._replace(t_sample=msg.t_sample - 100.0)),  # stale
    ]


def spawn(module: str, out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module, str(PAPER), "--out", str(out), "--no-recording", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_epoch(inbox: Inbox, key: Keyring, timeout: float = 30.0) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for payload in inbox.drain():
            return opened(key, KEYS.epoch, payload).epoch_unix_s
        inbox.wait(0.1)
    raise AssertionError("the robot announced no epoch")


def fuzz_until(link: Link, keys: list[str], make, epoch: float, until: float, seed: int) -> int:
    rng = np.random.default_rng(seed)
    sent, seq = 0, 0
    while time.time() < until:
        t = time.time() - epoch
        for key in keys:
            for payload in mutants(make(seq, t), rng):
                link.publish(key, payload)
                sent += 1
        seq += 1
        time.sleep(0.003)
    return sent


def dropped_warnings(stderr: str) -> int:
    return sum("dropped" in line for line in stderr.splitlines())


@pytest.mark.usefixtures("realtime_kernels")
def test_fuzzed_commands_never_reach_the_robots_motors(tmp_path):
    port = free_port()
    key_file, key = keyed(tmp_path)
    robot = spawn("robot_node", tmp_path, "--set=duration_s=4", "--set=metrics.transient_s=1",
                  "--listen", f"tcp/127.0.0.1:{port}", "--key-file", str(key_file))
    try:
        with Link(peer_config([f"tcp/127.0.0.1:{port}"]), seal=Signer(key, time.time_ns()).seal) as link:
            epochs = Inbox()
            link.subscribe(KEYS.epoch, epochs.put)
            link.declare_liveliness(KEYS.alive("shim"))
            link.declare_liveliness(KEYS.alive("cloud"))
            epoch = wait_epoch(epochs, key)
            sent = fuzz_until(link, [KEYS.torque],
                              lambda seq, t: TorqueCommand("arm0", seq, t, t, np.array([1.0, -1.0])),
                              epoch, epoch + 3.7, seed=1)
        _, err = robot.communicate(timeout=30)
    finally:
        if robot.poll() is None:
            robot.kill()
    assert robot.returncode == 0, err[-3000:]
    status = json.loads((tmp_path / "robot.json").read_text())
    assert status["completed"] is True
    drops = status["drops"]
    assert WIRE_REASONS | {"future"} <= set(drops), drops
    counters = status["counters"]["robot"]
    assert counters["stale_commands"] > 0  # well-formed but older than the watchdog timeout: the node's own check
    assert sum(drops.values()) + counters["stale_commands"] + counters["dropped_commands"] > 0.5 * sent
    assert counters["watchdog_entries"] == 1  # safe after 0.1 s, and nothing ever brought it back
    rows = np.load(tmp_path / "robot.npz")
    assert len(rows["t"]) == 4000
    assert (rows["tau"] == 0).all() and (rows["tau_cmd"] == 0).all()
    assert 0 < dropped_warnings(err) <= 8  # rate-limited: about one a second


@pytest.mark.usefixtures("realtime_kernels")
def test_fuzzed_measurements_never_reach_the_cloud_predictors(tmp_path):
    shim_port, cloud_port = free_port(), free_port()
    key_file, key = keyed(tmp_path)
    shim = spawn("delaylab.shim", tmp_path, "--set=duration_s=3", "--set=metrics.transient_s=1",
                 "--listen", f"tcp/127.0.0.1:{shim_port}", "--connect", f"tcp/127.0.0.1:{cloud_port}",
                 "--key-file", str(key_file))
    cloud = spawn("cloud_node", tmp_path, "--set=duration_s=3", "--set=metrics.transient_s=1",
                  "--set=cloud.initialise=first_measurement", "--listen", f"tcp/127.0.0.1:{cloud_port}",
                  "--connect", f"tcp/127.0.0.1:{shim_port}", "--key-file", str(key_file))
    try:
        both = peer_config([f"tcp/127.0.0.1:{shim_port}", f"tcp/127.0.0.1:{cloud_port}"])
        with Link(both, seal=Signer(key, time.time_ns()).seal) as link, \
                Link(peer_config([f"tcp/127.0.0.1:{cloud_port}"])) as observer:
            commands = Inbox()
            observer.subscribe(KEYS.torque_raw, commands.put)  # a session of its own, deaf to the fuzz
            link.declare_liveliness(KEYS.alive("robot"))
            deadline = time.monotonic() + 30
            while (link.connected_peers() < 2 or observer.connected_peers() < 1) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)  # both processes subscribed
            epoch = time.time() + 0.3
            rng = np.random.default_rng(2)
            for _ in range(20):  # the robot's epoch, among garbage on the same key
                link.publish(KEYS.epoch, rng.bytes(int(rng.integers(0, 40))))
                link.publish(KEYS.epoch, encode(Epoch("arm0", 0, 0.0, 0.0, epoch)))
                time.sleep(0.01)
            sent = fuzz_until(link, [KEYS.joint_state, KEYS.joint_state_raw, KEYS.torque_raw],
                              lambda seq, t: JointState("arm0", seq, t, t, np.array([0.3, -0.2])),
                              epoch, epoch + 3.0, seed=3)
            _, cloud_err = cloud.communicate(timeout=30)
            shim.communicate(timeout=30)
            taus = [opened(key, KEYS.torque_raw, p).tau for p in commands.drain()]
    finally:
        for p in (shim, cloud):
            if p.poll() is None:
                p.kill()
    assert cloud.returncode == 0 and shim.returncode == 0, cloud_err[-3000:]
    status = json.loads((tmp_path / "cloud.json").read_text())
    assert status["counters"]["receiver"]["accepted"] == 0
    assert WIRE_REASONS | {"future", "stale"} <= set(status["drops"]), status["drops"]
    assert sum(status["drops"].values()) > 0.3 * sent
    ticks = np.load(tmp_path / "cloud.npz")
    assert len(ticks["t"]) > 2500 and (ticks["tau_cmd"] == 0).all() and len(ticks["arrival_t"]) == 0
    assert taus and all((tau == 0).all() for tau in taus)
    shim_status = json.loads((tmp_path / "shim.json").read_text())
    assert WIRE_REASONS | {"future", "stale"} <= set(shim_status["drops"]), shim_status["drops"]
    # The shim is the network: it forwards none of the fuzzed measurements (the well-formed ones are 50 s old,
    # past realtime.shim_max_age_s: stale); on the command channel the one valid TorqueCommand per round goes
    # through.
    forwarded = np.load(tmp_path / "shim.npz")
    assert not (forwarded["channel"] == 0).any()
    assert 0 < dropped_warnings(cloud_err) <= 8
