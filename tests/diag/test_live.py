"""The live diagnosis (ring rows in chunks) against rt-diag on the same recording; ring losses; bad references."""

import numpy as np
import pytest

from diag.api import diagnose
from diag.live import LiveDiagnosis
from diag.recording import DiagnosisInputError, load_recording
from hil.rig import model_rotor
from hil.config import RigConfig, overlay
from rt.session import run
from tests.diag._runs import ring, stationary_run


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("live")
    paths = {}
    for name, unbalance, seed in (("case", ring(3, 74, -45), 51), ("reference", ring(3, 0), 52)):
        paths[name] = folder / f"{name}.h5"
        stationary_run([unbalance], seed, record=paths[name])
    return paths


def fed_in_chunks(path, reference, lose_at=None, seed=0, sensors=None):
    ticks, columns, config = load_recording(path)
    if sensors is not None:
        config = config.replace("diagnosis", sensors=sensors)
    live = LiveDiagnosis.from_reference_file(config, model_rotor(config), columns, reference)
    rng = np.random.default_rng(seed)
    start = 0
    while start < ticks.shape[0]:
        stop = min(ticks.shape[0], start + int(rng.integers(1, 3000)))
        lost = 0
        if lose_at is not None and start <= lose_at < stop:  # a lapped reader: rows between two reads are gone
            lost, stop = 500, min(ticks.shape[0], lose_at + 500)
            start = stop
            live.feed(ticks[start:start], lost)
            continue
        live.feed(ticks[start:stop], lost)
        start = stop
    return live, live.update()


def test_live_rows_in_random_chunks_give_what_rt_diag_gives(recordings):
    offline = diagnose(recordings["case"], recordings["reference"], method="wls")
    live, result = fed_in_chunks(recordings["case"], recordings["reference"])
    assert result["status"] == "estimated" and result["location"] == offline["location"] == "ring3"
    assert result["magnitude_gmm"] == pytest.approx(offline["magnitude_gmm"], rel=1e-9)
    assert result["phase_deg"] == pytest.approx(offline["phase_deg"], abs=1e-7)
    assert result["magnitude_gmm"] == pytest.approx(74.0, rel=0.05) and abs(result["phase_deg"] + 45.0) <= 3.0
    assert [p["windows"] for p in result["operating_points"]] == [p["windows"] for p in offline["operating_points"]]


def test_rows_lost_by_the_ring_break_one_window_and_are_counted(recordings):
    clean, _ = fed_in_chunks(recordings["case"], recordings["reference"])
    live, result = fed_in_chunks(recordings["case"], recordings["reference"], lose_at=6_000)  # at 8000 rpm, stationary
    assert live.rows_lost == 500 and live.windows_broken == 1
    kept = sum(p.windows for p in live.bins.points())
    assert kept < sum(p.windows for p in clean.bins.points())  # the broken window and the one the gap ate
    assert result["location"] == "ring3" and result["magnitude_gmm"] == pytest.approx(74.0, rel=0.05)


def test_waits_for_two_common_operating_points(recordings):
    ticks, columns, config = load_recording(recordings["case"])
    live = LiveDiagnosis.from_reference_file(config, model_rotor(config), columns, recordings["reference"])
    live.feed(ticks[:12_000])  # 1.2 s at 8000 rpm: one operating point
    result = live.update()
    assert result["status"].startswith("waiting: need at least two operating points")
    assert len(result["operating_points_seen"]) == 1


def test_a_reference_without_two_speeds_or_of_another_rotor_is_refused(recordings, tmp_path):
    ticks, columns, config = load_recording(recordings["case"])
    rotor = model_rotor(config)
    one = tmp_path / "one.h5"
    assert run(overlay(RigConfig(), pace="fast", speed_rpm=9000.0, duration_s=1.0), record=one).exit_status == 0
    with pytest.raises(DiagnosisInputError, match="at least two stationary speeds"):
        LiveDiagnosis.from_reference_file(config, rotor, columns, one)
    other = config.replace("sim", spec=str(tmp_path / "elsewhere.toml"))
    with pytest.raises(DiagnosisInputError, match="recorded with rotor spec"):
        LiveDiagnosis.from_reference_file(other, rotor, columns, recordings["reference"])
    with pytest.raises(DiagnosisInputError, match="not an rt-loop recording"):
        LiveDiagnosis.from_reference_file(config, rotor, columns, tmp_path / "missing.h5")


def test_the_live_diagnosis_reads_the_sensors_its_config_names_as_rt_diag_does(recordings):
    """[diagnosis] sensors = "strain,force": the spec sensors' ring columns, weighed by their stated noise."""
    offline = diagnose(recordings["case"], recordings["reference"], method="wls", sensors="strain,force")
    _, result = fed_in_chunks(recordings["case"], recordings["reference"], sensors="strain,force")
    assert result["status"] == "estimated" and result["location"] == offline["location"] == "ring3"
    assert result["channels"] == offline["channels"] == [f"strain_{a}" for a in ("2H", "2V", "3H", "3V")] + [
        f"force_{a}" for a in ("2H", "2V", "3H", "3V")]
    assert result["sensors_weighed"] == "by their stated noise"
    assert result["magnitude_gmm"] == pytest.approx(offline["magnitude_gmm"], rel=1e-9)
    assert result["phase_deg"] == pytest.approx(offline["phase_deg"], abs=1e-7)
