"""A rig PC meets a DAQ that is already streaming, leaves, and a second one joins; both ends end by themselves.

Over a real pty (rt-fake-daq in its own process, rt-loop in this one) and python-can's virtual bus (both in
this process). What must hold: the rig PC syncs to the newest block (the backlog skipped and counted, the
partial message at connect no CRC failure), no fault latches, every block and command is accounted for
exactly between the two ends, and rt-fake-daq ends on SIGTERM (real time) or when its rig PC has gone
(lockstep), printing its report.
"""

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from drivers.fake_daq_cli import main as fake_daq_main
from rt.cli import main as rt_loop
from rt.links import unique_channel


def start_serial_daq(tmp_path, *flags):
    """rt-fake-daq --link serial --rate 2000 in its own process; (process, pty device)."""
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", "--link", "serial", "--rate", "2000", *flags],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    banner = daq.stdout.readline()
    assert banner.startswith("fake DAQ on /dev/pts/"), banner + daq.stderr.read()
    return daq, banner.split()[3].rstrip(":")


def run_rig_pc(tmp_path, name, *argv):
    """One rt-loop run as a rig PC would start it; (exit status, its summary)."""
    path = tmp_path / f"{name}.json"
    status = rt_loop([*argv, "--duration", "1.5", "--quiet", "--summary-json", str(path)])
    return status, json.loads(path.read_text())


def report(out):
    return json.loads(out.strip().splitlines()[-1])


def check_joined_cleanly(status, summary):
    link = summary["link"]
    assert status == 0 and summary["faults"] == [], summary["faults"]
    assert link["syncs"] == 1 and link["samples_lost"] == 0 and link["crc_failures"] == 0
    assert link["commands_unsent"] == 0 and link["input_overflows"] == 0
    return link


def test_two_rig_pcs_in_turn_join_a_real_time_daq_streaming_over_a_pty(tmp_path):
    daq, device = start_serial_daq(tmp_path)
    try:
        time.sleep(1.0)  # the DAQ streams into the line with nobody reading: its buffer fills, blocks go unsent
        # the link watchdog is raised from 100 ms, and the stale-input one from 11 samples (5.5 ms) to 1 s:
        # what is tested is the sync and the accounting, not how promptly this shared host schedules three
        # processes' threads (BENCHMARKS.md measures that; a full suite beside other work once held the rx
        # thread 5.5 ms here and latched the stale-input fault)
        lenient = tmp_path / "lenient.toml"
        lenient.write_text("[safety]\nwatchdog_ticks = 2000\n")
        argv = ["--driver", "serial", "--device", device, "--rate", "2000", "--watchdog-ms", "1000",
                "--config", str(lenient)]
        first = check_joined_cleanly(*run_rig_pc(tmp_path, "first", *argv))
        time.sleep(0.5)  # between the two the DAQ goes on streaming, its stacks at the offset
        second = check_joined_cleanly(*run_rig_pc(tmp_path, "second", *argv))
    finally:
        daq.send_signal(signal.SIGTERM)
        out, err = daq.communicate(timeout=60)
    assert daq.returncode == 0, err
    assert "rt-fake-daq: stopping (SIGTERM)" in err
    injected = report(out)
    assert injected["ended"] == "SIGTERM" and injected["unsent_line_full"] > 0  # it streamed with nobody reading
    # the first rig PC found a backlog and skipped it; each one's partial first message is no CRC failure
    assert first["blocks_skipped"] > 0
    # every command block either rig PC sent reached the DAQ, and nothing else did
    assert injected["command_blocks_received"] == first["command_blocks_sent"] + second["command_blocks_sent"]
    assert injected["watchdog_trips"] >= 2  # the DAQ went safe without a rig PC, before and between the two


def test_a_lockstep_daq_offers_its_first_block_until_answered_survives_drops_and_ends_when_the_rig_pc_left(tmp_path):
    daq, device = start_serial_daq(tmp_path, "--pace", "lockstep", "--drop-every", "10")
    try:
        time.sleep(1.0)  # lockstep: the plant waits for a rig PC, block 0 offered once the last offer was read
        # the link watchdog at 1 s: lockstep paces the samples, and an unprivileged DAQ beside a busy process
        # once answered 100 ms late; the stale-input watchdog stays derived (11 samples: a dropped block is 5)
        status, summary = run_rig_pc(tmp_path, "rig", "--driver", "serial", "--device", device, "--rate", "2000",
                                     "--watchdog-ms", "1000")
        out, err = daq.communicate(timeout=60)  # no signal: it ends 2 s after the rig PC's last command
    finally:
        if daq.poll() is None:
            daq.kill()
    link = summary["link"]
    assert status == 0 and summary["faults"] == []  # the derived stale watchdog: a dropped block is a gap, not a fault
    injected = report(out)
    assert daq.returncode == 0 and injected["ended"] == "peer_gone", err
    assert "the rig PC has been silent for 2 s: it left" in err
    # block 0 waited in the line, read by the rig PC's driver once it opened; offered again every 100 ms while
    # the rig PC compiled and warmed its loop (a second and more), and never while its last offer was unread:
    # the line never filled, so no offer was cut (a cut one took block 1 with it: a fault at tick 5)
    assert injected["resent_before_peer"] >= 1 and injected["unsent_line_full"] == 0
    # at most one offer of block 0 can cross the rig PC's first answer: a duplicate, dropped and counted
    assert link["syncs"] == 1 and link["duplicates"] <= 1 and link["crc_failures"] == 0
    # blocks 9, 19, 29, ... were dropped: every gap the rig PC saw is one of them, counted exactly
    taken = link["blocks_received"]  # blocks 0 .. taken + gaps - 1 reached it or were dropped on the way
    assert link["gaps"] == (taken + link["gaps"]) // 10 and link["samples_lost"] == 5 * link["gaps"]
    assert injected["command_blocks_received"] == link["command_blocks_sent"]


