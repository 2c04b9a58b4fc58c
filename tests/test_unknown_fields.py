"""An unknown field is answered with what the user most likely meant: the near names, the section's fields,
or, after a changed ``kind``, the replacement of the whole section."""

import pytest

from delaylab.cli import main


@pytest.mark.parametrize("override,expected", [
    ("predictor.alpah=3", "predictor.alpah: unknown field; did you mean `alpha`? (pid fields: K0, Ka, Kb, alpha, "
                          "beta, f, history_s, integration_dt, kind, name, q_hat0, qd_hat0)"),
    ("shadows.0.K_primee=2", "shadows.0.K_primee: unknown field; did you mean `K_prime`?"),
    ("robot.q00=1", "robot.q00: unknown field; did you mean `q0` or `qd0`? (fields: environment_force,"),
    ("predictor.gamma=1", "predictor.gamma: unknown field (pid fields: K0, Ka,"),
    ("predictor.kind=kalman", "predictor: Ka, Kb, K0, alpha, beta are fields of `pid`, not of `kalman`: changing "
                              "`kind` keeps the section's other fields; replace the whole section instead, e.g. "
                              "--set 'predictor={kind: kalman}'"),
    ("network.measurement.delay.kind=constant", "network.measurement.delay: low, high are fields of `uniform`, not of "
                                                "`constant`"),
])
def test_an_unknown_field_says_what_was_meant(paper_yaml, tmp_path, capsys, override, expected):
    assert main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", "--set", override]) == 2
    err = capsys.readouterr().err
    assert expected in err, err
    assert err.count("unknown field") <= 1 and "source_dir" not in err


def test_the_replacement_it_suggests_is_then_accepted_as_far_as_the_kind_goes(paper_yaml, tmp_path, capsys):
    assert main(["run", str(paper_yaml), "--out", str(tmp_path), "--no-recording", "--set", "duration_s=0.2",
                 "--set", "metrics.transient_s=0.1", "--set", "predictor={kind: kalman}"]) in (0, 1)
    assert "unknown field" not in capsys.readouterr().err
