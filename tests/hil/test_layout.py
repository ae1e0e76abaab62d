"""hil.layout: every layout of a rig from its description, the IMS preset's as the code before it laid them out."""

import pytest

from hil.layout import RigLayout, unit
from hil.presets import preset_path
from hil.spec import Sensor, read_spec

IMS = ("2H", "2V", "3H", "3V")


@pytest.fixture(scope="module")
def ims():
    return RigLayout.from_spec(read_spec(preset_path()))


def test_the_ims_ring_row_is_the_one_recordings_have_always_had_then_its_sensors(ims):
    """The 30 columns of every IMS recording made before the layouts were derived (written out by hand), then the
    12 spec sensors in spec order (the ring carries them since the any-sensor diagnosis)."""
    expected = (["time_s", "speed_rpm", "angle_rad", "zero_mark"] + [f"virtual_{a}_m" for a in IMS]
                + [f"true_{a}_m" for a in IMS] + [f"command_{a}_v" for a in IMS]
                + [f"filtered_voltage_{a}_v" for a in IMS] + ["safety_mode"] + [f"voltage_{a}_v" for a in IMS]
                + [f"current_{a}_a" for a in IMS] + ["input_lost"]
                + ["eddy_a_y", "eddy_a_z", "eddy_b_y", "eddy_b_z"] + [f"strain_{a}" for a in IMS]
                + [f"force_{a}" for a in IMS])
    assert ims.ring_columns == tuple(expected)
    r = ims.ring
    assert (r.virtual, r.true, r.command, r.filtered, r.safety_mode, r.voltage, r.current, r.input_lost, r.sensors,
            r.n_sensors, r.width) == (4, 8, 12, 16, 20, 21, 25, 29, 30, 12, 42)
    units = ims.ring_units()
    assert units[30:34] == ("m",) * 4 and units[34:38] == ("m",) * 4 and units[38:] == ("N",) * 4


def test_the_ims_frames(ims):
    f, link = ims.frame, ims.link_frame
    assert (f.voltage, f.current, f.sensors, f.true, f.width) == (4, 8, 12, 24, 28)  # 12 spec sensors
    # a DAQ delivers the same channels: those its blocks carry, NaN in the others
    assert (link.voltage, link.current, link.sensors, link.true, link.width) == (4, 8, 12, 24, 28)
    assert ims.frame_channels[f.sensors:f.true] == tuple(s.name for s in read_spec(preset_path()).sensors)
    assert ims.link_channels == ims.frame_channels
    assert ims.link_channels[link.true:] == tuple(f"true_stack_{a}_m" for a in IMS)
    assert ims.command_channels == tuple(f"command_{a}_v" for a in IMS)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 8])
def test_any_number_of_actuators_gives_contiguous_groups_in_name_order(n):
    names = tuple(f"act{k}" for k in range(n))
    sensors = (Sensor("probe", "eddy_current", node=3, direction="y"),)
    layout = RigLayout(names, sensors)
    r, f = layout.ring, layout.frame
    for group, start in (("virtual", r.virtual), ("true", r.true), ("command", r.command), ("voltage", r.voltage)):
        suffix = "v" if group in ("command", "voltage") else "m"
        assert layout.ring_columns[start:start + n] == tuple(f"{group}_{a}_{suffix}" for a in names)
    assert r.width == len(layout.ring_columns) == 6 * n + 7 and layout.ring_columns[-1] == "probe"
    assert f.width == len(layout.frame_channels) == 3 * n + 5 and layout.frame_channels[f.sensors] == "probe"
    assert layout.indices(names[::-1]) == list(range(n))[::-1]


def test_bad_names_are_refused_with_the_rigs_actuators():
    layout = RigLayout(("a", "b"))
    with pytest.raises(ValueError, match=r"\[x\].y: unknown actuator 'c' \(actuators: a, b\)"):
        layout.indices(["a", "c"], "[x].y")
    with pytest.raises(ValueError, match="the rig has no actuators"):
        RigLayout(())


def test_a_strain_gauge_block_channel_fills_its_actuators_elongation_and_its_own_column(ims):
    assert ims.block_target("strain_2H_m") == ("true_stack_2H_m", "strain_2H")
    assert ims.block_target("voltage_3V_v") == ("voltage_3V_v",)


