"""The rig's spec sensors over every link: a DAQ block that carries them fills their frame and ring columns.

The reference is the fake DAQ's own plant run again from its seed over the commands it applied: each recorded
sensor value must be that plant's reading at the same sample, at the channel's ADC resolution.
"""

import numpy as np
import pytest

from diag.api import diagnose
from diag.phasors import operating_points
from diag.recording import phasor_windows
from drivers.dbc import generate_dbc
from drivers.fake_daq import pty_daq
from hil.config import ConfigError, RigConfig
from hil.layout import SENSOR_RESOLUTIONS
from hil.plant import Plant
from hil.rig import model_rotor, plant_config
from rt.build import build
from rt.links import SERIAL_RATE_HZ, can_setup, fake_daq_for, run_against, serial_config

CARRIED = ("eddy_a_y", "eddy_a_z")  # with them one IMS sample is 13 int16 counts: 2 per CAN FD block, as today


@pytest.fixture(scope="module")
def eddy_dbc(tmp_path_factory):
    path = tmp_path_factory.mktemp("dbc") / "eddy.dbc"
    spec = model_rotor(RigConfig()).spec
    path.write_text(generate_dbc(spec, references=CARRIED))
    return str(path)


def can_pair(dbc):
    cfg = can_setup(driver={"dbc": dbc})
    return cfg, fake_daq_for(cfg, pace="lockstep")


def serial_pair(dbc):
    # 13 channels: 8 + 4 x 26 = 112 bytes per TUNNEL message (5 samples would be 138, over its 128)
    probe = RigConfig().replace("loop", rate_hz=SERIAL_RATE_HZ)
    daq = pty_daq(plant_config(probe, model_rotor(probe)), samples_per_block=4, dbc=dbc, pace="lockstep")
    return serial_config(daq.device, driver={"dbc": dbc, "samples_per_block": 4}), daq


@pytest.mark.parametrize("pair", [can_pair, serial_pair], ids=["can-virtual", "serial-pty"])
def test_the_sensors_a_dbc_names_arrive_as_the_plant_read_them(pair, eddy_dbc):
    cfg, daq = pair(eddy_dbc)
    setup, rows, summary, daq = run_against(cfg, daq)
    layout, ring = setup.layout, setup.layout.ring
    assert summary["link"]["samples_lost"] == 0 and summary["faults"] == []
    # the DAQ's plant again, from its seed, over the commands it applied: its frames are what it sampled
    again = Plant(daq.plant.config)
    frames = again.run(daq.applied_commands)
    index = np.round(rows[:, ring.time] * cfg.loop.rate_hz).astype(np.int64)
    assert index[0] >= 0 and index[-1] < frames.shape[0] and rows.shape[0] > 500
    resolution = SENSOR_RESOLUTIONS["eddy_current"](layout.spec.adc)
    for name in CARRIED:
        expected = np.round(frames[index, again.channel(name)] / resolution) * resolution
        got = rows[:, layout.ring_column(name)]
        assert np.all(np.isfinite(got))
        assert np.max(np.abs(got - expected)) <= 1e-6 * resolution, name
        assert np.std(got) > 10 * resolution  # a moving probe, not a constant that happens to match
    # the channels the block does not carry stay NaN: the other probes, the gauges, the force sensors
    others = [x.name for x in layout.sensors if x.name not in CARRIED]
    assert len(others) == 10
    assert np.all(np.isnan(rows[:, [layout.ring_column(x) for x in others]]))
    assert np.all(np.isnan(rows[:, ring.true:ring.true + ring.actuators]))  # no strain gauge: no reference


