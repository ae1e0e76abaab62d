"""Plausible ranges of the frame channels from a rig description (hil.plausibility), the [limits] schema, and the
kernel's screen (dsp.safety.screen_sample). Expected ranges are worked out here from the preset's stated numbers
([adc]: 0.05 V, 3e-5 A, 0.5 rpm about 16384 rpm per count, counts -32768..32767; [limits] as docs/rotor-model.md
gives them), not read back from the code."""

import math
import tomllib

import numpy as np
import pytest

from dsp import safety
from hil.layout import RigLayout
from hil.plausibility import channel_range, describe_refusal, frame_limits
from hil.presets import preset_path
from hil.spec import SpecError, parse_spec

PRESET = tomllib.loads(preset_path("ims_testbench").read_text())


def spec(**limits):
    """The IMS preset with its [limits] replaced (None: the section left out)."""
    data = {k: v for k, v in PRESET.items() if k != "limits"}
    if limits:
        data["limits"] = limits
    return parse_spec(data)


IMS = parse_spec(PRESET)


@pytest.mark.parametrize("name, low, high, required", [
    ("time_s", -math.inf, math.inf, True),
    ("speed_rpm", -0.5, 17_700.5, True),  # the stated operating range and one 0.5 rpm count either side
    ("angle_rad", -2 * math.pi / 65536, 2 * math.pi * (1 + 1 / 65536), True),  # a turn and one count either side
    ("zero_mark", 0.0, 1.0, True),
    ("voltage_2H_v", -50.0, 1050.0, True),  # stated, inside the coding's 500 -+ 1638 V
    ("current_3V_a", -32767.5 * 3e-5, 32766.5 * 3e-5, True),  # none stated: the coding short of full scale
    ("true_stack_2V_m", -1.5e-4, 1.5e-4, False),  # a reference: NaN is "not measured"
    ("eddy_a_y", -math.inf, math.inf, False),  # a spec sensor of the sim frame: not read by the tick
])
def test_the_ims_preset_ranges_are_its_stated_limits_within_the_adc_coding(name, low, high, required):
    got_low, got_high, got_required, _ = channel_range(IMS, name)
    assert (got_low, got_high, got_required) == (pytest.approx(low), pytest.approx(high), required)


def test_without_limits_the_coding_bounds_a_channel_short_of_full_scale():
    bare = spec()
    # a value codes to round((x - centre) / resolution); the counts -32768 and 32767 are full scale
    assert channel_range(bare, "voltage_2H_v")[:2] == (pytest.approx(500 - 32767.5 * 0.05),
                                                        pytest.approx(500 + 32766.5 * 0.05))
    assert channel_range(bare, "current_2H_a")[:2] == (pytest.approx(-32767.5 * 3e-5), pytest.approx(32766.5 * 3e-5))
    # the bottom count is 0 rpm, a value; the top one full scale; one count of margin either side
    assert channel_range(bare, "speed_rpm")[:2] == (-0.5, 16384 + 32766.5 * 0.5 + 0.5)
    assert channel_range(bare, "true_stack_2H_m")[:2] == (-math.inf, math.inf)
    low, high = channel_range(bare, "current_2H_a")[:2]
    assert not low <= 32767 * 3e-5 <= high and not low <= -32768 * 3e-5 <= high  # saturated counts: refused
    assert low <= 32766 * 3e-5 <= high and low <= -32767 * 3e-5 <= high  # one count short: a measurement


def test_the_limits_array_follows_the_frame_channels_in_order():
    layout = RigLayout.from_spec(IMS)
    limits = frame_limits(IMS, layout.link_channels)
    assert limits.shape == (3, len(layout.link_channels))
    k = layout.link_channels.index("current_2V_a")
    assert limits[:, k].tolist() == pytest.approx([-32767.5 * 3e-5, 32766.5 * 3e-5, 1.0])


@pytest.mark.parametrize("value, code", [
    (0.0, 0), (0.9, 0), (-0.9, 0),  # the bounds are plausible
    (0.9000001, safety.FAULT_IMPLAUSIBLE_INPUT), (-1000.0, safety.FAULT_IMPLAUSIBLE_INPUT),
    (np.nan, safety.FAULT_NON_FINITE_INPUT), (np.inf, safety.FAULT_NON_FINITE_INPUT),
])
def test_the_kernel_screens_a_required_channel(value, code):
    limits = safety.input_limits([-0.9, -1.0], [0.9, 1.0], [True, False])
    assert safety.screen_sample(limits, 0, value) == code


def test_a_nan_on_an_optional_channel_is_not_measured_but_an_infinity_is_a_fault():
    limits = safety.input_limits([-1.0], [1.0], [False])
    assert safety.screen_sample(limits, 0, np.nan) == 0
    assert safety.screen_sample(limits, 0, -np.inf) == safety.FAULT_NON_FINITE_INPUT
    assert safety.screen_sample(limits, 0, 2.0) == safety.FAULT_IMPLAUSIBLE_INPUT


@pytest.mark.parametrize("low, high, message", [
    ([0.0], [1.0, 2.0], "must be 1-D of one length"),
    ([1.0], [0.0], "channel 0: the plausible range needs low <= high"),
    ([np.nan], [1.0], "channel 0: the plausible range needs low <= high"),
])
def test_input_limits_refuse_a_malformed_range(low, high, message):
    with pytest.raises(ValueError, match=message):
        safety.input_limits(low, high, [True] * len(low))


@pytest.mark.parametrize("limits, message", [
    ({"speed_min_rpm": 100.0, "speed_max_rpm": 50.0}, "limits.speed_min_rpm must be < limits.speed_max_rpm"),
    ({"voltage_min_v": 10.0, "voltage_max_v": 10.0}, "limits.voltage_min_v must be < limits.voltage_max_v"),
    ({"current_max_a": 0.0}, "limits.current_max_a must be > 0"),
    ({"displacement_max_m": -1e-4}, "limits.displacement_max_m must be > 0"),
    ({"speed_max_rpm": -5.0}, "limits.speed_max_rpm must be > 0"),
    ({"speed_max_rpm": "fast"}, "limits.speed_max_rpm must be a number"),
    ({"force_max_n": 1.0}, "limits: unknown field 'force_max_n'"),
])
def test_a_bad_limits_table_is_refused_naming_the_field(limits, message):
    with pytest.raises(SpecError, match=message):
        spec(**limits)


def test_a_refusal_reads_as_one_line_with_the_range_and_its_source():
    assert describe_refusal(IMS, "voltage_2H_v", 1100.0) == ("voltage_2H_v = 1100 V, plausible -50..1050 V "
                                                             "([limits])")
    assert describe_refusal(IMS, "angle_rad", np.nan) == "angle_rad = nan rad"
    assert describe_refusal(spec(), "voltage_3H_v", 5000.0) == ("voltage_3H_v = 5000 V, plausible -1138.38..2138.32 "
                                                                "V ([adc] coding)")
