"""One implausible sample over every link: a fault in that tick, the commands at the offset, the reason naming it.

The sim's matrix of channels and sizes (10x and 1e6x each range, then FxLMS converging again after a clear)
is tests/rt/test_loop.py's; here the same refusal over the real links, each with what its coding carries:
a full-precision replay and shared memory carry any float64 (1000 A, 1e6 A arrive as written), CAN and serial
carry 16-bit counts, so a DAQ's converter clips a spike to full scale, which the rig PC refuses as saturated.
"""

import json

import h5py
import numpy as np
import pytest

from dsp import safety
from hil.daq import FaultPlan
from hil.presets import preset_path
from hil.recording_file import COUNT_HIGHEST, encode_counts, open_recording
from rt.build import build
from rt.cli import main
from rt.runner import run_against_daq
from rt.links import can_setup, fake_daq_for, serial_config
from tests.drivers.test_link_drivers import serial_pair
from tests.drivers.test_replay import record
from tests.drivers.test_shm_link import RATE_HZ, daq_for, shm_config, shm_path  # noqa: F401 - shm_path: fixture
from rt.links import one_x_amplitude as one_x

OFFSET_V = 500.0


def faulted_rows(setup, rows, fault_tick):
    """The ring rows from the faulting tick to the stop ramp, by the DAQ's sample index."""
    index = np.round(rows[:, 0] * setup.config.loop.rate_hz).astype(int)
    after = rows[index >= fault_tick]
    return after[after[:, setup.layout.ring.safety_mode] == safety.MODE_FAULT]


def test_a_replayed_recording_with_one_current_sample_at_1000_a_faults_in_that_tick(tmp_path, capsys):
    """The issue's case: one current_2H_a sample of 1000 A in a full-precision recording, PPF and FxLMS on."""
    columns, ticks, _ = record(tmp_path / "sim.h5")
    bad = ticks.copy()
    bad[1200, columns.index("current_2H_a")] = 1000.0
    with h5py.File(tmp_path / "sim.h5", "r") as source, h5py.File(tmp_path / "bad.h5", "w") as handle:
        for key in ("rate_hz", "config"):
            handle.attrs[key] = source.attrs[key]
        handle.create_dataset("ticks", data=bad).attrs["columns"] = columns
    status = main(["--driver", "replay", "--recording", str(tmp_path / "bad.h5"), "--replay-pace", "fast",
                   "--controller", "ppf+fxlms", "--fxlms-on", "0.05", "--quiet", "--record",
                   str(tmp_path / "replay.h5"), "--record-precision", "full"])
    out = capsys.readouterr().out
    assert status == 1
    assert ("FAULT at tick 1200 (0.1200 s): input sample outside its plausible range: current_2H_a = 1000 A, "
            "plausible -0.983025..0.982995 A ([adc] coding)") in out
    replayed = open_recording(tmp_path / "replay.h5")
    rows = replayed.ticks()
    mode, commands = rows[:, columns.index("safety_mode")], rows[:, columns.index("command_2H_v"):][:, :4]
    assert mode[1199] == safety.MODE_RUN and mode[1200] == safety.MODE_FAULT
    held = rows[(mode == safety.MODE_FAULT)]
    assert np.all(np.abs(held[200:, columns.index("command_2H_v")] - OFFSET_V) < 1e-9)
    # the chain never took it in: 1000 A for one tick would put some 7 mm of charge-scaled displacement there
    virtual = rows[:, columns.index("virtual_2H_m")]
    assert np.max(np.abs(virtual[1200:1400])) <= 2.0 * np.max(np.abs(virtual[1000:1200]))
    assert np.all(np.isfinite(commands))


def test_a_compact_replay_faults_on_a_count_at_its_coding_s_limit(tmp_path, capsys):
    """A compact recording stores int32 counts at the ADC's scale: 1e6 A is beyond them, so its writer stores the
    highest finite count (and counts it saturated); the replay reads that count back as about 64 kA, which is
    refused in its tick like any value out of range."""
    columns, _, _ = record(tmp_path / "sim.h5", precision="compact")
    (part,) = (tmp_path / "sim.h5.parts").glob("part-*.h5")
    k = columns.index("current_2H_a")
    with h5py.File(part, "r+") as handle:
        ticks = handle["ticks"]
        scale, offset = float(ticks.attrs["scale"][k]), float(ticks.attrs["offset"][k])
        counts, saturated = encode_counts(np.array([[1.0e6]]), np.array([scale]), np.array([offset]))
        assert counts[0, 0] == COUNT_HIGHEST and saturated[0] == 1  # what the writer stores for 1e6 A
        ticks[1200, k] = counts[0, 0]
    at_limit = offset + scale * COUNT_HIGHEST  # 0.98 A over 2**15 counts, times 2**31: about 64 kA
    assert 6.0e4 < at_limit < 7.0e4
    status = main(["--driver", "replay", "--recording", str(tmp_path / "sim.h5"), "--replay-pace", "fast",
                   "--controller", "fxlms", "--fxlms-on", "0.05", "--quiet", "--summary-json",
                   str(tmp_path / "replay.json")])
    out = capsys.readouterr().out
    assert status == 1
    assert (f"FAULT at tick 1200 (0.1200 s): input sample outside its plausible range: current_2H_a = "
            f"{at_limit:g} A, plausible -0.983025..0.982995 A ([adc] coding)") in out, out
    summary = json.loads((tmp_path / "replay.json").read_text())
    assert summary["samples_refused"] == 1 and len(summary["faults"]) == 1


def link_run(cfg, daq, **build_options):
    setup = build(cfg, **build_options)
    run = run_against_daq(setup, daq)
    rows, _ = setup.ring.reader().read()
    return setup, rows, run.summary()


