"""Two processes over shared memory at 10 kHz per sample, as on a rig PC: rt-fake-daq --link shm streaming in
real time with faults, a first rt-loop joining it, leaving, and a second one, stopped (SIGSTOP) for 0.5 s
mid-run. What must hold: each rig PC joins at the newest sample; every sample it did not take is counted once,
lost or skipped, by the rule the DAQ injects by; no fault without an injected stall; every command written
reached the DAQ. The DAQ is stopped by SIGTERM at the end: between the two rig PCs it waits as long as a new
process takes to import and build (8-12 s on a busy host), which no --peer-gone-s short enough for a test
covers; tests/drivers/test_shm_link.py has a realtime DAQ end by itself when its rig PC left."""

import json
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np

from drivers import shm_layout as sl

DROP_EVERY, CORRUPT_EVERY = 1000, 1499  # never the same sample within these runs (lcm 1,499,000)


def hits(every, first, last):
    """Samples first..last (inclusive) the DAQ's rule hits: (s + 1) % every == 0."""
    return (last + 1) // every - first // every


def start_daq(path, tmp_path):
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", "--link", "shm", "--shm-path", str(path),
                            "--pace", "realtime", "--drop-every", str(DROP_EVERY),
                            "--corrupt-every", str(CORRUPT_EVERY)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    banner = daq.stdout.readline()  # after its compile (cold in CI: up to a minute)
    assert banner.startswith(f"fake DAQ on shared memory {path}"), banner + daq.stderr.read()
    return daq


def rig_pc(path, tmp_path, name, *flags):
    summary = tmp_path / f"{name}.json"
    process = subprocess.Popen([sys.executable, "-m", "rt.cli", "--driver", "shm", "--shm-path", str(path),
                                "--quiet", "--summary-json", str(summary), *flags],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    return process, summary


def reader_state(path):
    words = np.fromfile(path, dtype=np.int64, count=sl.HEADER_BYTES // sl.WORD)
    return int(words[sl.H_READER_STATE])


def test_two_rig_pcs_in_turn_on_a_streaming_daq_every_sample_accounted(tmp_path):
    path = Path("/dev/shm") / f"rotorsense-proc-{uuid.uuid4().hex[:12]}"
    daq = start_daq(path, tmp_path)
    try:
        # the first rig PC: its watchdog raised to 1 s, so that this shared host's scheduling is not the test
        first, first_json = rig_pc(path, tmp_path, "first", "--duration", "1.5", "--watchdog-ms", "1000",
                                   "--controller", "fxlms")
        assert first.wait(timeout=300) == 0, first.stderr.read() + first.stdout.read()
        second, second_json = rig_pc(path, tmp_path, "second", "--duration", "3")
        deadline = time.monotonic() + 120
        while reader_state(path) != sl.READER_RUNNING:  # its loop runs: stop it mid-run
            assert time.monotonic() < deadline and second.poll() is None, second.stderr.read()
            time.sleep(0.01)
        time.sleep(0.5)
        second.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        second.send_signal(signal.SIGCONT)
        assert second.wait(timeout=120) == 1  # the stall latched a fault: rt-loop says so
        daq.send_signal(signal.SIGTERM)
        out, err = daq.communicate(timeout=60)
    finally:
        for process in (daq, locals().get("first"), locals().get("second")):
            if process is not None and process.poll() is None:
                process.kill()
        if path.exists():
            path.unlink()
    assert daq.returncode == 0, err
    report = json.loads(out.splitlines()[-1])
    assert report["ended"] == "SIGTERM"
    one, two = (json.loads(p.read_text()) for p in (first_json, second_json))

    link = one["link"]
    first_index, last_index = link["first_sample"], link["next_sample"] - 1
    assert link["syncs"] == 1 and link["sync_log"][0]["first_sample"] == first_index
    assert link["samples_skipped"] > 0  # the DAQ streamed before this rig PC came: the ring's samples passed over
    drops = hits(DROP_EVERY, first_index, last_index)
    corrupts = hits(CORRUPT_EVERY, first_index, last_index)
    assert link["samples_lost"] == drops + corrupts
    # the block before the first sample, if torn, was either the newest at the join (read and counted torn) or
    # passed over with the ring (the DAQ published the next one first): the counters cannot tell which
    assert corrupts <= link["torn"] <= corrupts + hits(CORRUPT_EVERY, first_index - 1, first_index - 1)
    assert link["samples_received"] + link["samples_lost"] == last_index - first_index + 1
    assert one["faults"] == [] and link["fault"] is None and link["duplicates"] == 0

    link = two["link"]
    first_index, last_index = link["first_sample"], link["next_sample"] - 1
    assert first_index > one["link"]["next_sample"]  # joined at the newest, after the DAQ streamed on alone
    assert len(two["faults"]) == 1
    reason = two["faults"][0]["reason"]  # the rig PC was stopped: the fault says this host stalled it
    assert reason.startswith("no input from the link within the watchdog time: ") and "a host stall" in reason, reason
    # the join and the resync after the stop; on a busy host a stall of its own can add another: every
    # resync's samples are accounted alike
    assert link["syncs"] >= 2
    resyncs = link["sync_log"][1:]
    assert max(r["samples_skipped"] for r in resyncs) > 0.4 * 10_000  # about half a second waited in the ring
    skipped, unwritten = sum(r["samples_skipped"] for r in resyncs), sum(r["samples_lost"] for r in resyncs)
    aways = [(r["first_sample"] - r["samples_skipped"] - r["samples_lost"], r["first_sample"] - 1)
             for r in resyncs]  # indices passed over
    # a torn block just before a boundary (the join, a resync's first sample) may have been read there: at the
    # join it counts torn only, at a resync torn and, its index not written to the loop, lost
    torn_at_join = hits(CORRUPT_EVERY, first_index - 1, first_index - 1)
    torn_at_resyncs = sum(hits(CORRUPT_EVERY, r["first_sample"] - 1, r["first_sample"] - 1) for r in resyncs)
    dropped_away = sum(hits(DROP_EVERY, *away) for away in aways)
    assert dropped_away <= unwritten <= dropped_away + torn_at_resyncs  # dropped by the DAQ meanwhile: lost
    corrupts_taken = hits(CORRUPT_EVERY, first_index, last_index) - sum(hits(CORRUPT_EVERY, *away) for away in aways)
    lost_expected = hits(DROP_EVERY, first_index, last_index) + corrupts_taken
    assert lost_expected <= link["samples_lost"] <= lost_expected + torn_at_resyncs
    assert corrupts_taken <= link["torn"] <= corrupts_taken + torn_at_join + torn_at_resyncs
    assert link["samples_received"] + link["samples_lost"] + skipped == last_index - first_index + 1
    assert link["samples_skipped"] == link["sync_log"][0]["samples_skipped"] + skipped

    assert report["command_blocks_received"] == one["link"]["command_blocks_sent"] + two["link"]["command_blocks_sent"]
    assert report["dropped"] > 0 and report["corrupted"] > 0