def test_a_spec_sensor_goes_on_the_wire_by_its_name_and_unit(ims):
    assert ims.block_target("eddy_a_y_m") == ("eddy_a_y",)
    assert ims.block_target("force_2H_n") == ("force_2H",)
    assert ims.block_target("eddy_a_y") == ()  # on a wire a sensor goes by its wire name only
    assert ims.block_target("eddy_a_y", wire=False) == ("eddy_a_y",)  # a replay's column fills itself
    assert ims.block_target("strain_2H", wire=False) == ("strain_2H",)  # and only itself
    for unknown in ("force_2H_m", "eddy_a_y_n", "strain_9H_m", "eddy_a_y_m_m"):
        assert ims.block_target(unknown) == ()
    adc = read_spec(preset_path()).adc
    assert ims.adc_coding("eddy_a_y_m") == (adc.displacement_resolution_m, 0.0)
    assert ims.adc_coding("force_3V_n") == (adc.force_resolution_n, 0.0)
    assert ims.adc_coding("strain_3V_m") == (adc.strain_resolution_m, 0.0)
    with pytest.raises(ValueError, match="NAME_n of a force sensor"):
        ims.adc_coding("force_3V_m")


def test_units_come_from_the_names():
    assert [unit(n) for n in ("time_s", "voltage_2H_v", "current_a_a", "true_x_m", "speed_rpm", "zero_mark",
                              "safety_mode")] == ["s", "V", "A", "m", "rpm", "1", "dsp.safety.MODE_*"]


def test_describe_lists_every_column_with_its_unit(ims):
    info = ims.describe()
    assert info["actuators"] == list(IMS)
    assert [r["name"] for r in info["ring_and_recording"]] == list(ims.ring_columns)
    forces = [r for r in info["sim_frame"] if r["name"].startswith("force_")]
    assert forces and all(r["unit"] == "N" for r in forces)


def test_the_ims_recording_codings_follow_its_adc_model(ims):
    """Each ring column's (scale, offset), written out from docs/loop.md's table of the compact recording."""
    import math

    import numpy as np

    per_actuator = {"virtual": (1e-9, 0.0), "true": (1e-9, 0.0), "command": (0.05, 500.0),
                    "filtered_voltage": (0.05, 0.0), "voltage": (0.05, 500.0), "current": (3e-5, 0.0)}
    expected = {"time_s": (1e-4, -1.0), "speed_rpm": (0.5, 16384.0), "angle_rad": (2 * math.pi / 65536, math.pi),
                "zero_mark": (1.0, 0.0), "safety_mode": (1.0, 0.0), "input_lost": (1.0, 0.0)}
    for group, coding in per_actuator.items():
        expected.update({f"{group}_{a}_{'m' if group in ('virtual', 'true') else 'a' if group == 'current' else 'v'}":
                         coding for a in IMS})
    expected.update({name: (1e-8, 0.0) for name in ("eddy_a_y", "eddy_a_z", "eddy_b_y", "eddy_b_z")})
    expected.update({f"strain_{a}": (1e-9, 0.0) for a in IMS} | {f"force_{a}": (0.01, 0.0) for a in IMS})
    scales, offsets = ims.recording_codings(10_000.0)
    assert np.isnan(offsets[0])  # time about the first row's (the writer takes it): a DAQ clock starts anywhere
    offsets = np.where(np.isnan(offsets), -1.0, offsets)
    assert len(expected) == len(ims.ring_columns) == scales.shape[0]
    for name, scale, offset in zip(ims.ring_columns, scales, offsets):
        assert (scale, offset) == pytest.approx(expected[name], rel=1e-15, abs=0.0), name
    assert ims.recording_codings(5_000.0)[0][0] == 2e-4  # time in ticks of the loop's rate
    with pytest.raises(ValueError, match="'virtual_2H_m' is no DAQ channel"):
        ims.adc_coding("virtual_2H_m")


def test_a_layout_without_a_rig_description_has_no_adc_coding():
    with pytest.raises(ValueError, match="built without a rig description: no ADC model"):
        RigLayout(IMS).adc_coding("voltage_2H_v")
