"""The DBC file and the block format agree: cantools decodes what drivers.wire encodes, and back."""

import numpy as np
import pytest

from drivers.dbc import IMS_DBC, block_format, load_database
from drivers.wire import WireFormatError


@pytest.fixture(scope="module")
def database():
    return load_database()


def test_the_ims_frames_are_can_fd_and_fit(database):
    daq = database.get_message_by_name("DAQ_BLOCK")
    command = database.get_message_by_name("COMMAND_BLOCK")
    assert daq.is_fd and command.is_fd
    layout = block_format(daq)
    assert layout.samples == 2 and len(layout.channels) == 12 and layout.size_bytes == 60 <= daq.length
    assert block_format(command).names == ("command_2H_v", "command_2V_v", "command_3H_v", "command_3V_v")


def test_cantools_decodes_what_wire_encodes_and_encodes_the_same_bytes(database):
    daq = database.get_message_by_name("DAQ_BLOCK")
    layout = block_format(daq)
    rng = np.random.default_rng(0)
    low, high = layout.limits()
    values = rng.uniform(low + 0.1 * (high - low), high - 0.1 * (high - low), (2, 12))
    data = layout.encode(values, seq=41, first_sample=123456)
    decoded = daq.decode(data + bytes(daq.length - len(data)), decode_choices=False)
    assert decoded["seq"] == 41 and decoded["first_sample"] == 123456 and decoded["samples"] == 2
    _, _, exact = layout.decode(data)
    for s in range(2):
        for c, name in enumerate(layout.names):
            assert decoded[f"s{s}_{name}"] == pytest.approx(exact[s, c], rel=1e-12, abs=1e-15)
    again = daq.encode(decoded, scaling=True, padding=False, strict=False)
    assert again[:len(data)] == data


def test_a_dbc_that_disagrees_with_the_block_layout_is_refused(database, tmp_path):
    text = IMS_DBC.read_text().replace("SG_ s1_current_2H_a : 320|16@1- (3e-05,0.0)", "SG_ s1_current_2H_a : 320|16@1- (2e-05,0.0)")
    assert "(2e-05,0.0)" in text
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(WireFormatError, match="s1_current_2H_a must start at bit 320 with the scale and offset of sample 0"):
        block_format(load_database(bad).get_message_by_name("DAQ_BLOCK"))


# -- the DBC from the rig description ------------------------------------------------------------------------

def test_the_shipped_ims_dbc_is_what_the_generator_writes_for_the_ims_preset():
    from drivers.dbc import generate_dbc
    from hil.presets import preset_path
    from hil.spec import read_spec

    assert generate_dbc(read_spec(preset_path()), version="rotorsense-ims-daq-1") == IMS_DBC.read_text()


def test_the_dbc_codings_follow_the_rig_descriptions_adc_model():
    import dataclasses

    from drivers.dbc import channel_codings
    from hil.presets import preset_path
    from hil.spec import read_spec

    ims = read_spec(preset_path())
    finer = dataclasses.replace(ims, adc=dataclasses.replace(ims.adc, voltage_resolution_v=0.02,
                                                             current_resolution_a=1e-5))
    inputs, commands = channel_codings(finer)
    by_name = {c.name: (c.scale, c.offset) for c in inputs + commands}
    assert by_name["voltage_2H_v"] == by_name["command_3V_v"] == (0.02, 500.0)
    assert by_name["current_3H_a"] == (1e-5, 0.0) and by_name["speed_rpm"] == (0.5, 16384.0)


@pytest.mark.parametrize("make, samples, channels", [("two", 3, 8), ("six", 1, 16)])
def test_a_rigs_dbc_carries_its_actuators_and_the_first_strain_gauge(make, samples, channels):
    """Channels: voltage and current per stack, angle, speed, zero mark, the first stack's gauge; samples: as
    many int16 samples as fit 64 bytes after the 8-byte header and the 4-byte CRC (two: 3 x 16 = 48 <= 52)."""
    from drivers.dbc import generate_dbc, load_dbc_text
    from hil.spec import parse_spec
    from tests.rigs import six_actuator_rig, two_actuator_rig

    spec = parse_spec({"two": two_actuator_rig, "six": six_actuator_rig}[make]())
    n = len(spec.actuators)
    assert channels == 2 * n + 3 + 1
    fit = (64 - 8 - 4) // (channels * 2)  # header 8 bytes, CRC 4, int16 counts
    database = load_dbc_text(generate_dbc(spec))
    daq = block_format(database.get_message_by_name("DAQ_BLOCK"))
    command = block_format(database.get_message_by_name("COMMAND_BLOCK"))
    assert daq.samples == fit == samples and len(daq.channels) == channels
    assert daq.names[-1] == f"gauge_{spec.actuator_names[0]}_m"
    assert command.names == tuple(f"command_{a}_v" for a in spec.actuator_names)


