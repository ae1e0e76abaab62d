"""The can and serial drivers against the fake DAQ: exact loss accounting, safe state, closed loop, budget."""

import json
import re
import time

import numba
import numpy as np
import pytest

from drivers import rings
from drivers.can_errors import (CRTL_RX_PASSIVE, CRTL_TX_WARNING, ERR_BUSOFF, ERR_CRTL, ERR_RESTARTED,
                                decode_error_frame, error_frame_bytes)
from drivers.fake_daq import pty_daq
from hil.daq import FaultPlan
from hil.recording_file import open_recording
from dsp import safety
from rt import loop
from hil.rig import model_rotor, plant_config, rig_layout
from rt.cli import main
from hil.config import CLOSED_LOOP_FIT_AMPLITUDES_V, RigConfig
from rt.links import (CAN_RATE_HZ, SERIAL_RATE_HZ, can_setup, fake_daq_for, run_against,
                                        serial_config)
from rt.links import one_x_amplitude as one_x

OFFSET_V = 500.0
FAULTS = FaultPlan(drop_every=7, duplicate_every=11, reorder_every=17, corrupt_every=13)

IMS = rig_layout(model_rotor(RigConfig())).ring  # the IMS preset's ring columns


def serial_pair(faults=FaultPlan(), **sections):
    probe = RigConfig().replace("loop", rate_hz=SERIAL_RATE_HZ)
    daq = pty_daq(plant_config(probe, model_rotor(probe)), pace="lockstep", faults=faults)
    return serial_config(daq.device, **sections), daq


def can_pair(faults=FaultPlan(), **sections):
    cfg = can_setup(**sections)
    return cfg, fake_daq_for(cfg, pace="lockstep", faults=faults)


def expected_counts(daq, driver):
    """What the driver must have counted, from the injector's log of the blocks before the last one it took
    (the DAQ may have injected more after the loop had stopped reading)."""
    seen = driver._sequence.next_sample
    done = {kind: sum(1 for first, k in daq.injection_log if k == kind and first < seen)
            for kind in ("dropped", "corrupted", "reordered", "duplicated")}
    return {"samples_lost": (done["dropped"] + done["corrupted"] + done["reordered"]) * daq.samples,
            "duplicates": done["duplicated"], "late": done["reordered"], "crc_failures": done["corrupted"]}


@pytest.mark.parametrize("pair", [can_pair, serial_pair], ids=["can-virtual", "serial-pty"])
def test_every_injected_fault_is_counted_exactly_and_the_time_axis_never_shifts(pair):
    cfg, daq = pair(FAULTS)
    setup, rows, summary, daq = run_against(cfg, daq)
    link = summary["link"]
    assert all(daq.injected[k] > 0 for k in ("dropped", "duplicated", "reordered", "corrupted"))
    expected = expected_counts(daq, setup.driver)
    assert {k: link[k] for k in expected} == expected
    assert all(v > 0 for v in expected.values())
    assert link["fault"] is None and summary["faults"] == []
    # one ring row per DAQ sample: the time axis is the sample index, lost samples marked, never skipped
    rate = cfg.loop.rate_hz
    index = np.round(rows[:, 0] * rate)
    assert np.array_equal(np.diff(index), np.ones(rows.shape[0] - 1))
    lost = rows[:, IMS.input_lost] == 1
    # the DAQ went on sending until it was stopped: compare with the gaps before the loop's last sample
    last = index[-1]
    assert lost.sum() == sum(n for first, n in setup.driver.gap_log if first <= last) > 0
    assert np.isnan(rows[lost, 4:12]).all() and np.isfinite(rows[~lost, 4:8]).all()
    assert np.isfinite(rows[:, 12:16]).all()


@pytest.mark.parametrize("pair,rate", [(can_pair, CAN_RATE_HZ), (serial_pair, SERIAL_RATE_HZ)],
                         ids=["can-virtual", "serial-pty"])
def test_closed_loop_fxlms_over_the_link_attenuates_as_the_sim_driver_does(pair, rate):
    """The FxLMS demo (2H/2V, 8000 rpm) over the bus, the fake DAQ running the plant: within 5 % of the sim."""
    sections = {"loop": {"duration_s": 3.0},
                "controller": {"mode": "fxlms", "fxlms_on_s": 0.5, "fxlms_mu": 0.2 if rate > 3000 else 0.5}}
    cfg, daq = pair(**sections)
    _, rows, summary, _ = run_against(cfg, daq)
    sim_cfg = cfg.replace("driver", name="sim")
    from rt.build import build

    sim = build(sim_cfg)
    loop.run_loop(*sim.kernel_args())
    sim_rows, _ = sim.ring.reader().read()

    def attenuation(ticks, column):
        before = slice(int(0.1 * rate), int(0.5 * rate))
        after = slice(int(2.25 * rate), int(2.75 * rate))
        return 1 - one_x(ticks[after], column, 8000.0) / one_x(ticks[before], column, 8000.0)

    for column in (8, 4):  # true 2H (the strain gauge, through the link) and virtual 2H
        over_link, in_sim = attenuation(rows, column), attenuation(sim_rows, column)
        assert in_sim > 0.9 and abs(over_link - in_sim) <= 0.05, (column, over_link, in_sim)
    assert summary["link"]["samples_lost"] == 0 and summary["faults"] == []