def test_a_force_sensors_full_scale_count_is_nan_and_a_gauge_fills_its_column_and_its_stacks_reference(tmp_path):
    """2 samples of 13 channels per CAN FD block at 5 kHz: a strain gauge other than the default and a force
    sensor, whose int16 at 0.01 N holds +-327.67 N, less than the start transient's force at 8000 rpm."""
    dbc = tmp_path / "force.dbc"
    dbc.write_text(generate_dbc(model_rotor(RigConfig()).spec, references=("strain_3V", "force_2H")))
    cfg, daq = can_pair(str(dbc))
    setup, rows, summary, daq = run_against(cfg, daq)
    layout = setup.layout
    again = Plant(daq.plant.config)
    frames = again.run(daq.applied_commands)
    index = np.round(rows[:, 0] * cfg.loop.rate_hz).astype(np.int64)
    force = frames[index, again.channel("force_2H")]
    resolution = SENSOR_RESOLUTIONS["force"](layout.spec.adc)
    clipped = (np.round(force / resolution) <= -32768) | (np.round(force / resolution) >= 32767)
    got = rows[:, layout.ring_column("force_2H")]
    assert 0 < clipped.sum() < 0.1 * rows.shape[0]  # the transient clips, the steady run does not
    assert np.array_equal(np.isnan(got), clipped)  # a clipped reading is no reading
    assert np.max(np.abs(got[~clipped] - np.round(force[~clipped] / resolution) * resolution)) <= 1e-6 * resolution
    # the fake DAQ's gauge reads its stack's noise-free elongation, clipped at +-32.8 um (the stop ramp's 0 V
    # end): its stack's reference keeps the clipped value (hil.plausibility), the gauge's own column is NaN there
    counts = np.round(frames[:, again.channel("true_stack_3V_m")] / 1e-9)
    gauge = np.clip(counts, -32768, 32767)[index] * 1e-9
    gauge_clipped = (counts[index] <= -32768) | (counts[index] >= 32767)
    assert 0 < gauge_clipped.sum() and not gauge_clipped[:rows.shape[0] // 2].any()
    assert np.max(np.abs(rows[:, layout.ring_column("true_3V_m")] - gauge)) <= 1e-6 * 1e-9
    own = rows[:, layout.ring_column("strain_3V")]
    assert np.array_equal(np.isnan(own), gauge_clipped)
    assert np.max(np.abs(own[~gauge_clipped] - gauge[~gauge_clipped])) <= 1e-6 * 1e-9
    # counted as the blocks arrive, the last ones after the loop's last row included
    force_counts = np.round(frames[:, again.channel("force_2H")] / resolution)
    every = ((force_counts <= -32768) | (force_counts >= 32767)).sum() + ((counts <= -32768) | (counts >= 32767)).sum()
    assert clipped.sum() + gauge_clipped.sum() <= summary["link"]["events"]["sensor_full_scale"] <= every
    assert np.all(np.isnan(rows[:, layout.ring_column("true_2H_m")]))  # the default gauge is not sent


def test_a_live_diagnosis_on_sensors_the_link_does_not_carry_is_refused_before_the_run(eddy_dbc):
    # the link's watchdog left to the build to derive, as a user's config does
    cfg = can_setup(diagnosis={"sensors": "eddy_current"}, driver={"watchdog_ms": 0.0})  # the default DBC: none
    with pytest.raises(ConfigError, match=r"\[diagnosis\].sensors: eddy_a_y, eddy_a_z, eddy_b_y, eddy_b_z: the can "
                                          r"driver's blocks do not carry them .*rt-layout --references NAMES"):
        build(cfg)
    half = can_setup(diagnosis={"sensors": "eddy_current"}, driver={"dbc": eddy_dbc})
    with pytest.raises(ConfigError, match=r"sensors: eddy_b_y, eddy_b_z: the can driver's blocks do not carry them"):
        build(half)
    # the stacks' references too: a block without strain gauges has none
    no_gauge = can_setup(diagnosis={"sensors": "true"}, driver={"dbc": eddy_dbc, "watchdog_ms": 0.0})
    with pytest.raises(ConfigError, match=r"sensors: true_2H_m, true_2V_m, true_3H_m, true_3V_m: the can driver's "
                                          r"blocks do not carry them"):
        build(no_gauge)
    serial = serial_config("/dev/null", diagnosis={"sensors": "force_2H"})
    with pytest.raises(ConfigError, match=r"sensors: force_2H: the serial driver's blocks do not carry it"):
        build(serial)


def eddy_points_over_can(dbc, gmm, deg, seed, speeds_rpm=(8000.0, 10000.0), dwell_s=1.0):
    """(model, operating points of the two probes) of an open-loop run over the virtual CAN bus at 5 kHz."""
    seconds = len(speeds_rpm) * dwell_s
    cfg = can_setup(driver={"dbc": dbc}, loop={"duration_s": seconds + 0.5, "ring_seconds": seconds + 1.0},
                    sim={"steps_rpm": list(speeds_rpm), "dwell_s": dwell_s, "seed": seed,
                         "unbalances": [{"plane": "ring2", "gmm": gmm, "deg": deg}]})
    setup, rows, summary, _ = run_against(cfg, fake_daq_for(cfg, pace="lockstep"))
    assert summary["link"]["samples_lost"] == 0 and summary["faults"] == []
    windows = phasor_windows(rows, list(setup.ring.columns), setup.config, ",".join(CARRIED), 16, setup.rotor)
    points, _ = operating_points(windows, bin_rpm=100.0, max_spread_rpm=10.0)
    return setup.rotor, points


def test_an_unbalance_is_found_from_two_eddy_current_probes_carried_over_can(eddy_dbc):
    """The any-sensor issue's bound for a sensor kind (3 % / 2 deg, located), through a CAN DAQ's blocks."""
    _, reference = eddy_points_over_can(eddy_dbc, 0.0, 0.0, seed=5)
    rotor, case = eddy_points_over_can(eddy_dbc, 100.0, 60.0, seed=6)
    assert len(case) == len(reference) == 2
    found = diagnose(case, reference, model=rotor, method="ls", sensors=",".join(CARRIED))
    assert found["channels"] == list(CARRIED)
    assert found["located"] and found["location"] == "ring2"
    assert abs(found["magnitude_gmm"] / 100.0 - 1) < 0.03
    assert abs((found["phase_deg"] - 60.0 + 180.0) % 360.0 - 180.0) < 2.0
