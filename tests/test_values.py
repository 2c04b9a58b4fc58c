"""Values typed on the command line read as the user means them (YAML 1.2's core schema), and a bad one
refused with exit 2 naming the field or the grid axis."""

import pytest

from delaylab.cli import main
from delaylab.scenario import ScenarioError, parse_override
from delaylab.scenario.values import read_value
from delaylab.studies.sweep import parse_grid

SHORT = ["--set", "duration_s=1", "--set", "metrics.transient_s=0.5"]


@pytest.mark.parametrize("typed,value", [
    ("4:6", "4:6"),  # YAML 1.1: the base-60 integer 246
    ("on", "on"), ("yes", "yes"), ("off", "off"),  # YAML 1.1: booleans
    ("true", True), ("False", False),
    ("0x10", 16), ("0o10", 8), ("010", 10),  # YAML 1.1: octal 8
    ("1e3", 1000.0), ("-2.5e-3", -0.0025), (".5", 0.5), ("-.inf", float("-inf")),  # YAML 1.1: "1e3" a string
    ("7", 7), ("null", None), ("2026-01-01", "2026-01-01"),
    ("[4, 6]", [4, 6]), ("{kind: constant, value: 0.03}", {"kind": "constant", "value": 0.03}),
])
def test_a_set_value_is_read_as_yaml_1_2(typed, value):
    assert parse_override(f"a.b={typed}") == (["a", "b"], value)
    assert read_value(typed) == value and type(read_value(typed)) is type(value)


def test_a_value_that_does_not_parse_names_the_field_without_a_traceback():
    with pytest.raises(ScenarioError) as err:
        parse_override("predictor.Ka=[1, 2")
    text = str(err.value)
    assert text.startswith("--set predictor.Ka: '[1, 2' is not a YAML value") and "<unicode string>" not in text


@pytest.mark.parametrize("typed,values", [
    ("predictor.alpha=4,6", [4, 6]),
    ("predictor.alpha=[4,6]", [4, 6]),
    ("predictor.alpha=[4, 6.5, 1e1]", [4, 6.5, 10.0]),
    ("predictor.alpha=4:6", ["4:6"]),
    ("net.delay=[{kind: constant, value: 0.03}, {kind: constant, value: 0.06}]",
     [{"kind": "constant", "value": 0.03}, {"kind": "constant", "value": 0.06}]),
])
def test_grid_values_as_a_list_or_bracketed(typed, values):
    assert parse_grid([typed]) == [(typed.split("=")[0], values)]


def test_a_grid_that_does_not_parse_names_the_axis():
    with pytest.raises(ScenarioError, match=r"^--grid predictor\.alpha: '\[4,6' is not a list of YAML values"):
        parse_grid(["predictor.alpha=[4,6"])


def test_run_with_a_base_60_looking_value_is_exit_2_naming_the_field(paper_yaml, tmp_path, capsys):
    assert main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", *SHORT,
                 "--set", "predictor.alpha=4:6"]) == 2
    err = capsys.readouterr().err
    assert "predictor.alpha" in err and "4:6" in err and "Traceback" not in err


@pytest.mark.parametrize("grid", ["predictor.alpha=4:6", "predictor.alpha=[4,6"])
def test_a_sweep_with_a_bad_grid_value_is_exit_2_before_any_run(paper_yaml, tmp_path, capsys, grid):
    out = tmp_path / "sweep"
    assert main(["sweep", str(paper_yaml), *SHORT, "--grid", grid, "--out", str(out), "--metrics", ""]) == 2
    err = capsys.readouterr().err
    assert "predictor.alpha" in err and "Traceback" not in err
    assert not (out / "results.jsonl").exists()


def test_a_sweep_takes_a_bracketed_grid(paper_yaml, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", str(paper_yaml), *SHORT, "--grid", "predictor.alpha=[4,6]", "--out", str(out),
                 "--metrics", "", "--jobs", "1"]) == 0
    assert (out / "results.csv").read_text().count("\n") == 3  # a header and two runs


def test_a_yaml_error_in_a_file_names_the_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: mine\nseed: [1,\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "out"), "--no-recording"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3:1: not valid YAML: " in err and "<unicode string>" not in err, err
