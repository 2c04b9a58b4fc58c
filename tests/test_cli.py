"""The command line: help on every command and option, the version, exit codes, and bad input refused with exit 2
and a message naming what the user typed."""

import argparse
import re

import pytest

from delaylab import cli
from delaylab.cli import main

SHORT = ["--set", "duration_s=1", "--set", "metrics.transient_s=0.5"]


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = cli._parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_command_is_in_the_table_and_has_a_description():
    assert set(subcommands()) == set(cli.COMMANDS)
    for name, parser in subcommands().items():
        assert parser.description and parser.description.endswith("."), name


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_option_has_help_with_its_default(name):
    parser = subcommands()[name]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{name} {action.dest}: no help"
        takes_value = action.option_strings and action.nargs != 0
        if takes_value:
            # Every option with a value says what happens without it (or that it is required).
            assert re.search(r"default|required", action.help), f"{name} {action.option_strings[0]}: {action.help}"


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_help_prints_the_exit_codes(name, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([name, "--help"])
    assert exit_.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "exit codes: 0" in out and "2 bad input" in out and "130 interrupted (Ctrl-C)" in out
    listed = [int(c) for c in re.findall(r"(?:exit codes: |, )(\d+) ", out[out.index("exit codes:"):])]
    # 1 only where the command can fail a run or a run can fail it.
    assert listed == ([0, 1, 2, 130] if name in ("run", "up", "benchmark") else [0, 2, 130]), listed


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert re.fullmatch(r"delaylab \S+\n", capsys.readouterr().out)


# ---------------------------------------------------------------- bad input: exit 2, named as the user typed it


@pytest.mark.parametrize("seeds", ["0", "-1"])
def test_sweep_needs_a_seed(paper_yaml, tmp_path, capsys, seeds):
    assert main(["sweep", str(paper_yaml), "--grid", "predictor.alpha=4,6", "--seeds", seeds,
                 "--out", str(tmp_path), "--no-progress"]) == 2
    assert f"--seeds: at least 1, got {seeds}" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_sweep_refuses_negative_jobs(paper_yaml, tmp_path, capsys):
    assert main(["sweep", str(paper_yaml), "--grid", "predictor.alpha=4,6", "--jobs", "-1",
                 "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--jobs: at least 0" in capsys.readouterr().err


def test_sweep_refuses_a_misspelt_metric(paper_yaml, tmp_path, capsys):
    assert main(["sweep", str(paper_yaml), *SHORT, "--grid", "predictor.alpha=4,6", "--metrics", "prediction_rsm",
                 "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--metrics: no metric 'prediction_rsm'" in err and "did you mean prediction_rms" in err


def test_sweep_without_metrics_says_it_drew_nothing(paper_yaml, tmp_path, capsys):
    assert main(["sweep", str(paper_yaml), *SHORT, "--grid", "predictor.alpha=4", "--metrics", "",
                 "--out", str(tmp_path), "--no-progress"]) == 0
    assert "no figures" in capsys.readouterr().out and not list(tmp_path.glob("*.png"))


@pytest.mark.parametrize("args,needle", [
    (["--dof", "0"], "--dof: must be a whole number >= 1, got 0"),
    (["--dof", "3", "--mass", "-1"], "--mass: must be a finite number > 0 [kg], got -1.0"),
    (["--dof", "3", "--mass", "0"], "--mass: must be a finite number > 0 [kg], got 0.0"),
    (["--dof", "3", "--link-length", "0"], "--link-length: must be a finite number > 0 [m], got 0.0"),
    (["--dof", "3", "--link-length", "-0.3"], "--link-length: must be a finite number > 0 [m], got -0.3"),
    (["--dof", "3", "--mass", "nan"], "--mass: must be a finite number > 0 [kg], got nan"),
])
def test_chain_refuses_a_model_mujoco_would_not_load(tmp_path, capsys, args, needle):
    out = tmp_path / "chain.xml"
    assert main(["chain", *args, "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_chain_writes_a_good_model(tmp_path):
    out = tmp_path / "chain.xml"
    assert main(["chain", "--dof", "2", "--mass", "0.7", "--link-length", "0.25", "--out", str(out)]) == 0
    assert 'mass="0.7"' in out.read_text()


@pytest.mark.parametrize("text", ["", "\n", "# only a comment\n"])
def test_an_empty_scenario_file_is_refused_by_name(tmp_path, capsys, text):
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-recording"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: the file is empty" in err and "`{}`" in err


@pytest.mark.parametrize("override,needle", [
    ("predictor.gamma=1", "predictor.gamma: unknown field"),
    ("network.measurement.delay.high=-1", "network.measurement.delay.high: Input should be greater than or equal to 0"),
    ("predictor.Kb=[1, -1]", "predictor.Kb: must be > 0 (the paper requires a positive gain), got -1.0\n"),
    ("predictor.Ka=[1, x]", "predictor.Ka.1: Input should be a valid number"),
    ("shadows.0.K_prime=0", "shadows.0.K_prime: must be > 0 (the paper requires a positive gain), got 0.0\n"),
])
def test_errors_name_the_path_typed_not_the_union_tag(paper_yaml, tmp_path, capsys, override, needle):
    assert main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", "--set", override]) == 2
    err = capsys.readouterr().err
    assert needle in err
    for tag in ("pid", "high_gain", "uniform", "float", "list[float]"):
        assert f".{tag}." not in err, err


def test_fleet_errors_name_the_entry_and_the_path_typed(root, tmp_path, capsys):
    fleet = root / "scenarios" / "fleet4.yaml"
    assert main(["run", str(fleet), "--out", str(tmp_path), "--no-recording",
                 "--set", "fleet.1.set={predictor.gamma: 1, network.measurement.delay.high: -1}"]) == 2
    err = capsys.readouterr().err
    assert "fleet.1.set: predictor.gamma: unknown field" in err
    assert "fleet.1.set: network.measurement.delay.high: Input should be greater than or equal to 0" in err


# ---------------------------------------------------------------- Ctrl-C


def interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_ctrl_c_in_a_sweep_exits_130_and_says_how_to_resume(paper_yaml, tmp_path, capsys, monkeypatch):
    from delaylab.studies import sweep

    monkeypatch.setattr(sweep, "run_sweep", interrupt)
    assert main(["sweep", str(paper_yaml), "--grid", "predictor.alpha=4,6", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "the same command again resumes" in err and "Traceback" not in err


def test_ctrl_c_in_any_command_exits_130(paper_yaml, tmp_path, capsys, monkeypatch):
    from delaylab.runners import run

    monkeypatch.setattr(run, "run_and_write", interrupt)
    assert main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording"]) == 130
    assert capsys.readouterr().err == "delaylab: interrupted\n"


def test_a_recorded_run_ends_by_saying_how_to_open_its_recording(paper_yaml, tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["run", str(paper_yaml), *SHORT, "--out", str(out)]) == 0
    last = capsys.readouterr().out.rstrip().splitlines()[-1]
    assert last == f"  open the recording: rerun {out}/recording.rrd" and (out / "recording.rrd").exists()
    assert main(["run", str(paper_yaml), *SHORT, "--out", str(out), "--no-recording"]) == 0
    assert "open the recording" not in capsys.readouterr().out


def test_the_summary_states_its_error_window_and_labels_the_shadows(paper_yaml, tmp_path, capsys):
    assert main(["run", str(paper_yaml), *SHORT, "--out", str(tmp_path), "--no-recording"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split() == ["after", "the", "0.5", "s", "transient", "rms", "max"]
    header = lines.index("  shadow predictors (fed the same measurements, not in the loop): prediction error [rad]")
    assert lines[header + 1].startswith("  shadow high_gain_3 ")
