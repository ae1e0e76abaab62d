"""rt-identify noise: each spec sensor's white noise from a recording, against synthetic signals and the sim's
stated noise; the spec it writes states them."""

import numpy as np
import pytest

from diag.ident.noise import white_noise_rms
from hil.config import RigConfig, overlay
from hil.spec import read_spec
from rt.identify_cli import main as identify
from rt.session import run


def test_white_noise_under_a_large_slow_sine_and_rounding_is_found():
    """100 nm of noise under a 60 um 1X at 8000 rpm, stored at 10 nm: the estimate within 3 % (its own scatter
    at 20000 samples is about 0.8 %: the fourth differences' correlation, sqrt(1.3 / n))."""
    rng = np.random.default_rng(4)
    t = np.arange(20_000) / 10_000.0
    x = 60e-6 * np.sin(2 * np.pi * 8000 / 60 * t + 0.3) + 1e-7 * rng.standard_normal(t.size)
    stored = np.round(x / 1e-8) * 1e-8
    assert white_noise_rms(x)[0] == pytest.approx(1e-7, rel=0.03)
    assert white_noise_rms(stored, 1e-8)[0] == pytest.approx(1e-7, rel=0.03)
    coarse = np.round(x / 1e-7) * 1e-7  # a step as large as the noise: its rounding's variance taken out
    assert white_noise_rms(coarse, 1e-7)[0] == pytest.approx(1e-7, rel=0.03)
    assert white_noise_rms(coarse)[0] > 1.03e-7  # and not taken out, it reads high
    # a second difference would not do: it keeps (2 sin(pi f / fs))^2 = 0.7 % of the sine, 1.9 times the noise
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    assert np.std(d2) / np.sqrt(6) > 1.5e-7


def test_spikes_and_nan_are_left_out():
    rng = np.random.default_rng(5)
    x = 0.2 * rng.standard_normal(20_000)
    x[::997] += 50.0  # a glitch every 0.1 s
    x[100:110] = np.nan
    rms, used = white_noise_rms(x)
    assert rms == pytest.approx(0.2, rel=0.03) and used < 20_000 - 4 - 14


@pytest.fixture(scope="module")
def quiet(tmp_path_factory):
    path = tmp_path_factory.mktemp("noise") / "quiet.h5"
    assert run(overlay(RigConfig(), pace="fast", duration_s=1.0, speed_rpm=0.0, seed=9), record=path).exit_status == 0
    return path


def test_the_sims_stated_noise_is_found_and_written_into_the_spec(quiet, tmp_path, capsys):
    """1 s at standstill (10000 samples, about 1.1 % scatter): every IMS sensor within 4 % of what it states."""
    out = tmp_path / "with_noise.toml"
    assert identify(["noise", str(quiet), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == f"white noise of 12 sensors in {quiet}:" and printed[-1] == f"wrote {out}"
    written = read_spec(out)
    for sensor in written.sensors:
        stated = {"eddy_current": 1e-7, "strain": 2e-9, "force": 0.2}[sensor.kind]
        assert sensor.noise_rms == pytest.approx(stated, rel=0.04), sensor.name
    assert len(written.sensors) == 12 and written.actuator_names == ("2H", "2V", "3H", "3V")


@pytest.mark.parametrize("sensors, message", [
    ("virtual", "virtual_2H_m, virtual_2V_m, virtual_3H_m, virtual_3V_m are the stacks' own channels"),
    ("torque", "sensors: unknown 'torque'"),
])
def test_a_selection_with_no_noise_to_state_is_refused(quiet, sensors, message, capsys):
    assert identify(["noise", str(quiet), "--sensors", sensors]) == 2
    assert message in capsys.readouterr().err
