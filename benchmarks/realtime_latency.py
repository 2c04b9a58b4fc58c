"""Real-time run on loopback: what the transport adds to the emulated delay, and how steadily the robot ticks.

One `delaylab up` run of scenarios/paper.yaml with a constant measurement delay, so the delay the shim
scheduled for every joint state is known exactly.  Prints, per joint state seen by the cloud:

* one-way transport overhead = (arrival time at the cloud - sample time) - scheduled delay, split into
  the shim's own lateness (delivered - (t_send + delay)) and shim -> cloud; the robot -> shim leg is
  printed too: with realtime.shim_delay_from=send (the default) the delay counts from the robot's
  t_send, so that leg is inside the delay unless it is longer (``--delay 0`` shows it whole);
* two floors for it: half the round trip of a plain Python UDP ping-pong between two processes
  (benchmarks/transport_latency.py; both sides stay hot), and the one-way time of UDP datagrams sent at
  the robot's 1 kHz to a blocking receiver, which pays the wake-up of a parked thread as the real
  traffic does; and the ratios;
* the robot's tick lateness (wake-up minus deadline) and tick-period jitter |period - dt|.

* what authenticating a message costs on its own (realtime.authenticate): tagging one frame and checking
  it, per message, in this process.

Targets: overhead p99 <= 1 ms, robot tick jitter p99 <= 0.5 ms at 1 kHz.  To compare the run with the
messages unauthenticated, run it again with ``--set realtime.authenticate=false``.

    .venv/bin/python benchmarks/realtime_latency.py [--duration 10] [--delay 0.02] [--no-recording]
        [--set realtime.io_priority=45 ...]
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from transport_latency import bench_udp  # noqa: E402

from delaylab import scenario  # noqa: E402
from delaylab.core.messages import JointState  # noqa: E402
from delaylab.edges.wire import encode  # noqa: E402
from delaylab.runners.realtime import run_up  # noqa: E402
from delaylab.runtime.auth import Keyring, Signer, Verifier, new_key  # noqa: E402
from delaylab.runtime.clock import Pacer, tune_for_realtime  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.yaml"
STAMP = struct.Struct("<d")


def udp_sink(port: int, count: int) -> None:
    """Receive ``count`` stamped datagrams (or until 3 s of silence); print their one-way times [s], one per line."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(3.0)
    print("ready", flush=True)
    ages = []
    try:
        while len(ages) < count:
            data = sock.recv(256)
            ages.append(time.time() - STAMP.unpack_from(data)[0])
    except socket.timeout:
        pass
    print("\n".join(repr(a) for a in ages), flush=True)


