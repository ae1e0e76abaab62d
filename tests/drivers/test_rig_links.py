"""A rig other than the IMS bench over the buses: its DBC generated from its description, the fake DAQ running
its plant, closed-loop FxLMS as in the sim."""

import numpy as np
import pytest

from rt import loop
from rt.build import build
from rt.links import (CAN_RATE_HZ, SERIAL_RATE_HZ, fake_daq_for, link_config, run_against,
                                        unique_channel)
from tests.rigs import two_actuator_rig, write_spec
from rt.links import one_x_amplitude as one_x

SPEED_RPM = 8000.0


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    return write_spec(two_actuator_rig(), tmp_path_factory.mktemp("rig") / "two.toml")


def can_pair(spec_path, **sections):
    cfg = link_config({"name": "can", "interface": "virtual", "channel": unique_channel(), "watchdog_ms": 500.0},
                      CAN_RATE_HZ, model={"spec": spec_path}, **sections)
    return cfg, fake_daq_for(cfg, pace="lockstep")


def serial_pair(spec_path, **sections):
    probe = link_config({"name": "sim"}, SERIAL_RATE_HZ, model={"spec": spec_path})
    daq = fake_daq_for(probe.replace("driver", name="serial"), pace="lockstep")
    cfg = link_config({"name": "serial", "device": daq.device, "watchdog_ms": 500.0}, SERIAL_RATE_HZ,
                      model={"spec": spec_path}, safety={"watchdog_ticks": 25}, **sections)
    return cfg, daq


@pytest.mark.parametrize("pair,rate", [(can_pair, CAN_RATE_HZ), (serial_pair, SERIAL_RATE_HZ)],
                         ids=["can-virtual", "serial-pty"])
def test_fxlms_on_a_two_stack_rig_over_the_link_attenuates_as_in_the_sim(spec_path, pair, rate):
    sections = {"loop": {"duration_s": 3.0},
                "controller": {"mode": "fxlms", "fxlms_on_s": 0.5, "fxlms_mu": 0.2 if rate > 3000 else 0.5}}
    cfg, daq = pair(spec_path, **sections)
    setup, rows, summary, _ = run_against(cfg, daq)
    assert setup.driver.channels == setup.layout.link_channels and setup.layout.actuators == ("left", "up")
    assert setup.driver.input_format.names[-1] == "gauge_left_m"  # the generated DBC's reference channel
    sim = build(cfg.replace("driver", name="sim"))
    loop.run_loop(*sim.kernel_args())
    sim_rows, _ = sim.ring.reader().read()
    ri = setup.layout.ring

    def attenuation(ticks, column):
        before = slice(int(0.1 * rate), int(0.5 * rate))
        after = slice(int(2.25 * rate), int(2.75 * rate))
        return 1 - one_x(ticks[after], column, SPEED_RPM) / one_x(ticks[before], column, SPEED_RPM)

    for column in (ri.true, ri.virtual):  # the gauge of 'left' (through the link) and its virtual displacement
        over_link, in_sim = attenuation(rows, column), attenuation(sim_rows, column)
        assert in_sim > 0.9 and abs(over_link - in_sim) <= 0.05, (column, over_link, in_sim)
    assert np.isnan(rows[:, ri.true + 1]).all()  # 'up' has no gauge on the link: not measured, never invented
    assert summary["link"]["samples_lost"] == 0 and summary["faults"] == []


def test_the_budget_refuses_a_six_stack_rig_at_10_khz_with_both_numbers(tmp_path, capsys):
    from rt.cli import main
    from tests.rigs import six_actuator_rig

    spec = write_spec(six_actuator_rig(), tmp_path / "six.toml")
    (tmp_path / "rig.toml").write_text(f'[model]\nspec = "{spec}"\n')
    assert main(["--driver", "can", "--interface", "virtual", "--channel", unique_channel(), "--rate", "10000",
                 "--config", str(tmp_path / "rig.toml"), "--quiet"]) == 2
    # one sample of 16 channels per 46-byte frame (48 on the bus), both ways, 10 000 times a second
    assert "needs 2.27 s of bus time per s, CAN FD at 1/5 Mbit/s carries 1 s of bus time per s" in capsys.readouterr().err


def test_a_rig_too_large_for_can_fd_still_gets_serial_blocks(tmp_path):
    from drivers.mavlink_serial import serial_formats
    from hil.spec import parse_spec
    from tests.rigs import eight_actuator_rig

    spec = eight_actuator_rig()
    bearing = spec["active_bearings"][0]
    for k in range(6):  # 8 + 6 stacks: 28 V/I channels + 3 = 31 int16, more than a CAN FD frame holds
        spec["active_bearings"].append({**{key: v for key, v in bearing.items() if key != "actuators"},
                                        "name": f"extra{k}", "nodes": [8 + k],
                                        "actuators": [{"name": f"x{k}", "node": 8 + k, "direction": "y"}]})
    daq, command = serial_formats(1, spec=parse_spec(spec))
    assert len(daq.channels) == 31 and daq.size_bytes == 8 + 62 and len(command.channels) == 14
