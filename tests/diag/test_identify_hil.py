"""Identification in the HIL: chirp runs through rt-loop, FRFs and anti-resonances against the plant's truth."""

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from diag.ident.cli import main as identify
from rt.build import load_rotor
from rt.cli import main as rt_loop

CHIRP = "[excitation]\nf0_hz = 20.0\nf1_hz = 300.0\nduration_s = 12.0\namplitude_v = 50.0\n"


@pytest.fixture(scope="module")
def chirps(tmp_path_factory):
    folder = tmp_path_factory.mktemp("chirps")
    (folder / "chirp.toml").write_text(CHIRP)
    paths = {}
    for actuator in ("2H", "3H"):
        paths[actuator] = folder / f"chirp_{actuator}.h5"
        assert rt_loop(["--speed-rpm", "0", "--excite", "chirp", "--excite-actuators", actuator, "--pace", "fast",
                        "--quiet", "--config", str(folder / "chirp.toml"), "--record", str(paths[actuator])]) == 0
    return paths


def true_antiresonance(actuator):
    """The plant's own notch: the minimum of its model's voltage -> stack FRF near 110 Hz (only the test knows)."""
    rotor = load_rotor("ims_testbench")
    magnitude = lambda f: abs(rotor.frf(f"voltage:{actuator}", f"stack:{actuator}", np.array([f]), 0.0)[0])  # noqa: E731
    return minimize_scalar(magnitude, bounds=(108.5, 115.0), method="bounded", options={"xatol": 1e-3}).x


@pytest.mark.parametrize("actuator,pronounced", [("2H", True), ("3H", False)])
def test_the_anti_resonance_is_found_within_2_percent_and_judged_as_the_thesis_did(chirps, actuator, pronounced,
                                                                                  tmp_path, capsys):
    status = identify(["antiresonance", str(chirps[actuator]), "--actuator", actuator, "--out",
                       str(tmp_path / "anti.json"), "--plot", str(tmp_path / "anti.png")])
    found = json.loads((tmp_path / "anti.json").read_text())
    truth = true_antiresonance(actuator)
    assert found["freq_hz"] == pytest.approx(truth, rel=0.02)
    assert found["pronounced"] is pronounced and status == (0 if pronounced else 1)
    assert ("NOT pronounced" in capsys.readouterr().out) is not pronounced


def test_the_chirp_frf_matches_the_plants_model_where_it_is_coherent(chirps, tmp_path):
    assert identify(["chirp", str(chirps["2H"]), "--input", "voltage_2H_v", "--output", "true_2H_m",
                     "--out", str(tmp_path / "frf.npz"), "--plot", str(tmp_path / "frf.png")]) == 0
    saved = np.load(tmp_path / "frf.npz")
    freq, h1, coherence = saved["freq_hz"], saved["h1"], saved["coherence"]
    band = (freq >= 30) & (freq <= 280) & (coherence >= 0.9) & ((freq < 100) | (freq > 120))
    model = load_rotor("ims_testbench").frf("voltage:2H", "stack:2H", freq[band], 0.0)
    assert band.sum() > 200
    assert np.median(np.abs(h1[band] / model - 1)) < 0.05
    assert np.median(np.abs(np.angle(h1[band] / model, deg=True))) < 5.0


def test_an_frf_from_an_actuator_nobody_excited_is_flagged(chirps, capsys):
    status = identify(["chirp", str(chirps["2H"]), "--input", "voltage_3V_v", "--output", "true_2H_m"])
    assert status == 1 and "FLAGGED" in capsys.readouterr().out


def test_the_anti_resonance_of_an_actuator_the_run_did_not_excite_alone_is_refused(chirps, capsys):
    assert identify(["antiresonance", str(chirps["2H"]), "--actuator", "3H"]) == 2
    assert "needs a run exciting it alone (--excite-actuators 3H)" in capsys.readouterr().err


def test_a_run_without_excitation_is_refused_with_what_to_do(tmp_path, capsys):
    assert rt_loop(["--pace", "fast", "--duration", "0.1", "--quiet", "--record", str(tmp_path / "plain.h5")]) == 0
    assert identify(["chirp", str(tmp_path / "plain.h5"), "--input", "voltage_2H_v", "--output", "true_2H_m"]) == 2
    assert "recorded without an excitation" in capsys.readouterr().err


def test_an_unknown_column_is_refused_with_the_columns(chirps, capsys):
    assert identify(["chirp", str(chirps["2H"]), "--input", "volts", "--output", "true_2H_m"]) == 2
    assert "no column 'volts' (columns: time_s" in capsys.readouterr().err
