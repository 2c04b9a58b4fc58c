"""`delaylab up`'s progress line: where the run is, read from the processes' checkpoints, on a terminal only.

The processes write their counts every 0.1 s (``STEM.counts.json``, runtime/process.py); the line is redrawn
from them at most once a second, and cleared before any other line reaches the terminal, so that the
processes' log lines never land in the middle of it.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

CLEAR = "\r\033[K"


def read_counts(folder: Path, role: str) -> list[dict]:
    """The latest counts of every incarnation of ``role`` in ``folder``: its checkpoint while it runs, the
    traffic in its status file once it has closed (and removed the checkpoint)."""
    found = []
    for status in sorted(folder.glob(f"{role}*.json")):
        if status.name.endswith(".counts.json"):
            continue
        for path, key in ((status.with_name(f"{status.stem}.counts.json"), None), (status, "traffic")):
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):  # not there (yet, or any more), or being written
                continue
            if key is None or key in data:
                found.append(data if key is None else data[key])
                break
    return found


def progress_text(robot: list[dict], cloud: list[dict], shim: list[dict], duration_s: float) -> str:
    """One line: the robot's time, steps, overruns and safe mode; the cloud's ticks; the frames dropped."""
    live = next((c["progress"] for c in reversed(robot) if "progress" in c), None)
    if live is None:
        return "up: waiting for the robot's first step"
    ticks = sum(c.get("published", {}).get("torque_raw", 0) for c in cloud)
    drops = sum(sum(c.get("drops", {}).values()) for c in (*robot, *cloud, *shim))
    return (f"up: t {live['t']:.1f} / {duration_s:g} s | robot {live['steps']} steps, {live['overruns']} overruns, "
            f"safe mode {'ON' if live['safe'] else 'off'} | cloud {ticks} ticks | frames dropped {drops}")


class ProgressLine:
    """The line on ``stream``, when it is a terminal and the run is not quiet; a no-op otherwise."""

    def __init__(self, folder: Path, duration_s: float, *, quiet: bool, stream=None, interval_s: float = 1.0,
                 clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet and self.stream.isatty()
        self.folder, self.duration_s, self.interval_s, self.clock = folder, duration_s, interval_s, clock
        self._lock = threading.Lock()
        self._shown = False
        self._next = clock() + interval_s

    def update(self) -> None:
        """Redraw the line, if a second has passed since the last time."""
        if not self.enabled or self.clock() < self._next:
            return
        self._next = self.clock() + self.interval_s
        f = self.folder
        text = progress_text(read_counts(f, "robot"), read_counts(f, "cloud"), read_counts(f, "shim"),
                             self.duration_s)
        with self._lock:
            self.stream.write(CLEAR + text)
            self.stream.flush()
            self._shown = True

    def write(self, line: bytes) -> None:
        """A line of a process's output, written under the progress line (which is redrawn at its next update)."""
        with self._lock:
            if self._shown:
                self.stream.write(CLEAR)
                self.stream.flush()
                self._shown = False
            self.stream.buffer.write(line)
            self.stream.flush()

    def close(self) -> None:
        """Clear the line for good."""
        with self._lock:
            if self._shown:
                self.stream.write(CLEAR)
                self.stream.flush()
            self._shown = False
            self.enabled = False