def udp_periodic(count: int, period_s: float) -> np.ndarray:
    """One-way times of ``count`` 100-byte datagrams sent every ``period_s`` on the hybrid pacer."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    sink = subprocess.Popen([sys.executable, __file__, "--udp-sink", str(port), str(count)], stdout=subprocess.PIPE,
                            text=True)
    assert sink.stdout.readline().strip() == "ready"
    tune_for_realtime()
    pacer = Pacer(time.perf_counter, 0.0002)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pad = bytes(100 - STAMP.size)
    t0 = time.perf_counter() + 0.01
    for k in range(count):
        pacer.wait_until(t0 + k * period_s)
        sock.sendto(STAMP.pack(time.time()) + pad, ("127.0.0.1", port))
    out, _ = sink.communicate(timeout=30)
    return np.array([float(line) for line in out.split()])


def frame_cost(authenticate: bool, count: int = 20000) -> tuple[float, float]:
    """Mean time to make one frame of a 2-joint state and to check it [s]: with the run's derived key for the
    key expression and the length check before the tag, as the processes do."""
    keyring = Keyring("benchmark", new_key()) if authenticate else None
    key = keyring.key("delaylab/arm0/joint_state") if authenticate else None
    message = encode(JointState("arm0", 1, 0.5, 0.5, np.array([0.1, -0.2])))
    signer = Signer(keyring, time.time_ns())
    verifier = Verifier(key, "delaylab/arm0/joint_state", message_size=len(message))
    t0 = time.perf_counter()
    frames = [signer.seal("delaylab/arm0/joint_state", message) for _ in range(count)]
    t1 = time.perf_counter()
    for frame in frames:
        verifier.open(frame)
    return (t1 - t0) / count, (time.perf_counter() - t1) / count


def pct(x_s: np.ndarray) -> str:
    us = 1e6 * np.asarray(x_s)
    return f"p50 {np.percentile(us, 50):7.1f} us   p99 {np.percentile(us, 99):7.1f} us   max {us.max():8.1f} us"


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=10.0, help="run length [s]")
    parser.add_argument("--delay", type=float, default=0.02, help="constant measurement delay the shim schedules [s]")
    parser.add_argument("--no-recording", action="store_true", help="run without the Rerun recording")
    parser.add_argument("--out", default=None, help="keep the run's files here (default: a temporary folder)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                        help="another scenario override, e.g. realtime.io_priority=0 (repeatable)")
    parser.add_argument("--skip", type=float, default=0.0, metavar="S",
                        help="leave out the joint states sampled in the run's first S seconds (a loaded machine's "
                        "start-up stall)")
    parser.add_argument("--udp-count", type=int, default=2000)
    parser.add_argument("--udp-sink", nargs=2, type=int, metavar=("PORT", "COUNT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.udp_sink:
        udp_sink(*args.udp_sink)
        return 0

    sets = [f"duration_s={args.duration}", "metrics.transient_s=0",
            f"network.measurement.delay={{kind: constant, value: {args.delay}}}", *args.overrides]
    sc = scenario.load(PAPER, sets)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        code, m = run_up(sc, sc.realtime, str(PAPER), sets, out, recording=not args.no_recording, quiet=True)
        if m is None:
            print("the run produced no data", file=sys.stderr)
            return 1
        cloud, shim, robot = (np.load(out / f"{role}.npz") for role in ("cloud", "shim", "robot"))

    kept = cloud["arrival_t_sample"] >= args.skip
    seq, t_arrival, t_sample = (cloud[f"arrival_{k}"][kept] for k in ("seq", "t", "t_sample"))
    overhead = t_arrival - t_sample - args.delay
    meas = shim["channel"] == 0
    by_seq = {int(s): row for s, *row in zip(shim["seq"][meas], shim["t_in"][meas], shim["t_from"][meas],
                                             shim["t_out"][meas])}
    legs = np.array([(t_in - ts, t_out - t_from - args.delay, ta - t_out)
                     for s, ta, ts in zip(seq, t_arrival, t_sample) if int(s) in by_seq
                     for t_in, t_from, t_out in [by_seq[int(s)]]])
    dt = sc.physics.dt
    lateness = robot["lateness"]
    jitter = np.abs(np.diff(robot["t_wake"]) - dt)
    udp = bench_udp(args.udp_count, 100, 200) * 1e-6
    udp_1k = udp_periodic(args.udp_count, dt)

    rt = sc.realtime
    print(f"real-time run: {args.duration:g} s of {PAPER.name}, measurement delay constant {1e3 * args.delay:g} ms, "
          f"recording {'off' if args.no_recording else 'on'}, delay counted from {rt.shim_delay_from}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}; messages authenticated: {'yes' if rt.authenticate else 'NO'}; "
          f"verdict {m['verdict']}, exit {code}")
    print(f"SCHED_FIFO priorities asked for: robot {rt.robot_priority}, shim loop {rt.shim_priority}, "
          f"cloud loop {rt.cloud_priority}, zenoh I/O threads {rt.io_priority}, shim books thread 1 "
          f"(0 = normal scheduling); idle pollers {'on' if rt.idle_poll else 'off'}")
    print(f"joint states seen by the cloud: {len(overhead)}" + (f" (sampled from t = {args.skip:g} s)" if args.skip else ""))
    print(f"one-way overhead (age at cloud - scheduled)  {pct(overhead)}")
    print(f"  shim lateness (delivered - scheduled)      {pct(legs[:, 1])}")
    print(f"  shim -> cloud                              {pct(legs[:, 2])}")
    label = "inside the delay unless longer" if rt.shim_delay_from == "send" else "added to the delay"
    print(f"{'robot -> shim (' + label + ')':45s}{pct(legs[:, 0])}")
    print(f"UDP ping-pong half-RTT (two processes)       {pct(udp)}")
    print(f"UDP one-way at {1 / dt:g} Hz to a blocking receiver   {pct(udp_1k)}")
    for q in (50, 99):
        o = np.percentile(overhead, q)
        print(f"ratio p{q}: overhead / UDP ping-pong half-RTT = {o / np.percentile(udp, q):.0f}x, "
              f"overhead / UDP one-way at 1 kHz = {o / np.percentile(udp_1k, q):.1f}x "
              f"(the overhead crosses two links and the shim)")
    for on in (True, False):
        seal, check = frame_cost(on)
        print(f"one frame {'with' if on else 'without'} its tag: made in {1e6 * seal:.2f} us, checked in "
              f"{1e6 * check:.2f} us")
    print(f"robot tick lateness                          {pct(lateness)}")
    print(f"robot tick-period jitter |period - {1e3 * dt:g} ms|    {pct(jitter)}")
    ok_overhead = np.percentile(overhead, 99) <= 1e-3
    ok_jitter = np.percentile(jitter, 99) <= 0.5e-3
    print(f"targets: overhead p99 <= 1 ms {'met' if ok_overhead else 'MISSED'}; "
          f"tick jitter p99 <= 0.5 ms {'met' if ok_jitter else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
