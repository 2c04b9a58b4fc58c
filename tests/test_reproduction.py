"""The report re-measured: a change that flips a per-seed outcome of a claim fails here.

`delaylab report --quick` runs the first seeds at full length, so its per-seed outcomes must equal the
committed full report's for those seeds (docs/claims.json is the reference it is compared with); its own
verdicts, cross-check and page must follow from what it measured.  The verdict rules are checked on
hand-made outcomes.
"""

import itertools
import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from delaylab.cli import main
from delaylab.studies import report

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
ROW = re.compile(r"^\| \*\*(C\d)\*\* .* \| \*\*(.+?)\*\* \|$")


@pytest.fixture(scope="module")
def committed() -> dict:
    return json.loads((DOCS / "claims.json").read_text())


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    args = SimpleNamespace(scenarios=str(ROOT / "scenarios" / "paper"), out=str(out), seeds=10, quick=True, jobs=0)
    assert report.main(args) == 0
    return out, json.loads((out / "claims.json").read_text()), (out / "REPRODUCTION.md").read_text()


def md_verdicts(text: str) -> dict:
    return {m.group(1): m.group(2) for line in text.splitlines() if (m := ROW.match(line))}


def test_verdict_is_the_majority_rule_on_hand_made_outcomes():
    for n in range(7):
        for holds in itertools.product([False, True], repeat=n):
            want = "reproduced" if n and 5 * sum(holds) >= 4 * n else "not reproduced"  # at least 80 % of the seeds
            assert report.verdict(list(holds)) == want, holds
    assert report.verdict([True] * 8 + [False] * 2) == "reproduced"
    assert report.verdict([True] * 7 + [False] * 3) == "not reproduced"


def test_overall_is_the_common_verdict_or_names_where_a_claim_holds():
    yes, no = {"verdict": "reproduced"}, {"verdict": "not reproduced"}
    assert report.overall({"a": yes, "b": yes}) == "reproduced"
    assert report.overall({"a": no, "b": no}) == "not reproduced"
    assert report.overall({"a": yes, "b": no, "c": yes}) == \
        "depends on the delay process: reproduced under a, c; not under b"


@pytest.mark.slow
def test_quick_run_remeasures_the_committed_per_seed_outcomes(quick, committed):
    _, q, _ = quick
    assert not committed["quick"] and committed["seeds"] >= 10  # the reference is a full report
    assert q["quick"] and q["seeds"] == report.QUICK_SEEDS and q["processes"] == committed["processes"]
    assert set(q["claims"]) == set(report.CLAIMS)
    for cid, claim in q["claims"].items():
        for proc, v in claim["per_process"].items():
            want = committed["claims"][cid]["per_process"][proc]["holds"][: q["seeds"]]
            assert v["holds"] == want, (cid, proc, v["measured"])


@pytest.mark.slow
def test_quick_verdicts_follow_from_its_outcomes(quick):
    _, q, _ = quick
    for cid, claim in q["claims"].items():
        per = claim["per_process"]
        assert set(per) == set(q["processes"])
        for proc, v in per.items():
            assert len(v["holds"]) == v["seeds"] == q["seeds"] and v["seeds_holding"] == sum(v["holds"])
            assert v["verdict"] == report.verdict(v["holds"]), (cid, proc)
        assert claim["verdict"] == report.overall(per), cid


@pytest.mark.slow
def test_quick_markdown_states_the_quick_verdicts_and_shows_its_figures(quick):
    out, q, text = quick
    assert md_verdicts(text) == {cid: c["verdict"] for cid, c in q["claims"].items()}
    names = re.findall(r"\(figures/([^)]+\.png)\)", text)
    assert len(names) == 2 * 7 + 1
    for name in names:
        png = (out / "figures" / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


@pytest.mark.slow
def test_quick_margin_cross_check(quick, committed):
    _, q, text = quick
    cross = q["crosscheck"]
    for label in ("pid_alone", "pid_loop"):
        assert cross[f"{label}@0.8"]["stable"] and not cross[f"{label}@1.3"]["stable"]
        assert cross[f"{label}@1.3"]["diverged_at_s"] is not None
    assert {k: v["stable"] for k, v in cross.items()} == {k: v["stable"] for k, v in committed["crosscheck"].items()}
    assert q["conclusions"]["margins_separate_runs"]
    assert "Each margin separates the stable from the unstable runs as predicted." in text


@pytest.mark.slow
def test_quick_page_words_the_conclusions_it_measured(quick):
    _, q, text = quick
    c = q["conclusions"]
    assert ("No K helps" in text) == (c["pid_K_tolerating_tau0"] is None)
    assert ("C5's instability is not a delay effect" in text) == c["hg_loop_run_unstable_without_delay"]
    own = [v for v in c["pid_shadow_divergence_own"].values() if v is not None]
    assert ("its divergence is its own, not the loop's" in text) == (bool(own) and all(own))
    assert ("so comparisons across experiments are paired" in text) == all(c["delays_paired"].values())
    assert ("which Theorem 1's conditions (28)-(31) accept" in text) == (not c["theorem1_failing"])


def test_bad_input_exits_2(tmp_path):
    assert main(["report", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 2
    assert main(["report", str(ROOT / "scenarios" / "paper"), "--out", str(tmp_path / "out"), "--seeds", "0"]) == 2
