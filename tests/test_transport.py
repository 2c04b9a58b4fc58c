"""Zenoh edge on loopback: tcp, router subprocess, liveliness, TLS, clean exit."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from delaylab.core.messages import JointState, TorqueCommand
from delaylab.edges.transport import (
    Inbox,
    Link,
    io_thread_ids,
    key_expressions,
    make_config,
)
from delaylab.edges.wire import decode, encode

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def publish_until_received(pub: Link, key: str, payload: bytes, inbox: Inbox, timeout: float = 5.0) -> list[bytes]:
    """Declarations take a moment to propagate, so resend until the first copy lands."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pub.publish(key, payload)
        if inbox.wait(0.05):
            got = inbox.drain()
            if got:
                return got
    raise AssertionError(f"nothing received on {key} within {timeout} s")


def test_key_expressions_layout_and_validation():
    k = key_expressions("panda_01")
    assert k.joint_state_raw == "delaylab/panda_01/joint_state/raw"
    assert k.joint_state == "delaylab/panda_01/joint_state"
    assert k.torque_raw == "delaylab/panda_01/torque/raw"
    assert k.torque == "delaylab/panda_01/torque"
    assert k.epoch == "delaylab/panda_01/epoch"
    assert k.alive("cloud") == "delaylab/panda_01/alive/cloud"
    assert k.alive_any == "delaylab/panda_01/alive/*"
    for bad in ("a/b", "a*", "$x", "", "x" * 65):
        with pytest.raises(ValueError):
            key_expressions(bad)
    with pytest.raises(ValueError):
        k.alive("**")