def test_bus_off_takes_the_actuators_to_the_offset_within_one_tick_on_both_sides():
    cfg, daq = can_pair(FaultPlan(bus_off_at_block=600, bus_off_s=0.3), loop={"duration_s": 0.5},
                        controller={"mode": "fxlms", "fxlms_on_s": 0.0, "fxlms_mu": 0.2})
    setup, rows, summary, daq = run_against(cfg, daq)
    link = summary["link"]
    assert link["events"]["bus_off"] == 1 and link["events"]["restarted"] == 1
    assert "bus_off" in link["fault"]
    fault = summary["faults"][0]
    assert fault["reason"] == safety.FAULT_NAMES[safety.FAULT_LINK]
    index = np.round(rows[:, 0] * cfg.loop.rate_hz).astype(int)
    before = rows[index < fault["tick"]]
    after = rows[index >= fault["tick"]]
    assert np.max(np.abs(before[-50:, 12:16] - OFFSET_V)) > 0.01  # the FxLMS was acting
    assert np.all(after[:, IMS.safety_mode] != safety.MODE_RUN)
    held = after[after[:, IMS.safety_mode] == safety.MODE_FAULT]  # up to the stop ramp at the end
    assert held.shape[0] > 100 and np.all(held[:, 12:16] == OFFSET_V)  # from the first tick after the fault
    # the DAQ's side: from the bus-off on, its stacks get the offset
    applied = daq.applied_commands
    assert daq.safe_from_sample == 600 * daq.samples
    assert np.all(applied[daq.safe_from_sample + daq.samples:] == OFFSET_V)


def test_a_stall_beyond_the_watchdog_latches_a_link_fault_and_the_time_axis_stays():
    cfg, daq = can_pair(FaultPlan(stall_at_block=300, stall_s=1.5), loop={"duration_s": 0.3},
                        controller={"mode": "fxlms", "fxlms_on_s": 0.0, "fxlms_mu": 0.2},
                        driver={"watchdog_ms": 500.0})
    setup, rows, summary, daq = run_against(cfg, daq)
    fault = summary["faults"][0]
    # the DAQ stalled, not this host: the loop's thread ran meanwhile (a loaded host may stall it too, so only the
    # watchdog's numbers are asserted: the silence latched the moment it passed 500 ms)
    found = re.fullmatch(r"no input from the link within the watchdog time: (\d+\.\d) ms without a sample, the link "
                         r"watchdog's 500\.0 ms \(\[driver\]\.watchdog_ms\) exceeded by (\d+\.\d) ms when the loop "
                         r"saw it; .*",
                         fault["reason"])
    assert found and float(found.group(1)) >= 500.0, fault["reason"]
    assert fault["tick"] == 300 * daq.samples  # latched while waiting, for the next sample expected
    index = np.round(rows[:, 0] * cfg.loop.rate_hz).astype(int)
    assert np.array_equal(np.diff(index), np.ones(index.size - 1))  # lockstep: the stall lost nothing
    held = rows[(index >= fault["tick"]) & (rows[:, IMS.safety_mode] == safety.MODE_FAULT)]
    assert held.shape[0] > 100 and np.all(held[:, 12:16] == OFFSET_V)
    assert summary["link"]["samples_lost"] == 0


def test_a_serial_disconnect_is_a_link_fault_and_the_driver_tries_to_reconnect():
    cfg, daq = serial_pair(FaultPlan(disconnect_at_block=100), loop={"duration_s": 5.0},
                           driver={"reconnect_s": 0.6, "give_up_s": 1.0})
    setup, rows, summary, daq = run_against(cfg, daq)
    link = summary["link"]
    assert link["events"]["disconnect"] >= 1 and "disconnect" in link["fault"]
    assert summary["faults"][0]["reason"] == safety.FAULT_NAMES[safety.FAULT_LINK]
    assert link["reconnects"] == 0  # the pty is gone: every reopen failed, the run gave up
    assert summary["ticks"] == 100 * daq.samples


