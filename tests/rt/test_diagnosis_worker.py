"""1X phasors over whole revolutions, against a synthetic ring with known tones."""

import numpy as np
import pytest

from hil.layout import RigLayout
from rt.diagnosis_worker import one_x_phasors

RING = RigLayout(("a", "b", "c", "d")).ring  # four actuators: virtual columns 4..7, true 8..11


def synthetic_rows(speed_rpm=8000.0, seconds=0.5, rate_hz=10_000.0, phasor=1e-6 * np.exp(0.7j)):
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    theta = 2 * np.pi * speed_rpm / 60 * t
    rows = np.zeros((t.size, RING.width))
    rows[:, 0] = t
    rows[:, 1] = speed_rpm
    rows[:, 2] = np.mod(theta, 2 * np.pi)
    rows[1:, 3] = np.diff(np.floor(theta / (2 * np.pi))) > 0
    for c in range(4, 12):
        rows[:, c] = np.real(phasor * (c - 3) * np.exp(1j * theta)) + 0.3e-6 * np.sin(2 * np.pi * 37.3 * t)
    return rows


def test_phasors_of_known_tones_over_whole_revolutions():
    phasor = 1e-6 * np.exp(0.7j)
    result = one_x_phasors(synthetic_rows(phasor=phasor), RING)
    assert result["revolutions"] == 8 and result["speed_rpm"] == pytest.approx(8000.0)
    for index, value in enumerate(result["virtual"]):
        assert value == pytest.approx(phasor * (index + 1), rel=0.03)  # a 0.3 um tone at 37 Hz leaks < 3 %


def test_fewer_than_two_zero_marks_give_nothing():
    rows = synthetic_rows(seconds=0.005)
    assert one_x_phasors(rows, RING) is None


def test_rows_after_a_fault_or_the_stop_ramp_are_left_out():
    rows = synthetic_rows()
    clean = one_x_phasors(rows, RING)
    rows[4000:, RING.safety_mode] = 2  # stopping
    rows[4000:, 4:12] += 50e-6
    cut = one_x_phasors(rows, RING)
    assert cut["virtual"][0] == pytest.approx(clean["virtual"][0], rel=0.05)
