"""The loop over shared memory at 10 kHz per sample, the fake DAQ's compiled clock on the other end (one
process here; tests/drivers/test_shm_processes.py runs them as two): closed-loop FxLMS as in the sim, every
injected fault counted exactly, a stalled writer, and a second rig PC on the same DAQ."""

import re
import uuid
from pathlib import Path

import numpy as np
import pytest

from drivers.shm_daq import ShmDaq
from dsp import safety
from hil.config import RigConfig
from hil.daq import FaultPlan
from hil.plant import Plant
from hil.rig import model_rotor, plant_config
from rt import loop
from rt.build import build
from rt.session import Session
from rt.links import run_against
from rt.links import one_x_amplitude as one_x

RATE_HZ = 10_000.0
SPEED_RPM = 8000.0


@pytest.fixture
def shm_path():
    path = Path("/dev/shm") / f"rotorsense-test-{uuid.uuid4().hex[:12]}"
    yield path
    if path.exists():
        path.unlink()


def shm_config(path, duration_s=0.5, **sections):
    cfg = RigConfig().replace("loop", rate_hz=RATE_HZ, duration_s=duration_s, pace="fast")
    cfg = cfg.replace("driver", name="shm", shm_path=str(path), watchdog_ms=100.0)
    for section, changes in sections.items():
        cfg = cfg.replace(section, **changes)
    return cfg


def daq_for(cfg, **options):
    plant = plant_config(cfg.replace("driver", name="sim"), model_rotor(cfg))
    return ShmDaq(plant, path=cfg.driver.shm_path, offset_v=cfg.safety.offset_v,
                  slew_v_per_s=cfg.safety.slew_v_per_s, **options)


def test_fxlms_over_shared_memory_attenuates_as_in_the_sim_with_no_late_command(shm_path):
    cfg = shm_config(shm_path, 3.0, controller={"mode": "fxlms", "fxlms_on_s": 0.5})
    daq = daq_for(cfg, pace="lockstep")
    setup, rows, summary, daq = run_against(cfg, daq)
    sim = build(cfg.replace("driver", name="sim"))
    loop.run_loop(*sim.kernel_args())
    sim_rows, _ = sim.ring.reader().read()
    ri = setup.layout.ring

    def attenuation(ticks, column):
        before = slice(int(0.1 * RATE_HZ), int(0.5 * RATE_HZ))
        after = slice(int(2.25 * RATE_HZ), int(2.75 * RATE_HZ))
        return 1 - one_x(ticks[after], column, SPEED_RPM) / one_x(ticks[before], column, SPEED_RPM)

    for a in range(2):  # the FxLMS's two actuators, measured (gauge) and self-sensed
        for column in (ri.true + a, ri.virtual + a):
            over_shm, in_sim = attenuation(rows, column), attenuation(sim_rows, column)
            assert in_sim > 0.8 and abs(over_shm - in_sim) <= 0.05, (column, over_shm, in_sim)
    report = daq.report()
    assert report["commands_late"] == 0 and report["commands_missing"] == 0  # lockstep: every command in time
    link = summary["link"]
    assert link["samples_lost"] == 0 and link["torn"] == 0 and summary["faults"] == []
    assert link["command_blocks_sent"] == report["command_blocks_received"] == link["samples_received"]


def test_every_injected_fault_is_counted_once_and_marked_in_the_recording(shm_path):
    # the DAQ ends first (after 8000 samples, none of the last ones hit), so every sample it wrote was read
    cfg = shm_config(shm_path, 1.0, controller={"mode": "ppf"})
    faults = FaultPlan(drop_every=97, duplicate_every=89, reorder_every=83, corrupt_every=79)
    daq = daq_for(cfg, pace="lockstep", faults=faults, samples=8000)
    setup, rows, summary, daq = run_against(cfg, daq)
    link, injected = summary["link"], daq.injected
    assert min(injected["dropped"], injected["duplicated"], injected["reordered"], injected["corrupted"]) > 50
    # a reordered sample arrives after its successor: lost where it was due, then dropped as late
    assert link["samples_lost"] == injected["dropped"] + injected["corrupted"] + injected["reordered"]
    assert link["duplicates"] == injected["duplicated"] + injected["reordered"]
    assert link["torn"] == injected["corrupted"] and link["overwritten"] == 0 and link["jumps"] == 0
    assert link["first_sample"] == 0 and link["next_sample"] == 8000
    assert link["samples_received"] + link["samples_lost"] == 8000  # every index taken or counted lost
    marked = int(rows[:, setup.layout.ring.input_lost].sum())
    assert marked == link["samples_lost"]  # one held row per lost sample
    # lost samples held one or two at a time: no stale-input fault; the DAQ's end is the one fault
    assert [f["reason"] for f in summary["faults"]] == [safety.FAULT_NAMES[safety.FAULT_LINK]]
    assert link["ended"] == "the DAQ ended its stream"
    assert daq.report()["commands_late"] == 0


