"""The amplitudes the stacks' nominal model is fitted at ([selfsense].fit_amplitudes_v), against the model's own
closed form below the smallest play operator.

The IMS stack's nominal charge is ``C u + sum_j w_j p_j(u) + G int u dt`` (hil.plant.stack_charge_c): driven by a
sine of amplitude A, a play of radius r < A swings by A - r, so the slope through the loop's voltage extremes is
``C + sum_{r_j < A} w_j (A - r_j) / A``, and no play moves below the smallest radius (5 V). The leak adds
``G / omega`` in quadrature, which a table fitted at ``f_fit`` holds at ``G / omega_fit`` at every frequency.
A sine of 1 V (what FxLMS leaves on the driven stacks, 1-6 V) therefore reads, per volt of the stack's voltage,
``-gain (C'(A1) - C)`` from a table whose first row is A1 = 10 V, and only the leak's
``j gain G (1 / omega_fit - 1 / omega)`` from one fitted down to 0.5 V.
"""

import math

import numpy as np
import pytest

from dsp import selfsense
from hil.config import CLOSED_LOOP_FIT_AMPLITUDES_V, FIT_AMPLITUDES_V, ConfigError, RigConfig, parse_config
from hil.plant import stack_charge_c
from hil.rig import model_rotor
from rt.build import self_sensing_bank

RATE_HZ = 10_000.0
FREQ_HZ = 10_000.0 / 60.0  # the 1X at 10000 rpm
TOLERANCE_M_PER_V = 0.05e-9  # 1.2 % of the held row's 4.27 nm/V, 7 % of the leak's 0.70 nm/V


def chain_error_m_per_v(fit_amplitudes_v, amplitude_v):
    """(virtual displacement / stack voltage) at FREQ_HZ, m/V, of the IMS chain when the stack does not move:
    the electrical charge the chain leaves in the displacement, the filter's response divided out."""
    config = RigConfig().replace("selfsense", fit_amplitudes_v=fit_amplitudes_v)
    rotor = model_rotor(config)
    chains, _ = self_sensing_bank(config, rotor)
    electrics = rotor.spec.actuators[0].electrics
    t = np.arange(int(2.0 * RATE_HZ)) / RATE_HZ
    voltage = amplitude_v * np.sin(2 * np.pi * FREQ_HZ * t)
    charge = stack_charge_c(electrics, voltage, RATE_HZ)
    current = np.diff(charge, prepend=0.0) * RATE_HZ  # the mean current of each period, as the plant's DAQ gives it
    virtual = selfsense.reconstruct(voltage, current, chains[0])
    periods = int(1.0 * FREQ_HZ)  # whole periods in the last second
    last = slice(t.size - int(round(periods * RATE_HZ / FREQ_HZ)), None)
    turn = np.exp(-2j * np.pi * FREQ_HZ * t[last])
    ratio = np.mean(virtual[last] * turn) / np.mean(voltage[last] * turn)
    return ratio / complex(np.ravel(selfsense.chain_response(chains[0], FREQ_HZ))[0]), rotor, chains[0]


def test_the_default_table_holds_its_ten_volt_row_below_it():
    error, rotor, chain = chain_error_m_per_v(FIT_AMPLITUDES_V, 1.0)
    electrics = rotor.spec.actuators[0].electrics
    first = FIT_AMPLITUDES_V[0]
    slope_gain_f = sum(w * (first - r) / first for r, w in zip(electrics.play_radii_v, electrics.play_weights_f)
                       if r < first)
    assert slope_gain_f > 0  # the 10 V row has a play moving: what the default reads at 1 V
    assert error.real == pytest.approx(-chain.gain_m_per_c * slope_gain_f, abs=TOLERANCE_M_PER_V)
    assert abs(error) > 4e-9  # the closed-loop budget's -4.3 + 3.4j nm/V (docs/diagnosis.md)


@pytest.mark.parametrize("amplitude_v", [1.0, 3.0])
def test_rows_down_to_half_a_volt_leave_only_the_leak_fitted_at_another_frequency(amplitude_v):
    error, rotor, chain = chain_error_m_per_v(CLOSED_LOOP_FIT_AMPLITUDES_V, amplitude_v)
    electrics = rotor.spec.actuators[0].electrics
    assert amplitude_v < min(electrics.play_radii_v)  # no play moves: the loop's slope is C itself
    leak = chain.gain_m_per_c * electrics.leak_conductance_s * (1.0 / (2 * math.pi * electrics.fit_frequency_hz)
                                                                - 1.0 / (2 * math.pi * FREQ_HZ))
    assert error.real == pytest.approx(0.0, abs=TOLERANCE_M_PER_V)
    assert error.imag == pytest.approx(leak, abs=TOLERANCE_M_PER_V)


def test_the_table_has_one_row_per_fit_amplitude():
    config = RigConfig().replace("selfsense", fit_amplitudes_v=CLOSED_LOOP_FIT_AMPLITUDES_V)
    chains, bank = self_sensing_bank(config, model_rotor(config))
    np.testing.assert_allclose(chains[0].hysteresis.amplitude_v, CLOSED_LOOP_FIT_AMPLITUDES_V, rtol=1e-3)
    assert bank.tables.shape[2] == len(CLOSED_LOOP_FIT_AMPLITUDES_V)


@pytest.mark.parametrize("value,message", [
    ([], "fit_amplitudes_v must be one or more finite voltages > 0"),
    ([0.0, 1.0], "fit_amplitudes_v must be one or more finite voltages > 0"),
    ([1.0, float("inf")], "fit_amplitudes_v must be one or more finite voltages > 0"),
    ([1.0, float("nan")], "fit_amplitudes_v must be one or more finite voltages > 0"),
    ([True, 2.0], "fit_amplitudes_v must be one or more finite voltages > 0"),
    ([2.0, 1.0], "fit_amplitudes_v must be strictly increasing"),
    ([1.0, 1.0], "fit_amplitudes_v must be strictly increasing"),
    ("1,2", "fit_amplitudes_v must be an array"),
])
def test_bad_fit_amplitudes_are_refused_naming_the_rule(value, message):
    with pytest.raises(ConfigError, match=message):
        parse_config({"selfsense": {"fit_amplitudes_v": value}})


def test_fit_amplitudes_and_an_identified_table_are_refused_together():
    with pytest.raises(ConfigError, match="give one of them"):
        parse_config({"selfsense": {"fit_amplitudes_v": [1.0, 2.0], "amplitude_v": [10.0], "capacitance_f": [1.6e-6],
                                    "loss_angle_rad": [0.01]}})
