"""numba's cache of the kernels survives a new checkout: keyed by the kernels' source, not by where it lies."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from delaylab.core import kernels

pytestmark = pytest.mark.skipif(not kernels.compiled(), reason=kernels.MISSING or "NUMBA_DISABLE_JIT is set")

# Compiles two small kernels (or loads them) and prints numba's own counters and the cache folder.
PROBE = """
import json, numpy as np
from cloud_node.predictors.tick import measurements_resume
from robot_node.environment import sine_force
from delaylab.core import kernels
measurements_resume(0.0, 1.0, 0.5)
sine_force(np.zeros(2), 1.0, np.zeros(2))
stats = [f.stats for f in (measurements_resume, sine_force)]
print(json.dumps({"hits": sum(sum(s.cache_hits.values()) for s in stats),
                  "misses": sum(sum(s.cache_misses.values()) for s in stats),
                  "stamp": kernels.source_stamp(), "dir": kernels.cache_dir()}))
"""


def _checkout(root, dest):
    for name in ("delaylab", "cloud_node", "robot_node"):
        shutil.copytree(root / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _probe(where, cache):
    env = {**os.environ, "PYTHONPATH": str(where), "NUMBA_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=where, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_checkout_in_another_folder_compiles_nothing(root, tmp_path):
    first = _checkout(root, tmp_path / "one")
    second = _checkout(root, tmp_path / "elsewhere" / "two")
    cache = tmp_path / "cache"
    cold = _probe(first, cache)
    assert cold["misses"] == 2 and cold["hits"] == 0
    warm = _probe(second, cache)
    assert warm["stamp"] == cold["stamp"] and warm["dir"] == cold["dir"]
    assert warm["misses"] == 0 and warm["hits"] == 2  # numba's counters: both loaded, neither compiled


def test_the_stamp_covers_the_kernel_modules_only(root, tmp_path):
    tree = _checkout(root, tmp_path / "tree")
    cache = tmp_path / "cache"
    before = _probe(tree, cache)["stamp"]
    clock = tree / "delaylab" / "runtime" / "clock.py"  # no kernel in it
    clock.write_text(clock.read_text() + "\n# an edit outside the kernels\n")
    assert _probe(tree, cache)["stamp"] == before
    pid = tree / "cloud_node" / "predictors" / "pid.py"
    pid.write_text(pid.read_text() + "\n# an edit to a kernel module\n")
    after = _probe(tree, cache)
    assert after["stamp"] != before
    assert after["misses"] == 2  # a new stamp, a new folder: compiled again


UNITS_COMPILED = """
import json, sys
from delaylab import scenario
from delaylab.runners import lockstep
from delaylab.runners import rollout
sc = scenario.load(sys.argv[1], ["duration_s=0.05", "metrics.transient_s=0", "expectations={}"])
res = lockstep.run(sc)


def states(t):
    # the unit states among the numba types of the compiled loop's arguments
    cls = getattr(t, "instance_class", None)
    here = {cls.__module__} if cls is not None and cls.__name__ == "State" else set()
    return here.union(*(states(e) for e in (t if isinstance(t, tuple) else getattr(t, "types", ()))))


print(json.dumps({"engine": res.metrics["engine"], "units": sorted(type(u).__module__ for u in res.cloud.units),
                  "loop": [sorted(states(s)) for s in rollout.run_all.signatures]}))
"""


def _units_run(paper_yaml, env=None):
    out = subprocess.run([sys.executable, "-c", UNITS_COMPILED, str(paper_yaml)], capture_output=True, text=True,
                         timeout=1800, env=env)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["engine"] == "compiled"
    return got


def test_a_scenario_compiles_its_loop_for_the_predictor_kinds_it_names(paper_yaml):
    # paper.yaml: a PID predictor in the loop and a high-gain shadow.
    got = _units_run(paper_yaml)
    assert got["units"] == ["cloud_node.predictors.high_gain", "cloud_node.predictors.pid"]
    # The compiled loop's one signature: the tuple of those two units' states, and no other unit's.
    assert got["loop"] == [["cloud_node.predictors.high_gain", "cloud_node.predictors.pid"]]


@pytest.mark.slow
def test_in_a_fresh_cache_a_scenario_compiles_no_other_kinds_code(paper_yaml, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    env.pop("NUMBA_DISABLE_JIT", None)
    _units_run(paper_yaml, env)
    written = {p.name.split(".")[0] for p in tmp_path.rglob("*.nbi") if p.parent.name == "predictors"}
    assert {"pid", "high_gain", "tick"} <= written  # the units' kernels, numba's cache index of each
    assert not written & {"delayed", "smith", "kalman"}


ANNOUNCED = """
import numpy as np
from delaylab.core import kernels
kernels.announce_compiles()
from robot_node.environment import sine_force
sine_force(np.zeros(2), 1.0, np.zeros(2))
"""


def test_a_compile_says_so_once_and_a_cached_run_says_nothing(root, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)

    def stderr():
        out = subprocess.run([sys.executable, "-c", ANNOUNCED], cwd=root, env=env, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, out.stderr
        return out.stderr

    first = stderr().splitlines()
    assert len(first) == 2, first
    assert first[0].startswith("delaylab: compiling the simulation kernels") and str(tmp_path / "cache") in first[0]
    assert "compiling sine_force ..." in first[1] and first[1].endswith(" s")
    assert stderr() == ""


@pytest.mark.slow
def test_warm_compiles_what_a_run_and_the_python_engine_call(root, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)

    def delaylab(*args):
        out = subprocess.run([sys.executable, "-m", "delaylab", *args], cwd=root, env=env, capture_output=True,
                             text=True, timeout=1800)
        assert out.returncode == 0, out.stderr
        return out

    warm = delaylab("warm", "scenarios/paper.yaml")
    assert "delaylab: compiling the simulation kernels" in warm.stderr and "scenarios/paper.yaml: ready" in warm.stdout
    for engine in ("compiled", "python"):
        run = delaylab("run", "scenarios/paper.yaml", "--no-recording", "--out", str(tmp_path / engine),
                       "--set", "duration_s=21", f"--set=lockstep.engine={engine}")
        assert "compiling" not in run.stderr, run.stderr  # everything came from the cache
