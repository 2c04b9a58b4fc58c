"""docs/SCENARIOS.md's field tables are the schema's: every field of every predictor kind and controller, with
the type, default and meaning the schema gives it."""

import subprocess
import sys
from pathlib import Path

from delaylab.scenario import reference
from delaylab.scenario.cloud import KalmanPredictorSpec, PidPredictorSpec, TrackingControllerSpec

ROOT = Path(__file__).resolve().parents[1]


def test_the_documented_tables_are_the_schemas():
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "field_tables.py"), "--check"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    text = (ROOT / "docs" / "SCENARIOS.md").read_text()
    # Kalman's noise fields, once found only in the schema's source, with their units and defaults.
    assert ("| `measurement_noise` | float > 0 | `0.0001` | standard deviation of a position measurement [rad] |"
            in text)
    assert "| `process_noise` | float > 0 | `10` | spectral density of the white noise driving the model" in text


def test_every_field_of_every_kind_has_a_row_with_a_meaning():
    for _, _, classes in reference.SECTIONS:
        for cls in classes:
            rows = {name: (type_, default, meaning) for name, type_, default, meaning in reference.field_rows(cls)}
            expected = {f.alias or n for n, f in cls.model_fields.items() if n != "kind"}
            assert set(rows) == expected, cls.__name__
            assert all(meaning for _, _, meaning in rows.values()), (cls.__name__, rows)


def test_the_rows_follow_the_schema_when_it_changes():
    rows = {r[0]: r for r in reference.field_rows(PidPredictorSpec)}
    assert rows["alpha"] == ("alpha", "float > 0", "5", "e2 = e1' + alpha e1 (10)")
    assert rows["f"][1] == "`model_free` or `model_based`"
    assert rows["q_hat0"][1:3] == ("list of float or null", "null")
    kalman = {r[0]: r for r in reference.field_rows(KalmanPredictorSpec)}
    assert kalman["history_s"][2] == str(KalmanPredictorSpec.model_fields["history_s"].default).rstrip("0").rstrip(".")
    # A comment above a field and one beside it both count.
    assert kalman["process_noise"][3].startswith("spectral density") and "[rad^2/s^3]" in kalman["process_noise"][3]
    assert {r[0] for r in reference.field_rows(TrackingControllerSpec)} == {"Kc", "Kd", "alpha", "feedforward"}
