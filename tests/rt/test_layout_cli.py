"""rt-layout: the layouts and wire frames of a rig description, printed for review; the DBC written."""

import json

import pytest

from drivers.dbc import block_format, load_database
from rt.layout_cli import main
from tests.rigs import six_actuator_rig, write_spec


def test_the_ims_preset_at_5_khz_fits_can_fd_but_not_serial(capsys):
    assert main(["--rate", "5000"]) == 0
    out = capsys.readouterr().out
    assert "rig 'IMS rotor test bench' at 5000 Hz: 4 actuators, 12 sensors" in out
    assert "ring row = recording row: 42 columns" in out and "   20  safety_mode" in out
    assert "   41  force_3V" in out  # the spec sensors after the stacks' columns
    assert "can: 2 samples per block, input 60 bytes" in out and "command 28 bytes; fits" in out
    assert "serial: 5 samples per block, input 128 bytes" in out and "DOES NOT FIT" in out


def test_json_and_the_dbc_of_a_six_stack_rig(tmp_path, capsys):
    spec = write_spec(six_actuator_rig(), tmp_path / "six.toml")
    assert main([spec, "--rate", "2000", "--json", "--dbc", str(tmp_path / "six.dbc"), "--references", ""]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [a["name"] for a in info["actuators"]] == ["M_y", "M_z", "A_y", "A_z", "B_y", "B_z"]
    assert info["actuators"][0]["bearing"] == "mid-span bearing" and info["actuators"][2]["node"] == 50
    assert len(info["ring_and_recording"]) == 6 * 6 + 6 + len(info["sensors"])
    assert [c["name"] for c in info["ring_and_recording"][6 * 6 + 6:]] == [s["name"] for s in info["sensors"]]
    assert info["links"]["can"]["input_channels"][-1] == "zero_mark"  # no reference channel asked for
    daq = block_format(load_database(tmp_path / "six.dbc").get_message_by_name("DAQ_BLOCK"))
    assert daq.names == tuple(info["links"]["can"]["input_channels"])


@pytest.mark.parametrize("argv, message", [
    (["no_such_rig"], "no preset 'no_such_rig'"),
    (["--references", "strain_9X"], "reference 'strain_9X' is not a sensor of the spec"),
    (["--samples", "3"], "3 samples per block do not fit a CAN FD frame: at most 2"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_the_shm_contract_and_its_sha256_for_a_c_daq(capsys):
    """What a DAQ written in C needs for the header: rt-layout prints the contract and its SHA-256, which is
    hashlib's of the contract text built here from the printed channels (docs/wire-formats.md's format)."""
    import hashlib

    assert main(["--rate", "10000", "--json"]) == 0
    shm = json.loads(capsys.readouterr().out)["links"]["shm"]
    text = (f"rotorsense shared memory v1\nrate_hz 10000\ninput {','.join(shm['input_channels'])}\n"
            f"command {','.join(shm['command_channels'])}\n")
    assert shm["contract_text"] == text
    assert shm["contract_sha256"] == hashlib.sha256(text.encode()).hexdigest()
    # 3 + 28 + 1 words (the link frame's 28 channels, the spec sensors among them): 32; 3 + 4 + 1 -> 8
    assert shm["input_slot_bytes"] == 8 * 32 and shm["command_slot_bytes"] == 8 * 8
    assert main([]) == 0
    assert f"contract sha256 {shm['contract_sha256']} of:" in capsys.readouterr().out