def test_a_second_rig_pc_joins_a_lockstep_daq_on_the_virtual_can_bus(tmp_path):
    channel = unique_channel()
    daq_status = []
    daq = threading.Thread(daemon=True, target=lambda: daq_status.append(fake_daq_main(
        ["--link", "can", "--interface", "virtual", "--channel", channel, "--rate", "5000", "--pace", "lockstep",
         "--peer-gone-s", "6", "--duration", "30"])))
    daq.start()
    time.sleep(0.5)
    # both ends in this process (python-can's virtual bus), its GIL and heap shared: a link watchdog of 1 s, so
    # that this shared host's scheduling of the DAQ's thread is not the test (the derived 100 ms faulted here
    # beside a busy process)
    argv = ["--driver", "can", "--interface", "virtual", "--channel", channel, "--rate", "5000", "--watchdog-ms", "1000"]
    first = check_joined_cleanly(*run_rig_pc(tmp_path, "first", *argv))
    second = check_joined_cleanly(*run_rig_pc(tmp_path, "second", *argv))
    daq.join(timeout=60)  # it ends 6 s after the second rig PC's last command
    assert not daq.is_alive() and daq_status == [0]
    assert first["blocks_received"] > 0 and second["blocks_received"] > 0


def test_a_rig_pc_stopped_longer_than_the_watchdog_skips_what_queued_and_goes_on_from_the_newest(tmp_path):
    """SIGSTOP of the rig PC for 0.5 s (its watchdog 100 ms): on SIGCONT the line holds what fitted of those
    0.5 s (the rest the DAQ could not send); the rig PC resyncs to the newest block, counting the queued
    ones skipped and the unsent ones lost, marks the gap with one row (the recorded time axis jumps by
    exactly both), and the stall beyond the watchdog is the one fault latched."""
    daq, device = start_serial_daq(tmp_path)
    summary_path = tmp_path / "rig.json"
    # the stale-input watchdog at 1 s (from 11 samples): the fault under test is the link watchdog's, and a
    # receive this busy host delays by 6 ms must not latch another one before the stop
    lenient = tmp_path / "lenient.toml"
    lenient.write_text("[safety]\nwatchdog_ticks = 2000\n")
    rig = subprocess.Popen([sys.executable, "-m", "rt.cli", "--driver", "serial", "--device", device, "--rate", "2000",
                            "--duration", "4", "--record", str(tmp_path / "rig.h5"), "--summary-json", str(summary_path),
                            "--config", str(lenient)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        for line in rig.stderr:  # its status lines: stop it once it has taken 200 blocks (0.5 s) after its sync
            if " link blk " in line and int(line.split(" link blk ")[1].split()[0]) >= 200:
                break
        stopped_at = time.monotonic()
        rig.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        rig.send_signal(signal.SIGCONT)
        stopped_s = time.monotonic() - stopped_at  # a busy host stretches the 0.5 s
        rig_err = rig.stderr.read()
        rig.wait(timeout=120)
    finally:
        daq.send_signal(signal.SIGTERM)
        out, err = daq.communicate(timeout=60)
    summary = json.loads(summary_path.read_text())
    link = summary["link"]
    assert rig.returncode == 1, rig_err  # the latched fault
    assert len(summary["faults"]) == 1
    assert summary["faults"][0]["reason"].startswith("no input from the link within the watchdog time: ")
    start, *resyncs = link["sync_log"]
    # the stop's resync, and any other this loaded host caused (a receive stalled past 100 ms resyncs too)
    resync = max(resyncs, key=lambda sync: sync["samples_skipped"] + sync["samples_lost"])
    assert link["syncs"] == len(link["sync_log"]) >= 2 and start["samples_lost"] == 0
    assert link["samples_skipped"] == sum(sync["samples_skipped"] for sync in link["sync_log"])
    gap = resync["samples_skipped"] + resync["samples_lost"]
    # the time it was stopped, less what came before the sync, plus up to 0.5 s to run again and resync
    assert 0.3 * 2000 < gap < (stopped_s + 0.5) * 2000
    assert report(out)["command_blocks_received"] == link["command_blocks_sent"]

    from hil.recording_file import open_recording

    rows = open_recording(tmp_path / "rig.h5").ticks(["time_s", "voltage_2H_v"])
    jumps = np.flatnonzero(np.round(np.diff(rows[:, 0]) * 2000) > 1)
    assert len(jumps) == len(resyncs)  # each resync: the row marking the gap, then the block it synced to
    widths = [round((rows[j + 2, 0] - rows[j, 0]) * 2000) - 1 for j in jumps]
    assert max(widths) == gap
    # every other lost sample is a held row of an ordinary gap (the line full while the rig PC was away:
    # where the sync caught the tail of the backlog, the DAQ's unsent blocks follow as a gap)
    held = int(np.isnan(rows[:, 1]).sum()) - len(resyncs)
    assert link["samples_lost"] == sum(sync["samples_lost"] for sync in resyncs) + held
