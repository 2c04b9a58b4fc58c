"""The one-time compile a user meets: per shipped scenario, in a fresh numba cache folder.

    python benchmarks/compile_cost.py [SCENARIO ...]     # default: every scenario under scenarios/

For each scenario, in its own empty cache folder, three processes one after the other:

* ``run cold``: ``delaylab run SCENARIO --no-recording``, the first run: compiles what the compiled engine (or
  the python engine, for a scenario that needs it) calls, then runs;
* ``then warm``: ``delaylab warm SCENARIO`` on that cache: what ``delaylab up`` and the python engine add
  (the real-time processes' kernels);
* ``run again``: the same run with everything cached.

Each line gives the wall time and the peak resident memory of the process (wait4's rusage), measured side by
side in one invocation.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measure(cmd: list[str], env: dict) -> tuple[float, float, int]:
    """(wall seconds, peak RSS in MB, exit code) of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    return time.perf_counter() - t0, usage.ru_maxrss / 1024, os.waitstatus_to_exitcode(status)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="scenario files (default: every one under scenarios/)")
    args = ap.parse_args()
    paths = [Path(p) for p in args.scenarios] or sorted((ROOT / "scenarios").rglob("*.yaml"))
    exe = [sys.executable, "-m", "delaylab"]
    print(f"{'scenario':34} {'run cold':>16} {'then warm':>16} {'run again':>16}")
    for path in paths:
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            env.pop("NUMBA_DISABLE_JIT", None)
            run = [*exe, "run", str(path), "--no-recording", "--quiet", "--out", out]
            cells = [measure(run, env), measure([*exe, "warm", str(path)], env), measure(run, env)]
        name = str(path.resolve().relative_to(ROOT)) if path.resolve().is_relative_to(ROOT) else str(path)
        print(f"{name:34} " + " ".join(f"{s:6.1f} s {mb:5.0f} MB" + ("!" if code not in (0, 1) else " ")
                                       for s, mb, code in cells), flush=True)
    print("(! : the process exited with an error)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
