"""`delaylab analyze` margins against lockstep simulation: stable just below the margin, unstable just above."""

import json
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
    text = capsys.readouterr().out
    assert "margin     61.34 ms  crossover 13.57 rad/s" in text and out.stat().st_size > 100
    assert "feasible delta (10, 18.95)" in text  # 4 significant digits
    assert "?: (32) and (62) ask K0 > ||N_d||_inf + ||dN_d/dt||_inf" in text
    assert text.rstrip().endswith("verdict: delay margin 42.52 ms (pid, with controller (56), mode 1/m = 26.63) < "
                                  "the scenario's bound 0.5 s: not guaranteed stable (a delay held above the margin "
                                  "diverges: docs/FINDINGS.md)")
    assert json.loads(out.read_text())["verdict"].startswith("delay margin 42.52 ms")


def test_analyze_names_what_it_cannot_analyse_and_says_when_the_bound_is_covered(paper_yaml, capsys):
    assert main(["analyze", str(paper_yaml), "--set", "predictor={kind: kalman}", "--set",
                 "shadows=[{kind: smith}, {kind: high_gain, name: hg}]"]) == 0
    text = capsys.readouterr().out
    assert "kalman           kalman          in loop  not analysed: its gain is the Kalman filter's" in text
    assert "smith            smith           shadow   not analysed: it feeds no delayed error back" in text
    assert "hg               high_gain       shadow   K' = 3" in text
    assert text.rstrip().endswith("verdict: none: the in-loop predictor kalman (kalman) is not analysed (above)")
    assert main(["analyze", str(paper_yaml), "--set", "network.measurement.delay={kind: constant, value: 0.01}"]) == 0
    assert capsys.readouterr().out.rstrip().endswith(
        ">= the scenario's bound 0.01 s: stable for every constant delay up to it (linearised)")
