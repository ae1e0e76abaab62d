"""Thesis Table 6.7 situation: a run-up at 22.5 rpm/s through 8000-12000 rpm, diagnosed live in rt-loop.

The reference run saves its operating points (rt-loop --save-reference, 41 speed bins of 100 rpm, a 26 kB
file instead of a 300 MB recording); the case run diagnoses against it as it runs up. Order tracking: every
window of 16 whole revolutions is fitted against the measured shaft angle.
"""

import json

import pytest

from hil.config import RigConfig, overlay
from rt.session import run
from tests.diag._runs import ring


def run_up(unbalance, seed, reference=None):
    """The thesis's run-up: 8000 -> 12000 rpm at 22.5 rpm/s, the sim as fast as it goes."""
    config = overlay(RigConfig(), pace="fast", ramp_rpm=(8000.0, 12000.0, 177.8), duration_s=177.8,
                     unbalances=(unbalance,), seed=seed)
    result = run(config, reference=reference)
    assert result.exit_status == 0, result.faults
    return result


def test_run_up_at_22_5_rpm_per_s_gives_magnitude_and_phase_within_10(tmp_path):
    reference = tmp_path / "ru_ref.json"
    saved = run_up(ring(2, 0), 42).reference
    assert len(saved["points"]) >= 35 and saved["windows_dropped"] == 0
    reference.write_text(json.dumps(saved))
    result = run_up(ring(2, 100, 30), 41, reference=reference).summary
    diagnosis = result["diagnosis"]
    assert diagnosis["status"] == "estimated" and diagnosis["location"] == "ring2"
    assert diagnosis["magnitude_gmm"] == pytest.approx(100.0, rel=0.10)
    assert abs(diagnosis["phase_deg"] - 30.0) <= 10.0
    assert len(diagnosis["operating_points"]) >= 35
    assert result["diagnosis_thread"]["rows_lost"] == 0  # an unrecorded fast run waits for the diagnosis thread
