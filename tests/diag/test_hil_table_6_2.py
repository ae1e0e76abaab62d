"""Thesis Table 6.2 (b): the whole HIL chain, each ring in turn, clean and with the thesis's outliers."""

import numpy as np
import pytest

from diag.recording import phasor_points
from diag.localize import localise
from diag.pipeline import stack_sensors
from hil.rig import model_rotor
from hil.config import RigConfig, overlay
from rt.session import run
from tests.diag._runs import ring as on_ring

SPEEDS = (8000.0, 9000.0, 10000.0, 11000.0, 12000.0)


def record(path, unbalance, seed):
    config = overlay(RigConfig(), pace="fast", steps_rpm=SPEEDS, dwell_s=1.5, unbalances=(unbalance,), seed=seed)
    assert run(config, record=path).exit_status == 0
    return phasor_points(path, "virtual", 16, 10.0)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    points, _, config = record(tmp_path_factory.mktemp("t62") / "reference.h5", on_ring(1, 0), 150)
    return points, model_rotor(config)


@pytest.mark.parametrize("ring", [1, 2, 3, 4])
def test_each_ring_is_found_with_magnitude_and_phase(reference, ring, tmp_path):
    ref_points, rotor = reference
    case, _, _ = record(tmp_path / "case.h5", on_ring(ring, 100), 160 + ring)
    speeds = [p.speed_rpm for p in case]
    assert len(speeds) == 5
    y = np.array([p.phasors[:4] - r.phasors[:4] for p, r in zip(case, ref_points)])  # displacements; 4: are volts
    clean = localise(rotor, y.ravel(), speeds, stack_sensors(rotor), method="ls")
    assert clean.location == f"ring{ring}"
    assert clean.best.magnitude_gmm == pytest.approx(100.0, rel=0.05) and abs(clean.best.phase_deg) <= 3.0
    y[1] *= 0.5 * np.exp(1j * np.radians(45.0))
    y[3] *= 2.0 * np.exp(1j * np.radians(135.0))
    robust = localise(rotor, y.ravel(), speeds, stack_sensors(rotor), method="wls")
    assert robust.location == f"ring{ring}"
    assert robust.best.magnitude_gmm == pytest.approx(100.0, rel=0.06) and abs(robust.best.phase_deg) <= 4.0