def test_blocks_that_do_not_fit_the_rig_are_refused_naming_what_differs():
    from drivers.dbc import check_against_layout, channel_codings
    from drivers.wire import BlockFormat
    from hil.layout import RigLayout
    from hil.spec import parse_spec
    from tests.rigs import two_actuator_rig

    spec = parse_spec(two_actuator_rig())
    layout = RigLayout.from_spec(spec)
    inputs, commands = channel_codings(spec)
    check_against_layout(BlockFormat(inputs, 1), BlockFormat(commands, 1), layout)  # its own blocks fit
    ims = load_database()
    ims_daq, ims_command = (block_format(ims.get_message_by_name(m)) for m in ("DAQ_BLOCK", "COMMAND_BLOCK"))
    with pytest.raises(WireFormatError, match=r"DAQ_BLOCK channel 'voltage_2H_v' is not a channel of the rig"):
        check_against_layout(ims_daq, ims_command, layout)
    with pytest.raises(WireFormatError, match=r"DAQ_BLOCK lacks 'current_up_a'"):
        check_against_layout(BlockFormat(inputs[:3] + inputs[4:], 1), BlockFormat(commands, 1), layout)
    with pytest.raises(WireFormatError, match=r"COMMAND_BLOCK carries \['command_up_v', 'command_left_v'\]"):
        check_against_layout(BlockFormat(inputs, 1), BlockFormat(commands[::-1], 1), layout)


def test_a_rig_too_large_for_one_can_fd_frame_is_refused_with_the_reason():
    from drivers.dbc import generate_dbc
    from hil.spec import parse_spec
    from tests.rigs import six_actuator_rig

    spec = six_actuator_rig()
    bearing = spec["active_bearings"][0]
    for k in range(12):  # 6 + 12 stacks: 36 V/I channels + 4 = 40 int16 = 80 bytes, more than 64
        spec["active_bearings"].append({**{k: v for k, v in bearing.items() if k != "actuators"},
                                        "name": f"extra{k}", "nodes": [8 + k],
                                        "actuators": [{"name": f"x{k}", "node": 8 + k, "direction": "y"}]})
    with pytest.raises(WireFormatError, match="one sample of 40 channels does not fit a 64-byte CAN FD frame"):
        generate_dbc(parse_spec(spec))


def test_spec_sensors_go_on_the_wire_by_their_wire_names_and_each_frame_channel_is_filled_once():
    from drivers.dbc import channel_codings, check_against_layout
    from drivers.wire import BlockFormat, ChannelCoding
    from hil.config import RigConfig
    from hil.layout import RigLayout
    from hil.rig import model_rotor

    spec = model_rotor(RigConfig()).spec
    layout = RigLayout.from_spec(spec)
    inputs, commands = channel_codings(spec, ("eddy_b_z", "force_3H", "strain_2V"))
    assert [c.name for c in inputs[-3:]] == ["eddy_b_z_m", "force_3H_n", "strain_2V_m"]
    assert [(c.scale, c.offset) for c in inputs[-3:]] == [(1e-8, 0.0), (0.01, 0.0), (1e-9, 0.0)]  # docs/loop.md's [adc]
    check_against_layout(BlockFormat(inputs, 1), BlockFormat(commands, 1), layout)
    with pytest.raises(WireFormatError, match=r"reference 'eddy_b_z_m' is not a sensor of the spec"):
        channel_codings(spec, ("eddy_b_z_m",))
    with pytest.raises(WireFormatError, match=r"references name a sensor twice"):
        channel_codings(spec, ("force_3H", "force_3H"))
    base, _ = channel_codings(spec, ())
    # a gauge and its stack's reference both sent: two block channels for one frame channel
    both = base + (ChannelCoding("strain_2V_m", 1e-9, 0.0), ChannelCoding("true_stack_2V_m", 1e-9, 0.0))
    with pytest.raises(WireFormatError, match=r"DAQ_BLOCK channels 'strain_2V_m' and 'true_stack_2V_m' both fill "
                                              r"'true_stack_2V_m'"):
        check_against_layout(BlockFormat(both, 1), BlockFormat(commands, 1), layout)
    # on a wire a spec sensor goes by its wire name only: a bare name is refused, not read another way
    bare = base + (ChannelCoding("eddy_b_z", 1e-8, 0.0),)
    with pytest.raises(WireFormatError, match=r"DAQ_BLOCK channel 'eddy_b_z' is not a channel of the rig"):
        check_against_layout(BlockFormat(bare, 1), BlockFormat(commands, 1), layout)


def test_a_dbc_file_cantools_cannot_read_or_without_the_rigs_frames_is_one_wire_error(tmp_path):
    from drivers.canbus import formats

    (tmp_path / "bad.dbc").write_text("garbage\n")
    with pytest.raises(WireFormatError, match=r"bad.dbc: not a DBC file cantools reads"):
        formats(str(tmp_path / "bad.dbc"))
    text = IMS_DBC.read_text().replace("DAQ_BLOCK", "OTHER_BLOCK")
    (tmp_path / "other.dbc").write_text(text)
    with pytest.raises(WireFormatError, match=r"other.dbc: no frame 'DAQ_BLOCK'"):
        formats(str(tmp_path / "other.dbc"))