def test_make_config_defaults_and_file_overrides(tmp_path):
    cfg = make_config()
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("listen/endpoints")) == []
    assert json.loads(cfg.get_json("connect/endpoints")) == []
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False

    path = tmp_path / "base.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:1"] },'
        ' scouting: { multicast: { enabled: false } } }'
    )
    kept = make_config(config_file=path)
    assert json.loads(kept.get_json("mode")) == "client"
    assert json.loads(kept.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]
    over = make_config(mode="peer", connect=["tcp/127.0.0.1:2"], config_file=path)
    assert json.loads(over.get_json("mode")) == "peer"
    assert json.loads(over.get_json("connect/endpoints")) == ["tcp/127.0.0.1:2"]
    fast = make_config(config_file=path, low_latency=True)
    assert json.loads(fast.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(fast.get_json("transport/unicast/qos/enabled")) is False
    assert json.loads(fast.get_json("mode")) == "client"
    assert json.loads(kept.get_json("transport/unicast/lowlatency")) is False
    with pytest.raises(ValueError):
        make_config(mode="bridge")
    with pytest.raises(ValueError, match="Endpoints must be"):
        make_config(listen=["not-an-endpoint"])
    with pytest.raises(ValueError):
        make_config(config_file=tmp_path / "missing.json5")


def test_inbox_keeps_order_bounds_and_survives_concurrent_producers():
    box = Inbox()
    assert box.drain() == [] and not box.wait(0.0)
    n_threads, per_thread = 4, 5000

    def produce(t: int) -> None:
        for i in range(per_thread):
            box.put(bytes([t]) + i.to_bytes(4, "little"))

    threads = [threading.Thread(target=produce, args=(t,)) for t in range(n_threads)]
    got: list[bytes] = []
    for th in threads:
        th.start()
    while any(th.is_alive() for th in threads):
        got += box.drain()
    got += box.drain()
    assert len(got) == n_threads * per_thread
    for t in range(n_threads):
        seqs = [int.from_bytes(b[1:], "little") for b in got if b[0] == t]
        assert seqs == list(range(per_thread))

    bounded = Inbox(maxlen=3)
    for i in range(10):
        bounded(bytes([i]))
    assert len(bounded) == 3 and bounded.drain() == [b"\x07", b"\x08", b"\x09"]


# Both on zenoh's default transport, both on its low-latency one, and one of each (they fall back to the default).
@pytest.mark.parametrize("robot_fast, cloud_fast", [(False, False), (True, True), (True, False)])
def test_pub_sub_round_trip_over_explicit_tcp(robot_fast, cloud_fast):
    port = free_port()
    k = key_expressions("r1")
    msg = JointState("r1", 0, 0.001, 0.0011, np.array([0.1, -0.2, 0.3]))
    with Link(make_config(listen=[f"tcp/127.0.0.1:{port}"], low_latency=robot_fast), block_when_congested=True) as robot, \
            Link(make_config(connect=[f"tcp/127.0.0.1:{port}"], low_latency=cloud_fast)) as cloud:
        assert sys.getswitchinterval() <= 0.0005
        inbox = Inbox()
        cloud.subscribe(k.joint_state, inbox.put)
        robot.declare_publisher(k.joint_state)  # up front; publish then reuses it
        declared = len(robot._handles)
        first = publish_until_received(robot, k.joint_state, encode(msg), inbox)
        assert len(robot._handles) == declared
        out = decode(first[0], expected_robot_id="r1", expected_dof=3)
        assert out.seq == 0 and np.array_equal(out.q, msg.q)
        assert robot.connected_peers() == 1 and cloud.connected_peers() == 1

        time.sleep(0.05)
        inbox.drain()
        # A blocking publisher loses nothing even when the CPU is contended.
        for seq in range(1, 501):
            robot.publish(k.joint_state, encode(msg._replace(seq=seq)))
        assert wait_until(lambda: len(inbox) >= 500)
        assert [decode(b).seq for b in inbox.drain()] == list(range(1, 501))


def test_a_subscriber_takes_only_its_frame_size_and_zenoh_drops_messages_over_its_limit():
    """Frames of another length reach ``wrong_size`` (uncopied), not the callback; a fragmented message over
    zenoh's link limit (MAX_MESSAGE_BYTES) reaches neither, and the link keeps carrying the right ones."""
    from delaylab.edges.transport import MAX_MESSAGE_BYTES

    port = free_port()
    key = "delaylab/r1/torque"
    with Link(make_config(listen=[f"tcp/127.0.0.1:{port}"]), block_when_congested=True) as sender, \
            Link(make_config(connect=[f"tcp/127.0.0.1:{port}"])) as receiver:
        assert make_config().get_json("transport/link/rx/max_message_size") == str(MAX_MESSAGE_BYTES)
        taken, wrong = Inbox(), []
        receiver.subscribe(key, taken.put, size=100, wrong_size=wrong.append)
        publish_until_received(sender, key, b"a" * 100, taken)
        taken.drain()
        for payload in (b"b" * 99, b"c" * 101, b"d" * 2000, b"e" * (MAX_MESSAGE_BYTES + 1), b"f" * 1_000_000,
                        b"g" * 100):
            sender.publish(key, payload)
        assert wait_until(lambda: len(taken) >= 1)
        time.sleep(0.2)
        assert taken.drain() == [b"g" * 100]
        # Up to one batch (64 KiB) a message reaches the length check; the 1 MB one, over zenoh's limit on a
        # reassembled message, was dropped by zenoh itself.
        assert wrong == [99, 101, 2000, MAX_MESSAGE_BYTES + 1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread names and SCHED_FIFO are Linux's")
def test_callbacks_run_on_zenohs_io_threads_whose_priority_can_be_raised():
    """No hand-off to a Python thread per sample: the callback runs on a thread ``raise_io_priority`` covers."""
    port = free_port()
    with Link(make_config(listen=[f"tcp/127.0.0.1:{port}"])) as pub, Link(
        make_config(connect=[f"tcp/127.0.0.1:{port}"])
    ) as sub:
        inbox, callback_threads = Inbox(), set()

        def on_payload(payload: bytes) -> None:
            callback_threads.add(threading.get_native_id())
            inbox.put(payload)

        sub.subscribe("t/io", on_payload)
        publish_until_received(pub, "t/io", b"x", inbox)
        io = io_thread_ids()
        assert callback_threads and callback_threads <= set(io)
        assert threading.get_native_id() not in io
        assert sub.raise_io_priority(0) is None
        refused = sub.raise_io_priority(1)
        try:
            if refused is None:
                assert all(os.sched_getscheduler(tid) == os.SCHED_FIFO for tid in io)
            else:
                assert "SCHED_FIFO 1 refused" in refused
        finally:
            for tid in io:  # zenoh's runtime outlives the session: leave this test process as it was
                try:
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
        assert os.sched_getscheduler(0) == os.SCHED_OTHER


def _start_router(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "delaylab.transport", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=cwd,
    )
    ready = threading.Event()
    lines: list[str] = []

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if "ready" in line:
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    if not ready.wait(10.0):
        proc.kill()
        raise AssertionError(f"router did not start: {proc.stderr.read()}")
    proc.lines = lines  # type: ignore[attr-defined]
    return proc


def test_two_clients_through_router_subprocess():
    port = free_port()
    router = _start_router("--listen", f"tcp/127.0.0.1:{port}")
    try:
        k = key_expressions("arm")
        ep = [f"tcp/127.0.0.1:{port}"]
        with Link(make_config(mode="client", connect=ep)) as cloud, Link(
            make_config(mode="client", connect=ep)
        ) as robot:
            assert robot.connected_peers() == 1  # the router, not the other client
            inbox = Inbox()
            robot.subscribe(k.torque, inbox.put)
            cmd = TorqueCommand("arm", 9, 0.5, 0.5004, np.array([1.5, -2.5]))
            got = publish_until_received(cloud, k.torque, encode(cmd), inbox)
            out = decode(got[0], expected_robot_id="arm", expected_dof=2)
            assert out.seq == 9 and np.array_equal(out.tau, cmd.tau)
    finally:
        router.send_signal(signal.SIGTERM)
        rc = router.wait(timeout=10)
    assert rc == 0
    assert wait_until(lambda: any("closed" in line for line in router.lines), 2.0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread names and SCHED_FIFO are Linux's")
@pytest.mark.parametrize("priority", [45, 0])
def test_the_router_puts_its_io_threads_in_sched_fifo(priority):
    """Every hop of a router run passes through the router's I/O threads: SCHED_FIFO ``--io-priority`` as the
    nodes' own, where the machine allows it (else it says so), none with 0."""
    import re

    port = free_port()
    router = _start_router("--listen", f"tcp/127.0.0.1:{port}", f"--io-priority={priority}")
    try:
        with Link(make_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"])):
            time.sleep(0.2)  # the router's link to this client is up
            io = []
            for tid in os.listdir(f"/proc/{router.pid}/task"):
                with open(f"/proc/{router.pid}/task/{tid}/comm") as f:
                    if re.fullmatch(r"(rx|tx|net|acc|app)-\d+", f.read().strip()):
                        io.append(int(tid))
            policies = {os.sched_getscheduler(tid) for tid in io}
            refused = any("normal scheduling" in line for line in router.lines)
            assert io
            if priority == 0 or refused:
                assert policies == {os.SCHED_OTHER}
                assert refused == (priority > 0)
            else:
                assert policies == {os.SCHED_FIFO}
                assert {os.sched_getparam(tid).sched_priority for tid in io} == {priority}
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=10) == 0


def test_liveliness_token_appears_and_disappears_on_close():
    port = free_port()
    k = key_expressions("r1")
    events: list[tuple[str, bool]] = []
    with Link(make_config(listen=[f"tcp/127.0.0.1:{port}"])) as watcher:
        watcher.watch_liveliness(k.alive_any, lambda key, alive: events.append((key, alive)))
        robot = Link(make_config(connect=[f"tcp/127.0.0.1:{port}"])).open()
        robot.declare_liveliness(k.alive("robot"))
        assert wait_until(lambda: (k.alive("robot"), True) in events)

        late: list[tuple[str, bool]] = []
        watcher.watch_liveliness(k.alive_any, lambda key, alive: late.append((key, alive)))
        assert wait_until(lambda: late == [(k.alive("robot"), True)]), "history must replay live tokens"

        robot.close()
        assert wait_until(lambda: (k.alive("robot"), False) in events)
    assert events == [(k.alive("robot"), True), (k.alive("robot"), False)]


needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make certificates")


def make_certs(out: Path) -> Path:
    """`delaylab certs OUT`, as a user runs it."""
    res = subprocess.run([sys.executable, "-m", "delaylab", "certs", str(out)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    # The CA's key is not among them: it was deleted once it had signed these.
    assert sorted(p.name for p in out.iterdir()) == sorted(["ca.pem"] + [f"{n}.{e}" for n in ("router", "robot",
                                                            "shim", "cloud") for e in ("pem", "key")])
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in out.glob("*.key"))
    return out


@needs_openssl
def test_certs_cover_the_names_asked_and_refuse_bad_input(tmp_path, capsys, monkeypatch):
    from delaylab.cli import main

    certs = make_certs(tmp_path / "certs")
    assert main(["certs", str(tmp_path / "named"), "--san", "DNS:cloud.lab", "--san", "IP:10.0.0.5"]) == 0
    names = subprocess.run(["openssl", "x509", "-in", str(tmp_path / "named" / "router.pem"), "-noout", "-ext",
                            "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert all(n in names for n in ("DNS:localhost", "IP Address:127.0.0.1", "DNS:cloud.lab", "IP Address:10.0.0.5"))
    for role in ("robot", "shim", "cloud"):  # each signed by its own CA, not by another's
        pem = str(certs / f"{role}.pem")
        assert subprocess.run(["openssl", "verify", "-CAfile", str(certs / "ca.pem"), pem],
                              capture_output=True).returncode == 0
        assert subprocess.run(["openssl", "verify", "-CAfile", str(tmp_path / "named" / "ca.pem"), pem],
                              capture_output=True).returncode != 0
    capsys.readouterr()
    assert main(["certs", str(tmp_path / "bad"), "--san", "cloud.lab"]) == 2
    assert "--san: 'cloud.lab' is not DNS:NAME or IP:ADDRESS" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    assert main(["certs", str(tmp_path / "none")]) == 2
    assert "needs the openssl command" in capsys.readouterr().err


def write_json5(path: Path, config: dict) -> Path:
    path.write_text(json.dumps(config, indent=2))
    return path


@needs_openssl
def test_tls_on_loopback(tmp_path):
    certs = make_certs(tmp_path / "certs")
    stranger = make_certs(tmp_path / "stranger")
    port = free_port()
    no_scouting = {"multicast": {"enabled": False}}
    server_cfg = write_json5(tmp_path / "server.json5", {
        "mode": "peer",
        "listen": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "scouting": no_scouting,
        "transport": {"link": {"tls": {
            "listen_private_key": str(certs / "router.key"),
            "listen_certificate": str(certs / "router.pem"),
        }}},
    })

    def client_cfg(ca: Path) -> Path:
        return write_json5(tmp_path / f"client_{ca.parent.name}.json5", {
            "mode": "client",
            "connect": {"endpoints": [f"tls/localhost:{port}"]},
            "scouting": no_scouting,
            "transport": {"link": {"tls": {"root_ca_certificate": str(ca)}}},
        })

    k = key_expressions("r1")
    msg = JointState("r1", 5, 1.0, 1.001, np.array([0.25]))
    with Link(make_config(config_file=server_cfg)) as server:
        with Link(make_config(config_file=client_cfg(certs / "ca.pem"))) as client:
            links = client.session.info.links()
            assert links and all(str(link.dst).startswith("tls/") for link in links)
            inbox = Inbox()
            server.subscribe(k.joint_state, inbox.put)
            got = publish_until_received(client, k.joint_state, encode(msg), inbox)
            assert decode(got[0]).seq == 5
        with pytest.raises(ConnectionError, match="Unable to connect"):
            Link(make_config(config_file=client_cfg(stranger / "ca.pem"))).open()


@needs_openssl
def test_example_mtls_configs_through_router(tmp_path, monkeypatch):
    """scenarios/zenoh/*-tls.json5 as shipped, with only the port overridden."""
    make_certs(tmp_path / "scenarios" / "zenoh" / "certs")
    monkeypatch.chdir(tmp_path)  # the example configs name their certificates relative to the cwd
    examples = REPO / "scenarios" / "zenoh"
    port = free_port()
    router = _start_router(
        "--config", str(examples / "router-tls.json5"), "--listen", f"tls/127.0.0.1:{port}", cwd=tmp_path
    )
    try:
        ep = [f"tls/localhost:{port}"]
        client_file = examples / "client-tls.json5"
        with Link(make_config(config_file=client_file, connect=ep)) as cloud, Link(
            make_config(config_file=client_file, connect=ep)
        ) as robot:
            k = key_expressions("r1")
            inbox = Inbox()
            robot.subscribe(k.torque, inbox.put)
            cmd = TorqueCommand("r1", 1, 0.0, 0.0001, np.array([3.0, 4.0]))
            got = publish_until_received(cloud, k.torque, encode(cmd), inbox)
            assert np.array_equal(decode(got[0]).tau, cmd.tau)

        no_client_cert = write_json5(tmp_path / "server_auth_only.json5", {
            "mode": "client",
            "connect": {"endpoints": ep},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"root_ca_certificate": "scenarios/zenoh/certs/ca.pem"}}},
        })
        with pytest.raises(ConnectionError):
            Link(make_config(config_file=no_client_cert)).open()
        # A client certificate of another CA (a certificate and key of its own, that the router's CA never
        # signed) is refused too.
        stranger = make_certs(tmp_path / "stranger")
        wrong_ca = write_json5(tmp_path / "wrong_ca.json5", {
            "mode": "client",
            "connect": {"endpoints": ep},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"root_ca_certificate": "scenarios/zenoh/certs/ca.pem",
                                           "connect_private_key": str(stranger / "cloud.key"),
                                           "connect_certificate": str(stranger / "cloud.pem"),
                                           "enable_mtls": True}}},
        })
        with pytest.raises(ConnectionError):
            Link(make_config(config_file=wrong_ca)).open()
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=10) == 0


def test_forgotten_open_link_does_not_hang_interpreter_exit():
    """zenoh joins its callback threads before atexit; the exit hook must close the session first."""
    code = (
        "from delaylab.edges.transport import Link, make_config, Inbox\n"
        "link = Link(make_config()).open()\n"
        "link.subscribe('t/x', Inbox().put)\n"
        "link.watch_liveliness('t/**', lambda k, a: None)\n"
        "print('opened', flush=True)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=20)
    assert proc.returncode == 0 and "opened" in proc.stdout


def test_importing_wire_does_not_import_zenoh():
    code = "import sys, delaylab.edges.wire, delaylab.core.messages; print('zenoh' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=20)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def test_a_forked_child_exits_without_closing_its_parents_sessions():
    """A sweep's local pool forks workers from a process that may hold a session (a test's, a caller's): the
    child inherits it but not zenoh's threads, and closing it at exit would wait for them forever."""
    import multiprocessing

    with Link(make_config(listen=[f"tcp/127.0.0.1:{free_port()}"])):
        child = multiprocessing.get_context("fork").Process(target=int)
        child.start()
        child.join(20)
        alive = child.is_alive()
        if alive:
            child.kill()
        assert not alive and child.exitcode == 0
