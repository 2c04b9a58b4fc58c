"""``delaylab up``: a real-time run's processes started, watched, restarted when they die, stopped, collected.

One robot process per robot, one shim and one cloud (and optionally a zenoh router); when the robots are
done the rest are stopped and :func:`delaylab.runners.collect.collect_run` merges their files into the same
``metrics.json`` and ``timeseries.npz`` a lockstep run writes.  Each run gets a fresh key
(``realtime.authenticate``), readable by its owner only and removed after the run; the children stop when
`up` dies (:mod:`delaylab.runtime.lifeline`), and a guard process collects what they leave if it does.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from delaylab import scenario as scenario_mod
from delaylab.edges import telemetry
from delaylab.edges.transport import make_config
from delaylab.results.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, run_exit_code
from delaylab.runners.collect import clear_outputs, collect_run, merge_recordings
from delaylab.runners.progress import ProgressLine
from delaylab.runners.roles import file_name, participants, process_name, role_keyrings
from delaylab.runtime import auth, lifeline
from delaylab.runtime.process import setup_logging
from delaylab.scenario import build
from delaylab.scenario.realtime import RealtimeSpec

log = logging.getLogger("delaylab.up")

ROLES = ("robot", "shim", "cloud")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Child:
    """One subprocess in its own session (so a signal to its group reaches everything it started), output teed to a log."""

    def __init__(self, role: str, cmd: list[str], log_path: Path, echo, ready: str | None = None,
                 with_parent: bool = True):
        self.role = role
        self.cmd = cmd
        self.ready = threading.Event()
        self._ready_text = ready
        self._log = open(log_path, "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        if with_parent:  # it stops when this process dies (runtime.lifeline)
            env = lifeline.child_env(env)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, env=env)
        self._echo = echo  # each output line also goes to echo(line), when not None
        self._tee = threading.Thread(target=self._copy, daemon=True)
        self._tee.start()

    def _copy(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            if self._ready_text is not None and self._ready_text.encode() in line:
                self.ready.set()
            if self._echo is not None:
                self._echo(line)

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


def stop_children(children: Sequence[Child], grace_s: float) -> list[str]:
    """SIGTERM every group, wait up to ``grace_s``, SIGKILL whatever is left, reap everything; the names killed."""
    for child in children:
        if child.poll() is None:
            child.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    killed = []
    for child in children:
        try:
            child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.error("%s (pid %d) ignored SIGTERM for %.1f s: SIGKILL", child.role, child.pid, grace_s)
            killed.append(child.role)
    for child in children:
        child.signal_group(signal.SIGKILL)
        child.proc.wait()
        child.finish()
    return killed


def how_it_ended(code: int) -> str:
    """An exit status in words: ``exited with code 1``, ``was killed by SIGKILL``."""
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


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


MODULES = {"robot": "robot_node", "shim": "delaylab.network.shim", "cloud": "cloud_node"}


def run_up(sc, rt: RealtimeSpec, scenario_path: str, overrides: Sequence[str], out: Path, *,
           recording: bool = True, viewer: str | None = None, quiet: bool = False) -> tuple[int, dict | None]:
    """Start the run's processes, wait for the robots to finish, stop the rest, merge: (exit code, metrics)."""
    out.mkdir(parents=True, exist_ok=True)
    clear_outputs(out, [r.id for r in sc.fleet])
    run_id = f"{sc.name}-{uuid.uuid4().hex[:12]}"
    config = str(sc.resolve(rt.zenoh_config)) if rt.zenoh_config else None
    who = participants(sc)
    names = [process_name(role, rid) for role, rid in who]
    ports = {name: free_port() for name in (*names, "router")}
    flags = endpoints(rt, ports, names)
    common = [str(scenario_path), *(f"--set={o}" for o in overrides), "--out", str(out), "--run-id", run_id]
    # The run's key, in a folder only this user can enter; gone with the run (a guard removes it if `up` is killed).
    key_dir = Path(tempfile.mkdtemp(prefix="delaylab-key-"))
    # Each process gets the keys of what it signs and checks, and no others (auth.ROLE_KEYS).
    key_files = {}
    if rt.authenticate:
        for name, keyring in role_keyrings(sc, auth.Keyring(run_id, auth.new_key())).items():
            key_files[name] = ["--key-file", str(auth.write_keyring(key_dir / f"{file_name(name)}.key", keyring))]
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
        cmd = [sys.executable, "-m", MODULES[role], *common, *key_files.get(name, []), *flags[name],
               *(["--robot", rid] if rid else [])]
        folder = out / rid if rid else out
        folder.mkdir(parents=True, exist_ok=True)
        return Child(name, cmd, folder / f"{role}.log", echo)

    robots = [n for n in names if n.startswith("robot")]
    progress = ProgressLine(out / sc.fleet[0].id if sc.fleet else out, sc.duration_s, quiet=quiet)
    echo = None if quiet else progress.write
    children: dict[str, Child] = {}
    restarts = Counter()
    deaths: list[dict] = []  # every process that ended before it was asked to
    failure = None
    stop = threading.Event()
    signalled: list[str] = []
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}

    def on_signal(signum, frame) -> None:
        # A flag, not an exception: raised inside Popen it could leave a started child unrecorded.
        signalled.append(signal.Signals(signum).name)
        stop.set()

    def died(name: str, code: int) -> str:
        what = f"{name} {how_it_ended(code)}"
        deaths.append({"process": name, "exit_code": code, "how": how_it_ended(code),
                       "at_up_s": round(time.monotonic() - wall0, 3)})
        return what

    for s in previous:
        signal.signal(s, on_signal)
    wall0 = time.monotonic()
    pollers = []
    guard = Child("guard", [sys.executable, "-m", "delaylab.realtime", "guard", str(scenario_path), "--out", str(out),
                            "--parent", str(os.getpid()), "--key-dir", str(key_dir),
                            "--grace", str(rt.stop_grace_s), *(f"--set={o}" for o in overrides)],
                  out / "guard.log", echo, with_parent=False)
    try:
        if rt.idle_poll:
            if hasattr(os, "sched_setaffinity"):
                for cpu in sorted(os.sched_getaffinity(0)):
                    name = f"idle_poll:{cpu}"
                    cmd = [sys.executable, "-m", "delaylab.runtime.idle_poll", "--cpu", str(cpu), "--parent", str(os.getpid())]
                    children[name] = Child(name, cmd, out / "idle_poll.log", echo)
                    pollers.append(name)
            else:
                log.warning("realtime.idle_poll: needs Linux (sched_setaffinity, SCHED_IDLE); running without")
        if rt.transport == "router":
            router_cmd = [sys.executable, "-m", "delaylab.transport", "router", "--listen",
                          f"{rt.protocol}/127.0.0.1:{ports['router']}"] + (["--config", config] if config else []) \
                + ["--low-latency"] * rt.zenoh_low_latency + [f"--io-priority={rt.io_priority}"]
            children["router"] = Child("router", router_cmd, out / "router.log", echo, ready="ready")
            ready_by = time.monotonic() + 15.0
            while not (children["router"].ready.wait(0.05) or stop.is_set()):
                if time.monotonic() > ready_by or children["router"].poll() is not None:
                    failure = "the zenoh router did not come up (see router.log)"
                    break
        if failure is None:
            for name in names:
                if not stop.is_set():
                    children[name] = start(name)
        durations = run_durations(sc)
        longest = max(durations.values())
        deadline = time.monotonic() + 2 * rt.startup_timeout_s + longest + 10.0
        faults = FaultKills(sc, out)
        while (failure is None and not stop.is_set() and all(n in children for n in names)
               and any(children[r].poll() is None for r in robots)):
            if time.monotonic() > deadline:
                failure = "the robots did not finish in time" if sc.fleet else "the robot did not finish in time"
            if "router" in children and children["router"].poll() is not None:
                failure = died("router", children["router"].poll()) + " mid-run (see router.log)"
            faults.kill_due(children)
            for role in ("shim", "cloud"):
                code = children[role].poll()
                if code is None or failure:
                    continue
                if faults.killed(role):  # the scenario's fault: started again after its down_s, not counted
                    if faults.restart_due(role, code, died):
                        children[role].finish()
                        children[role] = start(role)
                    continue
                if code == EXIT_OK and _runs_over(out, durations):
                    continue  # ended with the run; a robot process may still be writing its files
                what = died(role, code)
                if code == EXIT_BAD_INPUT:
                    failure = f"{role} refused its input (exit code 2, see {role}.log)"
                elif restarts[role] >= rt.max_restarts:
                    failure = f"{what} and was restarted {restarts[role]} times already (see {role}.log)"
                else:
                    restarts[role] += 1
                    log.warning("%s mid-run: restarting it (%d/%d)", what, restarts[role], rt.max_restarts)
                    children[role].finish()
                    children[role] = start(role)
            progress.update()
            stop.wait(faults.wait_s(0.05))
        for name in robots:  # a robot that ended without finishing its run, or diverging (its verdict says that)
            code = children[name].poll() if name in children else None
            if code not in (None, 0) and failure is None and not _diverged(out, name):
                failure = f"{died(name, code)} (see its log)"
    finally:
        progress.close()
        for s in previous:
            signal.signal(s, signal.SIG_IGN)
        # The senders first: the shim's books then close on everything they sent (tests/test_realtime.py).
        senders = [children[r] for r in (*robots, "cloud") if r in children]
        killed = stop_children(senders, rt.stop_grace_s)
        killed += stop_children([children[r] for r in ("shim", "router", *pollers) if r in children], rt.stop_grace_s)
        for s, handler in previous.items():
            signal.signal(s, handler)
        stop_children([guard], rt.stop_grace_s)
        shutil.rmtree(key_dir, ignore_errors=True)
    if killed and failure is None:
        failure = f"{', '.join(killed)} did not stop within {rt.stop_grace_s:g} s of SIGTERM and had to be killed"
    for name in ("shim", "cloud", "router"):  # SIGTERM (ours) ends one still starting before its handler is set
        code = children[name].proc.returncode if name in children else None
        if code not in (None, 0, -signal.SIGTERM) and name not in killed and failure is None and not signalled \
                and not faults.killed(name):  # killed by a fault the run ended before it was started again
            failure = f"{died(name, code)} at the end of the run (see {name}.log)"
    interrupted = bool(signalled)
    if interrupted:
        log.warning("%s: stopped the run", signalled[0])
    if failure:
        log.error("%s", failure)
    codes = {r.partition(":")[2] or "robot": children[r].proc.returncode for r in robots if r in children}
    extra = {"transport": f"{rt.transport}/{rt.protocol}", "authenticated": rt.authenticate,
             "idle_pollers": len(pollers), "restarts": dict(restarts), "deaths": deaths, "interrupted": interrupted,
             **({"fault_kills": faults.done} if sc.faults else {}),
             "failure": failure, "up_wall_time_s": time.monotonic() - wall0}
    extra.update({"robot_exit_codes": codes} if sc.fleet else {"robot_exit_code": codes.get("robot")})
    try:
        metrics = collect_run(sc, out, partial=interrupted or failure is not None, extra=extra)
    except RuntimeError as exc:
        log.error("%s", exc)
        return EXIT_FAILED, None
    if recording:
        merge_recordings(out, [r.id for r in sc.fleet])
    return run_exit_code(metrics), metrics