@pytest.fixture
def rig_without_limits(tmp_path):
    """The IMS preset without its [limits]: the [adc] coding alone bounds each channel."""
    text = preset_path("ims_testbench").read_text()
    spec = tmp_path / "no_limits.toml"
    spec.write_text(text[:text.index("[limits]")])
    return str(spec)


# a spike and what the rig PC must say of it: a current (the preset states no current limit: the coding, short of
# full scale, refuses the clipped count) or a voltage, by the preset's [limits] or, a rig stating none, the coding
CURRENT = ("current_2H_a", 1000.0, f"current_2H_a = {32767 * 3e-5:.6g} A, plausible {-32767.5 * 3e-5:.6g}.."
           f"{32766.5 * 3e-5:.6g} A ([adc] coding)")
VOLTAGE = ("voltage_2H_v", 5000.0, f"voltage_2H_v = {500 + 32767 * 0.05:.6g} V, plausible -50..1050 V ([limits])")
VOLTAGE_BARE = ("voltage_2H_v", 5000.0, f"voltage_2H_v = {500 + 32767 * 0.05:.6g} V, plausible "
                f"{500 - 32767.5 * 0.05:.6g}..{500 + 32766.5 * 0.05:.6g} V ([adc] coding)")


@pytest.mark.parametrize("link, stated, spike", [("can-virtual", True, CURRENT), ("serial-pty", True, CURRENT),
                                                 ("can-virtual", True, VOLTAGE), ("can-virtual", False, VOLTAGE_BARE)])
def test_a_spike_clipped_to_full_scale_on_a_counted_link_faults_in_that_tick(link, stated, spike, rig_without_limits):
    """A DAQ whose input saw 1000 A or 5000 V: its converter clips to full scale (+32767 counts), and the rig PC
    faults at that very sample and holds the offset: a saturated count is no measurement, and a voltage beyond
    the amplifiers' stated range none either."""
    channel, value, reason = spike
    block = 300 if link == "can-virtual" else 60  # well inside the 0.4 s run at either rate and block length
    plan = FaultPlan(spike_at_block=block, spike_channel=channel, spike_value=value)
    controller = {"mode": "fxlms", "fxlms_on_s": 0.0, "fxlms_mu": 0.2}
    sim = {} if stated else {"spec": rig_without_limits}
    if link == "can-virtual":
        cfg = can_setup(loop={"duration_s": 0.4}, controller=controller, sim=sim)
        daq = fake_daq_for(cfg, pace="lockstep", faults=plan)
    else:
        cfg, daq = serial_pair(plan, loop={"duration_s": 0.4}, controller=controller)
    setup, rows, summary = link_run(cfg, daq)
    spiked = block * daq.samples
    assert daq.injected["spikes"] == 1 and daq.saturated >= 1
    fault = summary["faults"][0]
    assert fault["tick"] == spiked and not fault["cleared"]
    assert reason in fault["reason"], fault["reason"]
    assert summary["samples_refused"] == 1
    held = faulted_rows(setup, rows, spiked)
    ri = setup.layout.ring
    assert held.shape[0] > 100 and np.all(np.abs(held[100:, ri.command:ri.command + 4] - OFFSET_V) < 1e-9)


def test_shared_memory_carries_1e6_a_as_written_and_after_a_clear_fxlms_converges_again(shm_path):  # noqa: F811
    """Shared memory has no converter between the DAQ's float64 and the loop: 1e6 A arrives. Refused in its tick;
    after a clear 0.1 s later the chain restarts from rest and FxLMS converges again: its residual 1X at the end
    of the run within 5 % of the undisturbed run's."""
    cfg = shm_config(shm_path, 6.1, controller={"mode": "fxlms", "fxlms_on_s": 0.0}, loop={"ring_seconds": 6.5})
    clean_daq = daq_for(cfg, pace="lockstep")
    clean_setup, clean, clean_summary = link_run(cfg, clean_daq)
    spiked_at, cleared_at = 300, 1300
    plan = FaultPlan(spike_at_block=spiked_at, spike_channel="current_2H_a", spike_value=1e6)
    setup, rows, summary = link_run(cfg, daq_for(cfg, pace="lockstep", faults=plan), clear_tick=cleared_at)
    ri = setup.layout.ring
    index = np.round(rows[:, 0] * RATE_HZ).astype(int)
    assert summary["faults"] == []  # the test hook's clear (clear_tick) leaves nothing latched at the end
    at = np.flatnonzero(index == spiked_at)[0]
    assert rows[at - 1, ri.safety_mode] == safety.MODE_RUN
    assert rows[at, ri.current] == 1e6 and rows[at, ri.safety_mode] == safety.MODE_FAULT
    assert np.all(np.abs(rows[at + 200:np.flatnonzero(index == cleared_at)[0], ri.command:ri.command + 4]
                         - OFFSET_V) < 1e-9)
    assert clean_summary["faults"] == [] and summary["samples_refused"] == 1
    # the last second before the stop ramp in both: FxLMS has adapted from rest for 6 s in the undisturbed run and
    # for 5.87 s since the clear (which zeroes its weights) in the spiked one; the DAQ's seeded noise is the same
    clean_index = np.round(clean[:, 0] * RATE_HZ).astype(int)
    for a in range(2):  # the FxLMS's actuators 2H and 2V, their strain gauges
        residual = one_x(rows[(index >= 50_000) & (index < 60_000)], ri.true + a, 8000.0)
        clean_residual = one_x(clean[(clean_index >= 50_000) & (clean_index < 60_000)], ri.true + a, 8000.0)
        assert abs(residual - clean_residual) <= 0.05 * clean_residual, (a, residual, clean_residual)