@pytest.mark.parametrize("argv,message", [
    (["--driver", "can", "--interface", "virtual", "--channel", "budget", "--rate", "10000"],
     "needs 1.38 s of bus time per s, CAN FD at 1/5 Mbit/s carries 1 s of bus time per s"),
    (["--driver", "serial", "--device", "/dev/null", "--rate", "10000"],
     r"needs 290k B/s, 921600 baud carries 92.2k B/s"),
])
def test_the_budget_check_refuses_an_impossible_rate_with_both_numbers(argv, message, capsys):
    assert main(argv + ["--quiet"]) == 2
    assert message in capsys.readouterr().err


def test_a_block_too_large_for_a_tunnel_message_is_refused_with_the_largest_that_fits(capsys, tmp_path):
    (tmp_path / "rig.toml").write_text("[driver]\nsamples_per_block = 6\n")
    assert main(["--driver", "serial", "--device", "/dev/null", "--rate", "2000", "--quiet", "--config",
                 str(tmp_path / "rig.toml")]) == 2
    assert "a block of 6 samples is 152 bytes, a TUNNEL message holds 128: use at most 5" in capsys.readouterr().err


def test_rt_loop_over_virtual_can_writes_the_link_counters_to_the_summary_and_gaps_to_the_recording(tmp_path):
    cfg, daq = can_pair(FaultPlan(drop_every=9))
    daq.start()
    try:
        status = main(["--driver", "can", "--interface", "virtual", "--channel", cfg.driver.channel, "--rate", "5000",
                       "--duration", "0.3", "--pace", "fast", "--quiet", "--watchdog-ms", "500",
                       "--summary-json", str(tmp_path / "s.json"), "--record", str(tmp_path / "run.h5")])
    finally:
        daq.stop()
        daq.close()
    assert status == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    # lockstep: after the loop's last command the DAQ sends one more block, then waits out its watchdog;
    # the counters may hold that block's gap, the injector one more drop
    counted = summary["link"]["samples_lost"]
    assert summary["pace"] == "link" and 0 <= daq.injected["dropped"] * 2 - counted <= 2
    assert summary["sim_unbalances"] is None  # a link run carries no simulated unbalance to tell
    assert summary["link"]["latency_us"]["blocks"] == summary["link"]["command_blocks_sent"] > 0
    recording = open_recording(tmp_path / "run.h5")
    columns, ticks = recording.columns, recording.ticks()
    lost = ticks[:, columns.index("input_lost")] == 1
    assert 0 <= counted - lost.sum() <= 2 and lost.sum() > 0
    assert np.allclose(np.diff(ticks[:, 0]), 1 / 5000.0)
    # the default DAQ block carries 2H's strain gauge and no other spec sensor: the gauge's reading is its own
    # column and 2H's reference; the others are NaN, and a diagnosis on them is refused with that reason rather
    # than run on nothing
    ran = ~lost
    gauge, reference = ticks[ran, columns.index("strain_2H")], ticks[ran, columns.index("true_2H_m")]
    read = np.isfinite(gauge)  # NaN at a full-scale count (the stop ramp's 0 V end), where the reference clips
    assert read[:read.size // 2].all() and np.array_equal(gauge[read], reference[read])
    assert np.all(np.abs(reference[~read]) >= 32767e-9)
    others = [columns.index(x) for x in columns[columns.index("eddy_a_y"):] if x != "strain_2H"]
    assert len(others) == 11 and np.all(np.isnan(ticks[:, others]))
    from diag.recording import DiagnosisInputError, phasor_points

    with pytest.raises(DiagnosisInputError, match=r"run.h5: force_2H holds no value in any tick that ran: the "
                                                  r"driver's frames did not carry it"):
        phasor_points(tmp_path / "run.h5", "force")
    from diag.ident.noise import sensor_noise

    with pytest.raises(DiagnosisInputError, match=r"run.h5: eddy_a_y holds no value in any tick that ran"):
        sensor_noise(tmp_path / "run.h5")
    # a replay of it with a live diagnosis on those sensors is refused before it runs; on the gauge it builds
    from hil.config import ConfigError
    from rt.build import build

    replay = RigConfig().replace("driver", name="replay", recording=str(tmp_path / "run.h5")) \
        .replace("loop", rate_hz=5000.0, pace="fast")
    with pytest.raises(ConfigError, match=r"\[diagnosis\].sensors: force_2H, force_2V, force_3H, force_3V: the "
                                          r"recording .*run.h5 holds no value of them$"):
        build(replay.replace("diagnosis", sensors="force"))
    with pytest.raises(ConfigError, match=r"sensors: true_2V_m, true_3H_m, true_3V_m: the recording .* holds no "
                                          r"value of them$"):  # its DAQ had 2H's gauge only
        build(replay.replace("diagnosis", sensors="true"))
    build(replay.replace("diagnosis", sensors="strain_2H")).driver.close()


def test_error_frames_decode_as_the_kernel_writes_them():
    assert decode_error_frame(ERR_BUSOFF, bytes(8)).conditions == ("bus_off",)
    assert decode_error_frame(ERR_BUSOFF, bytes(8)).fault
    passive = decode_error_frame(ERR_CRTL, bytes([0, CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0]))
    assert passive.fault and passive.conditions == ("error_passive",)
    warning = decode_error_frame(ERR_CRTL, bytes([0, CRTL_TX_WARNING] + [0] * 6))
    assert not warning.fault and warning.conditions == ("tx_warning",)
    assert decode_error_frame(ERR_RESTARTED, b"").conditions == ("restarted",)
    for condition in ("bus_off", "error_passive", "restarted", "no_ack", "rx_overflow"):
        assert condition in decode_error_frame(*error_frame_bytes(condition)).conditions
    with pytest.raises(ValueError, match="unknown error condition"):
        error_frame_bytes("on_fire")


def test_a_jump_of_the_sample_index_beyond_the_ring_is_a_fault_not_a_memory_blowup():
    from drivers.canbus import CanDriver

    cfg, daq = can_pair()
    driver = CanDriver(CAN_RATE_HZ, rig_layout(model_rotor(cfg)), interface="virtual", channel=cfg.driver.channel,
                       ring_seconds=0.1)
    with driver:
        driver.link[rings.L_STARTED] = 1  # as the loop does when it starts: the rx thread takes blocks from now on
        frames = np.zeros((2, 12))
        frames[:, :8] = OFFSET_V
        frames[:, 8:] = 0.0
        for seq, first in ((0, 0), (1, 2), (2, 2 + 10 ** 9)):
            daq.endpoint.send(daq.input_format.encode(np.clip(frames, *daq.input_format.limits()), seq, first))
            deadline = time.monotonic() + 5  # one at a time: sent at once, the sync would start at the newest
            while driver.counts()["blocks_received"] < seq + 1 and time.monotonic() < deadline:
                time.sleep(0.01)
    daq.close()
    counts = driver.counts()
    assert counts["blocks_received"] == 3 and counts["samples_lost"] == 10 ** 9 - 2
    assert "jumped ahead by 999999998 samples" in driver.fault_reason
    assert driver.in_counter[0] == 6  # the three blocks, no billion rows


def test_closed_loop_diagnosis_over_virtual_can_finds_the_unbalance_fxlms_cancels():
    """The documented closed-loop case (FxLMS on 2H/2V, 8000 and 10000 rpm, 74 g mm at 120 deg at ring 3) over the
    CAN link at 5 kHz, the fake DAQ running the plant, the self-sensing table fitted down to 0.5 V: eq. 5.36 with
    either voltage source within the issue's 2 % and 1.5 deg, located."""
    from diag.api import diagnose
    from diag.phasors import operating_points
    from diag.recording import phasor_windows

    points = {"measured": {}, "command": {}}
    for name, gmm, seed in (("reference", 0.0, 22), ("case", 74.0, 21)):
        cfg = can_setup(loop={"duration_s": 13.0, "ring_seconds": 14.0}, controller={"mode": "fxlms"},
                        selfsense={"fit_amplitudes_v": CLOSED_LOOP_FIT_AMPLITUDES_V},
                        sim={"steps_rpm": [8000.0, 10000.0], "dwell_s": 6.0, "seed": seed,
                             "unbalances": [{"plane": "ring3", "gmm": gmm, "deg": 120.0}]})
        setup, rows, summary, _ = run_against(cfg, fake_daq_for(cfg, pace="lockstep"))
        assert summary["faults"] == [] and summary["link"]["samples_lost"] == 0 and rows.shape[0] >= 13 * CAN_RATE_HZ
        for source, found in points.items():
            windows = phasor_windows(rows, list(setup.ring.columns), setup.config, "virtual", 16, setup.rotor,
                                     voltages=source)
            found[name] = operating_points(windows, bin_rpm=100.0, max_spread_rpm=10.0)[0]
    for found in points.values():
        result = diagnose(found["case"], found["reference"], model=setup.rotor, method="ls", closed_loop=True)
        assert result["location"] == "ring3" and result["located"]
        assert result["magnitude_gmm"] == pytest.approx(74.0, rel=0.02) and abs(result["phase_deg"] - 120.0) <= 1.5


def test_a_link_driver_opens_only_after_the_loop_is_compiled_for_its_rings():
    """A cold compile must not run while a DAQ streams into the input ring: build(open_link=False) leaves the
    CAN driver closed with the loop already compiled for exactly its rings' numba types (its prototypes: no
    second compile on open); open_driver opens it."""
    from rt.build import build

    setup = build(can_setup(), open_link=False)
    try:
        assert not setup.driver.is_open
        compiled = list(setup.kernel.signatures)
        setup.open_driver()
        assert setup.driver.is_open
        assert tuple(numba.typeof(a) for a in setup.kernel_args()) in compiled
    finally:
        setup.driver.close()