class FaultKills:
    """The scenario's restart faults, executed: SIGKILL to the shim's or cloud's process group at its ``at_s`` on
    the robot's clock, and a new process ``down_s`` later (the restart `up` does for a process that died, not
    counted against realtime.max_restarts).  ``done`` lists each one: when it was due, killed and restarted."""

    def __init__(self, sc, out: Path):
        self._out, self._rid = out, sc.fleet[0].id if sc.fleet else None
        self._pending = sorted((f for f in sc.faults if f.kind in ("cloud_restart", "shim_restart")),
                               key=lambda f: f.at_s)
        self._epoch = None
        self._down: dict[str, tuple[float, dict]] = {}  # role -> (monotonic restart time, its entry in done)
        self.done: list[dict] = []

    def _run_time(self) -> float | None:
        if self._epoch is None:
            self._epoch = _robot_status(self._out, self._rid).get("epoch_unix_s")
        return None if self._epoch is None else time.time() - self._epoch

    def wait_s(self, longest: float) -> float:
        """How long the supervisor may sleep: ``longest``, less when a kill is due sooner."""
        now = self._run_time() if self._pending else None
        return longest if now is None else max(0.0, min(longest, self._pending[0].at_s - now))

    def kill_due(self, children: dict) -> None:
        now = self._run_time() if self._pending else None
        while now is not None and self._pending and self._pending[0].at_s <= now:
            f = self._pending.pop(0)
            role = f.kind.removesuffix("_restart")
            if role in self._down:
                continue  # still down from an earlier fault
            children[role].signal_group(signal.SIGKILL)
            entry = {"kind": f.kind, "at_s": f.at_s, "killed_at_s": round(self._run_time(), 4), "restarted_at_s": None}
            self.done.append(entry)
            self._down[role] = (time.monotonic() + f.down_s, entry)
            log.warning("fault %s: SIGKILL to the %s at t = %.3f s", f.kind, role, entry["killed_at_s"])

    def killed(self, role: str) -> bool:
        return role in self._down

    def restart_due(self, role: str, code: int, died) -> bool:
        """Whether the killed ``role`` (exit ``code``) is due to start again; its death is recorded once."""
        at, entry = self._down[role]
        if "how" not in entry:
            entry["how"] = died(role, code)
        if time.monotonic() < at:
            return False
        del self._down[role]
        entry["restarted_at_s"] = round(self._run_time(), 4)
        return True


