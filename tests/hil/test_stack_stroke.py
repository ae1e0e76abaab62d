"""hil.stack_stroke: the charge-driven stroke's describing function, against a play operator stepped through a
densely sampled sine (the operator's definition, not its closed form)."""

import numpy as np
import pytest

from hil.config import RigConfig
from hil.rig import model_rotor
from hil.stack_stroke import play_describing_function, stroke_gain


def stepped_fundamental(radius_v, amplitude_v, samples=200_000):
    """First harmonic of a play of ``radius_v`` driven by A sin(theta), over the last of three turns, over A's."""
    theta = np.linspace(0.0, 6.0 * np.pi, 3 * samples, endpoint=False)
    state, out = 0.0, np.empty(theta.shape)
    for k, x in enumerate(amplitude_v * np.sin(theta)):
        state = min(max(state, x - radius_v), x + radius_v)
        out[k] = state
    last = slice(2 * samples, None)
    return 2.0 * np.mean(out[last] * np.exp(-1j * theta[last])) * 1j / amplitude_v  # sin's phasor is -j


@pytest.mark.parametrize("radius_v, amplitude_v", [(5.0, 6.0), (5.0, 10.0), (15.0, 30.0), (1.0, 100.0), (3.0, 3.0)])
def test_the_describing_function_is_the_stepped_plays_fundamental(radius_v, amplitude_v):
    expected = stepped_fundamental(radius_v, amplitude_v)
    assert abs(complex(play_describing_function(radius_v, amplitude_v)) - expected) < 1e-4


def test_the_imss_stroke_gain_below_and_above_its_smallest_play():
    electrics = model_rotor(RigConfig()).spec.actuators[0].electrics  # plays from 5 V
    amplitudes = np.array([[0.0, 1.0], [4.99, 6.0]])
    gain = stroke_gain(electrics, amplitudes)
    assert gain.shape == (2, 2) and np.all(gain[amplitudes <= 5.0] == 1.0)
    # 6 V: only the 5 V play moves; its weight over the capacitance times N(5/6), by the stepped play
    expected = 1.0 + electrics.play_weights_f[0] / electrics.capacitance_f * stepped_fundamental(5.0, 6.0)
    assert abs(gain[1, 1] - expected) < 1e-5
    # docs/diagnosis.md: "at 6 V the stroke is 0.8 % larger and 0.74 deg later"
    assert round(100 * (abs(gain[1, 1]) - 1.0), 1) == 0.8 and round(np.degrees(np.angle(gain[1, 1])), 2) == -0.74
