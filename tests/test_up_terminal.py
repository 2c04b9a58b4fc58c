"""What `delaylab up` shows a user while it runs: a progress line on a terminal, none under --quiet, logs
that do not cry wolf at a normal end, and counters in words."""

import io
import json
import os
import pty
import re
import select
import subprocess
import sys
from pathlib import Path

import pytest

from delaylab.results.summary import channel_table, overruns_text
from delaylab.runners.progress import CLEAR, ProgressLine, progress_text

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"


class Terminal(io.StringIO):
    def __init__(self, tty=True):
        super().__init__()
        self.tty = tty
        self.buffer = self

    def isatty(self):
        return self.tty

    def write(self, s):
        return super().write(s.decode() if isinstance(s, bytes) else s)


def counts(folder: Path, stem: str, **fields) -> None:
    """A running process's files: its status, and its checkpoint."""
    (folder / f"{stem}.json").write_text("{}")
    (folder / f"{stem}.counts.json").write_text(json.dumps(fields))


def test_the_line_reads_the_checkpoints_of_every_incarnation(tmp_path):
    assert progress_text([], [], [], 60) == "up: waiting for the robot's first step"
    counts(tmp_path, "robot", progress={"t": 12.345, "steps": 12345, "overruns": 3, "safe": True},
           drops={"auth": 2})
    counts(tmp_path, "cloud", published={"torque_raw": 9000}, drops={})
    counts(tmp_path, "cloud-1", published={"torque_raw": 3000}, drops={"stale": 1})  # a restarted cloud
    # A shim that has closed: its checkpoint is gone, its traffic is in its status file.
    (tmp_path / "shim.json").write_text(json.dumps({"traffic": {"published": {"joint_state": 5},
                                                                "drops": {"replay": 4}}}))
    line = ProgressLine(tmp_path, 60, quiet=False, stream=Terminal())
    from delaylab.runners.progress import read_counts

    text = progress_text(read_counts(tmp_path, "robot"), read_counts(tmp_path, "cloud"),
                         read_counts(tmp_path, "shim"), 60)
    assert text == ("up: t 12.3 / 60 s | robot 12345 steps, 3 overruns, safe mode ON | cloud 12000 ticks | "
                    "frames dropped 7")
    assert line.enabled


def test_at_most_once_a_second_cleared_for_other_lines_and_only_on_a_terminal(tmp_path):
    counts(tmp_path, "robot", progress={"t": 1.0, "steps": 1000, "overruns": 0, "safe": False})
    now = [0.0]
    term = Terminal()
    line = ProgressLine(tmp_path, 10, quiet=False, stream=term, clock=lambda: now[0])
    line.update()
    assert term.getvalue() == ""  # not before the first second
    now[0] = 1.0
    line.update()
    line.update()  # the same second: not again
    assert term.getvalue().count(CLEAR + "up: t 1.0 / 10 s") == 1
    line.write(b"INFO shim: something\n")
    assert term.getvalue().endswith("frames dropped 0" + CLEAR + "INFO shim: something\n")
    line.close()
    for quiet, tty in ((True, True), (False, False)):
        other = Terminal(tty)
        off = ProgressLine(tmp_path, 10, quiet=quiet, stream=other, clock=lambda: 5.0)
        off.update()
        assert not off.enabled and other.getvalue() == ""


def test_counters_read_as_a_table_and_overruns_are_explained():
    stats = {"measurement": {"sent": 10000, "delivered": 9990, "lost": 10, "duplicated": 0, "reordered": 5,
                             "in_flight": 0, "delay": {"mean": 0.2501, "p99": 0.4949}}}
    lines = channel_table(stats).splitlines()
    assert lines[0].split() == ["channel", "sent", "delivered", "lost", "duplicated", "reordered", "in", "flight",
                                "delay", "mean", "p99"]
    assert lines[1].split() == ["measurement", "10000", "9990", "10", "0", "5", "0", "250", "ms", "495", "ms"]
    text = overruns_text(1051, 25000, 0.001, "step", "the steps after it ran at once to catch up")
    assert text.startswith("1051 overruns (4.20% of 25000 steps started over one period, 1 ms, late;")
    assert "over about 1 % it is too loaded" in text


def read_all(fd: int, proc: subprocess.Popen, timeout: float) -> str:
    out = b""
    while True:
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            break
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # the child closed its end
            break
        if not chunk:
            break
        out += chunk
    proc.wait(timeout=30)
    return out.decode(errors="replace")


@pytest.mark.usefixtures("realtime_kernels")
def test_up_on_a_terminal_shows_progress_and_ends_without_warnings(tmp_path):
    """A 3 s run with stderr on a pseudo-terminal, as a user at a shell sees it."""
    out = tmp_path / "rt"
    primary, secondary = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "delaylab", "up", str(PAPER), "--out", str(out),
                             "--no-recording", "--set=duration_s=3", "--set=metrics.transient_s=1"],
                            stdin=subprocess.DEVNULL, stdout=secondary, stderr=secondary)
    os.close(secondary)
    try:
        text = read_all(primary, proc, timeout=120)
    finally:
        os.close(primary)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (0, 1), text[-3000:]  # 1: a loaded machine's run may be judged unsafe
    assert re.search(r"up: t \d+\.\d / 3 s \| robot \d+ steps, \d+ overruns, safe mode (ON|off) \| cloud \d+ ticks",
                     text), text[-3000:]
    assert "went away" not in text and "left at the end of the run" in text
    assert re.search(r"robot done: 3000 of 3000 steps; \d+ overruns \([\d.]+% of 3000 steps", text), text[-3000:]
    assert re.search(r"channel\s+sent\s+delivered\s+lost", text) and "{'" not in text
