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
