"""docker-compose.yml: valid, wired consistently, and its services' commands run as written on loopback.

CI has no Docker engine.  When the docker-compose CLI is installed, `docker-compose config` validates the
file against the Compose schema; either way the test reads the YAML, checks how the services are wired,
and then runs every service's `command:` locally, with only the container host names and ports mapped to
free loopback ports, the /runs volume to a temporary folder, and a 3 s duration.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "docker-compose.yml"
NODES = {"robot": "robot_node", "shim": "delaylab.shim", "cloud": "cloud_node"}


def services() -> dict:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def flag(command: list[str], name: str) -> list[str]:
    return [command[i + 1] for i, word in enumerate(command[:-1]) if word == name]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_compose_file_validates_and_wires_the_run():
    if shutil.which("docker-compose"):
        res = subprocess.run(["docker-compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True,
                             cwd=REPO, timeout=60)
        assert res.returncode == 0, res.stderr
    svc = services()
    assert set(NODES) | {"router", "viewer", "collect", "clear", "key"} <= set(svc)
    # Inside its container (compose's network); no service publishes a port beyond the host's loopback.
    router_listen = flag(svc["router"]["command"], "--listen")
    assert router_listen == ["tcp/0.0.0.0:7447"] and "ports" not in svc["router"]
    viewer = svc["viewer"]["command"]
    assert viewer[:2] == ["rerun", "--serve-web"]
    grpc, web = flag(viewer, "--port")[0], flag(viewer, "--web-viewer-port")[0]
    assert set(svc["viewer"]["ports"]) == {f"127.0.0.1:{web}:{web}", f"127.0.0.1:{grpc}:{grpc}"}
    assert all(str(port).startswith("127.0.0.1:") for s in svc.values() for port in s.get("ports", []))
    # Fresh keys per run: each node's own, in a volume only that node mounts.
    assert svc["key"]["command"] == ["python", "-m", "delaylab.realtime", "keys", "scenarios/paper.yaml", "--out",
                                     "/keys"]
    assert sorted(svc["key"]["volumes"]) == sorted(f"keys-{role}:/keys/{role}" for role in NODES)
    assert set(yaml.safe_load(COMPOSE.read_text())["volumes"]) == {f"keys-{role}" for role in NODES}
    for role, module in NODES.items():
        command = svc[role]["command"]
        assert command[:3] == ["python", "-m", module]
        assert command[3] == "scenarios/paper.yaml"
        assert flag(command, "--connect") == ["tcp/router:7447"] and flag(command, "--mode") == ["client"]
        assert flag(command, "--viewer") == [f"rerun+http://viewer:{grpc}/proxy"]
        assert flag(command, "--run-id") == ["paper-compose"] and flag(command, "--out") == ["/runs"]
        assert flag(command, "--key-file") == ["/keys/run.key"]
        assert [v for v in svc[role]["volumes"] if "keys" in v] == [f"keys-{role}:/keys:ro"]
        assert svc["collect"]["volumes"][0] in svc[role]["volumes"]
        assert svc[role]["depends_on"]["key"]["condition"] == "service_completed_successfully"
    assert not any("keys" in v for name in ("router", "viewer", "collect", "clear")
                   for v in svc[name].get("volumes", []))
    # Unprivileged: every service runs as the image's user, but `clear`, which only hands ./runs/compose to it.
    assert [name for name, s in svc.items() if "user" in s] == ["clear"] and svc["clear"]["user"] == "root"
    assert flag(svc["clear"]["command"], "--owner") == ["delaylab"]
    assert set(svc["collect"]["depends_on"]) == set(NODES)
    dockerfile = (REPO / "Dockerfile").read_text()
    assert "FROM python:3.11-slim" in dockerfile and "RUN pip install --no-deps . && pip check" in dockerfile
    # The dependencies' layer comes before any source is copied, at the constraints' versions.
    assert dockerfile.index("-c constraints.txt") < dockerfile.index("COPY delaylab")
    # The user is made and taken before the kernels are compiled, so that their cache is in its home.
    assert "useradd --create-home --uid 10001 delaylab" in dockerfile
    assert dockerfile.index("\nUSER delaylab\n") < dockerfile.index("RUN delaylab warm")


@pytest.mark.usefixtures("realtime_kernels")
def test_compose_commands_run_on_loopback(tmp_path):
    svc = services()
    router, grpc, web = free_port(), free_port(), free_port()
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        pytest.skip("no rerun binary")
    mapping = {"tcp/0.0.0.0:7447": f"tcp/127.0.0.1:{router}", "tcp/router:7447": f"tcp/127.0.0.1:{router}",
               "rerun+http://viewer:9876/proxy": f"rerun+http://127.0.0.1:{grpc}/proxy", "/runs": str(tmp_path),
               "/keys": str(tmp_path / "keys"), "python": sys.executable, "rerun": rerun,
               "delaylab": pwd.getpwuid(os.getuid()).pw_name}  # the image's user: here, whoever runs the test

    def local(name: str) -> list[str]:
        # Each node's /keys is its own volume, written by `key` into its folder of /keys.
        own = {"/keys/run.key": str(tmp_path / "keys" / name / "run.key")} if name in NODES else {}
        command = [own.get(word, mapping.get(word, word)) for word in svc[name]["command"]]
        if name == "viewer":
            command[command.index("--port") + 1] = str(grpc)
            command[command.index("--web-viewer-port") + 1] = str(web)
        if "scenarios/paper.yaml" in command:
            # 3 s: a start-up stall of a loaded machine (~0.2-0.45 s in safe mode) is over 5 % of it
            command += ["--set=duration_s=3", "--set=metrics.transient_s=1", "--set=metrics.max_safe_fraction=0.2"]
        return command

    def start(name: str) -> subprocess.Popen:
        return subprocess.Popen(local(name), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)

    (tmp_path / "robot.json").write_text("{}")  # a previous run's file, which `clear` must remove
    assert subprocess.run(local("clear"), cwd=REPO, timeout=60).returncode == 0
    assert not (tmp_path / "robot.json").exists()
    assert subprocess.run(local("key"), cwd=REPO, timeout=60, capture_output=True).returncode == 0
    for role in NODES:  # its own derived keys, never the master
        held = json.loads((tmp_path / "keys" / role / "run.key").read_text())
        assert "master" not in held and held["keys"] and oct((tmp_path / "keys" / role).stat().st_mode)[-3:] == "700"
    background = [start("router"), start("viewer")]
    try:
        nodes = {role: start(role) for role in NODES}
        errors = {role: p.communicate(timeout=90)[1] for role, p in nodes.items()}
        for role, p in nodes.items():
            assert p.returncode == 0, f"{role}: {errors[role][-2000:]}"
        collect = subprocess.run(local("collect"), cwd=REPO, capture_output=True, text=True, timeout=60)
        assert collect.returncode == 0, collect.stdout + collect.stderr
        deadline = time.monotonic() + 10
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as page:
                    assert page.status == 200
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
    finally:
        for p in background:  # the whole group: `rerun` is a Python wrapper around the viewer binary
            os.killpg(p.pid, signal.SIGTERM)
        for p in background:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["partial"] is False and m["verdict"] == "ok" and m["robot"]["watchdog_safe_s"] < 0.3
    assert (tmp_path / "recording.rrd").exists()
    for role in NODES:
        status = json.loads((tmp_path / f"{role}.json").read_text())
        assert status["completed"] is True and status["connect"] == [f"tcp/127.0.0.1:{router}"]
