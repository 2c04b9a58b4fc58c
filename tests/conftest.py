import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture
def paper_yaml(root) -> Path:
    return root / "scenarios" / "paper.yaml"


@pytest.fixture(scope="session")
def realtime_kernels():
    """Every kernel the real-time tests' processes call, compiled or loaded from numba's cache, once.

    On a fresh machine the first process that needs a kernel compiles it; a real-time test's three processes
    would spend their start-up doing so at once, and the test would time out or judge a run whose first
    seconds were stalls.  `delaylab up` warms the same way before going live (Process.warm_up); this does it
    once for the session, for the tests that start processes (they ask for this fixture).
    """
    import numpy as np

    from delaylab import scenario
    from delaylab.results.divergence import diverged, first_diverged_rows
    from delaylab.scenario import build

    for name in ("paper.yaml", "fleet4.yaml", "panda.yaml"):
        sc = scenario.load(ROOT / "scenarios" / name)
        for member in scenario.fleet_members(sc) if sc.fleet else [sc]:
            build.warm_up(member)
    diverged(np.zeros(1), 1.0)
    first_diverged_rows(np.zeros((2, 2)), 0, 2, 1.0)  # collect's