def run_durations(sc) -> dict:
    """Each robot's duration_s by its id (None for the robot of a scenario without a fleet)."""
    return {m.robot.id if sc.fleet else None: m.duration_s for m in scenario_mod.fleet_members(sc)}


def _runs_over(out: Path, durations: dict) -> bool:
    """Whether every robot's run (``durations``, as run_durations gives them) has reached its end by its own
    epoch (from its status file).

    The shim and the cloud end theirs END_GRACE_S after that and exit 0, while a robot process may still be
    writing its files: such an exit is the end of their run, not a death to restart.
    """
    for rid, duration in durations.items():
        epoch = _robot_status(out, rid).get("epoch_unix_s")
        if epoch is None or time.time() - epoch < duration:
            return False
    return True


def _robot_status(out: Path, rid: str | None) -> dict:
    """The status file of robot ``rid``'s process (None: the robot of a scenario without a fleet), {} until written."""
    try:
        return json.loads((out / rid if rid else out).joinpath("robot.json").read_text())
    except (OSError, ValueError):
        return {}


def _diverged(out: Path, name: str) -> bool:
    """Whether the robot process ``name`` ended its run by diverging (its status says so)."""
    return _robot_status(out, name.partition(":")[2] or None).get("diverged_at") is not None


def up(scenario_path: str, overrides: Sequence[str] = (), out: Path | None = None, *, recording: bool = True,
       viewer: str | None = None, quiet: bool = False) -> tuple[int, dict | None]:
    """``delaylab up``: check the scenario, run it in real time into ``out``; (exit code, metrics or None)."""
    setup_logging(quiet)
    sc = scenario_mod.load(scenario_path, list(overrides))
    rt = sc.realtime
    build.make_cloud(sc, build.make_robot(sc, build.make_plant(sc)).dof)  # bad input is refused here, not in a child
    if rt.zenoh_config is not None:
        try:
            make_config(config_file=sc.resolve(rt.zenoh_config))
        except ValueError as exc:
            raise scenario_mod.ScenarioError(f"realtime.zenoh_config: {exc}") from None
    # Compiled here once (or loaded from numba's cache) before the children start: three children compiling
    # at once on a cold cache take longer than the robot waits for its peers.
    for member in scenario_mod.fleet_members(sc):
        build.warm_up(member)
    out = Path(out) if out else Path("runs") / f"{sc.name}-rt"
    if viewer == "spawn":
        rec = telemetry.open_recording("delaylab", f"{sc.name}-viewer", viewer="spawn")
        viewer = None if rec is None else f"rerun+http://127.0.0.1:{telemetry.DEFAULT_VIEWER_PORT}/proxy"
        telemetry.close_recording(rec)
    return run_up(sc, rt, scenario_path, overrides, out, recording=recording, viewer=viewer, quiet=quiet)
