"""Identification signals: their closed forms, and the loop adding them to the command."""

import numpy as np
import pytest

from rt import loop
from rt.build import build
from hil.config import ConfigError, RigConfig
from hil.layout import RigLayout
from dsp.excitation import TAPER_S, build_excitation

RATE_HZ = 10_000.0
LAYOUT = RigLayout(("2H", "2V", "3H", "3V"))  # the IMS preset's actuators


def section(**fields):
    return RigConfig().replace("excitation", **fields).excitation


def test_the_chirp_is_the_closed_form_linear_sweep_inside_its_tapers():
    exc = build_excitation(section(kind="chirp", f0_hz=1.0, f1_hz=500.0, duration_s=2.0, amplitude_v=50.0,
                                   actuators=("2V",)), RATE_HZ, LAYOUT)
    t = np.arange(exc.signal.shape[0]) / RATE_HZ
    expected = 50.0 * np.sin(2 * np.pi * (1.0 * t + (500.0 - 1.0) * t ** 2 / (2 * 2.0)))
    inner = slice(int(TAPER_S * RATE_HZ), -int(TAPER_S * RATE_HZ))
    assert np.allclose(exc.signal[inner, 1], expected[inner], atol=1e-9)
    assert np.all(exc.signal[:, [0, 2, 3]] == 0.0) and abs(exc.signal[0, 1]) < 1e-9
    assert exc.start_tick == int(0.5 * RATE_HZ) and exc.signal.shape[0] == int(2.0 * RATE_HZ)


def test_stepped_sine_steps_have_their_frequency_and_amplitude():
    exc = build_excitation(section(kind="stepped_sine", freqs_hz=(50.0, 120.0, 300.0), dwell_s=0.5,
                                   amplitude_v=20.0), RATE_HZ, LAYOUT)
    assert [(s.freq_hz, s.amplitude_v) for s in exc.steps] == [(50.0, 20.0), (120.0, 20.0), (300.0, 20.0)]
    for step in exc.steps:
        piece = exc.signal[step.first_tick - exc.start_tick:step.stop_tick - exc.start_tick, 0]
        spectrum = np.abs(np.fft.rfft(piece))
        assert np.fft.rfftfreq(piece.size, 1 / RATE_HZ)[np.argmax(spectrum)] == pytest.approx(step.freq_hz, abs=2.0)
        assert np.max(np.abs(piece)) == pytest.approx(20.0, rel=1e-3)


def test_a_sine_at_several_amplitudes():
    exc = build_excitation(section(kind="sine", freqs_hz=(110.0,), amplitudes_v=(10.0, 40.0), dwell_s=0.2), RATE_HZ, LAYOUT)
    assert [s.amplitude_v for s in exc.steps] == [10.0, 40.0]
    assert np.max(np.abs(exc.signal[:2000, 0])) == pytest.approx(10.0, rel=1e-3)
    assert np.max(np.abs(exc.signal[2000:, 0])) == pytest.approx(40.0, rel=1e-3)


def test_the_loop_adds_the_excitation_to_the_command_from_its_start_tick():
    cfg = (RigConfig().replace("loop", duration_s=0.4, pace="fast")
           .replace("excitation", kind="chirp", f0_hz=5.0, f1_hz=300.0, duration_s=0.2, start_s=0.1,
                    amplitude_v=40.0, actuators=("2H", "3V")))
    setup = build(cfg)
    loop.run_loop(*setup.kernel_args())
    rows, _ = setup.ring.reader().read()
    signal = setup.excitation.signal
    commanded = rows[1000:3000][:, [12, 15]] - 500.0
    assert np.allclose(commanded, signal[:, [0, 3]], atol=1e-9)
    assert np.all(rows[:1000, 12:16] == 500.0) and np.all(rows[3000:3900, 12:16] == 500.0)
    assert np.all(rows[1000:3000, 13:15] == 500.0)


@pytest.mark.parametrize("fields,message", [
    ({"kind": "chirp", "amplitude_v": 100.0}, "needs 3.74e\\+05 V/s, \\[safety\\].slew_v_per_s allows 2e\\+05"),
    ({"kind": "chirp", "amplitude_v": 450.0, "f1_hz": 50.0}, "reaches 450 V, \\[safety\\].window_v allows \\+-400 V"),
])
def test_an_excitation_the_safety_layer_would_distort_is_refused_with_the_fix(fields, message):
    with pytest.raises(ConfigError, match=message):
        build(RigConfig().replace("excitation", **fields))


@pytest.mark.parametrize("fields,message", [
    ({"kind": "stepped_sine"}, "a stepped sine needs at least one frequency"),
    ({"kind": "sine", "freqs_hz": (110.0, 120.0), "amplitudes_v": (10.0,)}, "a sine needs one frequency"),
    ({"kind": "noise"}, "kind must be one of none, chirp, stepped_sine, sine"),
    ({"kind": "chirp", "f0_hz": 700.0}, "f0_hz must lie in \\(0, f1_hz\\)"),
    ({"actuators": ("2H", "2H")}, "actuators must be distinct actuator names"),
])
def test_bad_excitation_sections_name_the_rule(fields, message):
    with pytest.raises(ConfigError, match=message):
        RigConfig().replace("excitation", **fields)


def test_an_excitation_on_an_actuator_the_rig_does_not_have_is_refused_when_the_loop_is_built():
    with pytest.raises(ConfigError, match=r"\[excitation\].actuators: unknown actuator '2X' \(actuators: 2H, 2V, 3H, 3V\)"):
        build(RigConfig().replace("excitation", kind="chirp", actuators=("2X",)))
