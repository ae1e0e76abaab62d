"""Thesis Table 6.7 situation: a run-up at 22.5 rpm/s through 8000-12000 rpm, diagnosed live in rt-loop.

The reference run saves its operating points (rt-loop --save-reference, 41 speed bins of 100 rpm, a 26 kB
file instead of a 300 MB recording); the case run diagnoses against it as it runs up. Order tracking: every
window of 16 whole revolutions is fitted against the measured shaft angle.
"""

import json

import pytest

from rt.cli import main as loop_main

RUN_UP = ["--driver", "sim", "--pace", "fast", "--ramp-rpm", "8000:12000:177.8", "--duration", "177.8", "--quiet"]


def test_run_up_at_22_5_rpm_per_s_gives_magnitude_and_phase_within_10(tmp_path):
    reference, summary = tmp_path / "ru_ref.json", tmp_path / "ru.json"
    assert loop_main(RUN_UP + ["--unbalance", "ring=2,gmm=0", "--seed", "42", "--save-reference", str(reference)]) == 0
    saved = json.loads(reference.read_text())
    assert len(saved["points"]) >= 35 and saved["windows_dropped"] == 0
    assert loop_main(RUN_UP + ["--unbalance", "ring=2,gmm=100,deg=30", "--seed", "41", "--reference", str(reference),
                               "--summary-json", str(summary)]) == 0
    result = json.loads(summary.read_text())
    diagnosis = result["diagnosis"]
    assert diagnosis["status"] == "estimated" and diagnosis["location"] == "ring2"
    assert diagnosis["magnitude_gmm"] == pytest.approx(100.0, rel=0.10)
    assert abs(diagnosis["phase_deg"] - 30.0) <= 10.0
    assert len(diagnosis["operating_points"]) >= 35
    assert result["diagnosis_thread"]["rows_lost"] == 0  # an unrecorded fast run waits for the diagnosis thread