def test_a_stalled_writer_latches_the_link_fault_and_the_gap_is_counted(shm_path):
    cfg = shm_config(shm_path, 1.5)
    faults = FaultPlan(stall_at_block=5000, stall_s=0.3)
    setup, rows, summary, daq = run_against(cfg, daq_for(cfg, pace="realtime", faults=faults))
    link = summary["link"]
    stalled = daq.injected["stalled_blocks"]
    assert 2800 <= stalled <= 3100  # 0.3 s of samples the DAQ never wrote (give or take this host's stalls)
    assert link["samples_lost"] == stalled and link["jumps"] == 1  # longer than the watchdog: one marked row
    assert len(summary["faults"]) == 1
    reason = summary["faults"][0]["reason"]
    assert re.fullmatch(r"no input from the link within the watchdog time: \d+\.\d ms without a sample, the link "
                        r"watchdog's 100\.0 ms \(\[driver\]\.watchdog_ms\) exceeded by \d+\.\d ms when the loop saw it; .*",
                        reason), reason
    assert summary["faults"][0]["tick"] <= 5000 + 0.11 * RATE_HZ


def test_a_second_rig_pc_joins_the_same_daq_where_the_first_left(shm_path):
    cfg = shm_config(shm_path, 0.5)
    daq = daq_for(cfg, pace="lockstep").start()
    try:
        first = Session(cfg).run().summary["link"]
        second = Session(cfg).run().summary["link"]
    finally:
        daq.stop()
        daq.close()
    assert daq.error is None
    for link in (first, second):
        assert link["samples_lost"] == 0 and link["fault"] is None and link["ended"] == "ticks"
    # the DAQ waited (lockstep) for the second at the sample after the first's last
    assert second["first_sample"] >= first["next_sample"]
    assert daq.report()["command_blocks_received"] == first["command_blocks_sent"] + second["command_blocks_sent"]
    assert not np.isnan(second["latency_us"]["p50"])


def test_a_realtime_daq_ends_by_itself_once_its_rig_pc_has_been_silent_for_peer_gone_s(shm_path):
    # a link watchdog of 1 s: the DAQ's clock runs unprivileged in this process (what is tested is its end)
    cfg = shm_config(shm_path, 0.3, driver={"watchdog_ms": 1000.0})
    daq = daq_for(cfg, pace="realtime", peer_gone_s=0.5).start()
    try:
        link = Session(cfg).run().summary["link"]
        daq.join(timeout=30)  # it streams on alone, its stacks at the offset, then leaves
        assert daq.ended == "peer_gone"
    finally:
        daq.stop()
        daq.close()
    assert daq.error is None and link["fault"] is None
    assert daq.report()["command_blocks_received"] == link["command_blocks_sent"]


def test_every_spec_sensor_arrives_as_the_daqs_plant_read_it(shm_path):
    cfg = shm_config(shm_path, 0.3)  # controller off: every command is the offset, so the plant can be rerun
    setup, rows, summary, daq = run_against(cfg, daq_for(cfg, pace="lockstep"))
    assert summary["link"]["samples_lost"] == 0 and summary["faults"] == []
    layout, ri = setup.layout, setup.layout.ring
    commands = rows[:, ri.command:ri.command + ri.actuators]
    rows = rows[:np.flatnonzero(np.any(commands != cfg.safety.offset_v, axis=1))[0]]  # up to the stop ramp
    index = np.round(rows[:, 0] * RATE_HZ).astype(np.int64)
    again = Plant(daq.plant.config)  # the DAQ's plant from its seed: its frames are what the DAQ wrote
    frames = again.run(np.full((index[-1] + 1, layout.n_actuators), cfg.safety.offset_v))
    assert rows.shape[0] >= int(0.3 * RATE_HZ) and len(layout.sensors) == 12
    for sensor in layout.sensors:  # doubles in the slots: to the bit
        assert np.array_equal(rows[:, layout.ring_column(sensor.name)], frames[index, again.channel(sensor.name)]), \
            sensor.name
    for actuator in layout.actuators:
        assert np.array_equal(rows[:, layout.ring_column(f"true_{actuator}_m")],
                              frames[index, again.channel(f"true_stack_{actuator}_m")])
