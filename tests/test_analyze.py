"""`delaylab analyze` margins against lockstep simulation: stable just below the margin, unstable just above."""

import math

import numpy as np
import pytest

from delaylab import scenario
from delaylab.cli import main
from delaylab.runners import lockstep
from delaylab.studies import analyze

# The robot barely driven (Ku ~ 0) and no predictor in the loop: only the shadow's own loop is tested.
QUIET = ["duration_s=20", "metrics.transient_s=10", "predictor={kind: delayed_output}", "controller.Kc=0",
         "controller.Kd=1e-6"]


def shadow_error(paper_yaml, delay, K_prime):
    sc = scenario.load(paper_yaml, [*QUIET, f"network.measurement.delay={{kind: constant, value: {delay}}}",
                                    f"shadows=[{{kind: high_gain, name: hg, K_prime: {K_prime}}}]"])
    r = lockstep.run(sc)
    e = r.timeseries["q"] - r.timeseries["q_hat_hg"]
    tail = e[r.timeseries["t"] > 15]
    return np.inf if not np.isfinite(tail).all() else float(np.abs(tail).max())


@pytest.mark.slow
def test_high_gain_margin_matches_simulation(paper_yaml):
    sc = scenario.load(paper_yaml, [*QUIET, "shadows=[{kind: high_gain, name: hg, K_prime: 5}]"])
    [row] = next(p for p in analyze.analyze(sc)["predictors"] if p["name"] == "hg")["margins"]
    h = row["delay_margin_s"]
    assert h == pytest.approx(math.pi / 10)
    below, above = shadow_error(paper_yaml, round(0.85 * h, 3), 5), shadow_error(paper_yaml, round(1.2 * h, 3), 5)
    assert below < 0.05
    assert above > 20 * below


def test_pid_margin_of_the_paper_gains(paper_yaml):
    a = analyze.analyze(scenario.load(paper_yaml))
    pid = a["predictors"][0]
    assert pid["margins"][0]["delay_margin_s"] == pytest.approx(0.0613, abs=5e-4)
    assert a["theorem1"]["delta"] == pytest.approx((0.5, 19.0))


def test_analyze_cli(paper_yaml, tmp_path, capsys):
    out = tmp_path / "a.json"
    assert main(["analyze", str(paper_yaml), "--json", str(out)]) == 0
    assert "61.3 ms" in capsys.readouterr().out and out.stat().st_size > 100
