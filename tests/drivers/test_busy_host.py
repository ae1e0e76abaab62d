"""The rig path on a busy host: docs/drivers.md's serial and shm examples in real time, each end its own process,
beside one CPU-bound background process, with the real-time setup docs/deployment.md recommends.

Both ends ask for SCHED_FIFO (rt-loop's loop on the last core at priority 80, its link's receive and send
threads at 70 on the others; the fake DAQ's clock pinned to core 0 with ``--cpu 0``). Where the host grants it
(root, or CAP_SYS_NICE with an RT limit) the runs must end normally with no fault and no lost sample, the busy
process notwithstanding; where it does not, the test is skipped, naming why (without the privileges a stall of
this host is what faults, and the fault says so: tests/drivers/test_watchdogs.py). ``ROTORSENSE_BUSY_S`` sets
the loop time (default 20 s; the closing note of issue 27 quotes 60 s runs). Each test prints its latency
percentiles (``pytest -s`` shows them).
"""

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from tests.docs_blocks import ROOT
from tests.drivers.test_documented_links import documented

BUSY_S = float(os.environ.get("ROTORSENSE_BUSY_S", "20"))


def fifo_granted():
    """True when a process of this user may take SCHED_FIFO (tried in a child, which then ends)."""
    probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                                                  "os.sched_param(80))"], capture_output=True)  # the loop's
    return probe.returncode == 0


pytestmark = [
    pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not fifo_granted(),
                       reason="this host grants no SCHED_FIFO to this user: the real-time setup of "
                              "docs/deployment.md is not there to test"),
    pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="one core: the loop and the DAQ cannot be apart"),
]


@pytest.fixture(scope="module", autouse=True)
def warm_cache(tmp_path_factory):
    """rt-doctor --warm first, as docs/deployment.md has a rig PC do once per install: rt-loop compiling its link
    loop on a cold cache holds the GIL for tens of seconds while its receive thread should drain the line, so a
    real-time DAQ's line fills and tears a block (a clean-clone CI saw 640 samples lost that way at the join)."""
    # its exit status is the host checks' (a FAIL line on a host without some setting), not the compile's
    subprocess.run([sys.executable, "-m", "rt.doctor.cli", "--warm"], cwd=tmp_path_factory.mktemp("warm"),
                   capture_output=True, text=True, timeout=900, env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.fixture
def busy_process():
    """One CPU-bound process of ordinary priority, unpinned, for the whole test."""
    hog = subprocess.Popen([sys.executable, "-c", "while True:\n    pass"])
    yield hog
    hog.kill()
    hog.wait()


def run_loop(argv, tmp_path):
    """rt-loop as its own process (the real-time run a user starts); its summary."""
    summary_path = tmp_path / "summary.json"
    done = subprocess.run([sys.executable, "-m", "rt.cli", *argv, "--duration", str(BUSY_S), "--quiet",
                           "--summary-json", str(summary_path)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=BUSY_S + 300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(summary_path.read_text())


def start_daq(argv, tmp_path):
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", *argv, "--cpu", "0", "--pace", "realtime",
                            "--duration", str(BUSY_S + 240)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    banner = daq.stdout.readline()
    assert banner.startswith("fake DAQ on "), banner + daq.stderr.read()
    return daq, banner


def stop_daq(daq):
    daq.terminate()
    out, err = daq.communicate(timeout=120)
    assert daq.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def check(summary, daq_report, what):
    link = summary["link"]
    latency = link["latency_us"]
    print(f"\n{what}: {summary['ticks']} ticks, faults {summary['faults']}, lost {link['samples_lost']}, latency p50 "
          f"{latency['p50']:.0f} us, p99 {latency['p99']:.0f} us, p99.9 {latency['p99_9']:.0f} us, max "
          f"{latency['max']:.0f} us; rig PC {summary['rt_privileges']}, I/O {link.get('io_rt_privileges')}; DAQ "
          f"{daq_report.get('rt_privileges')}")
    assert summary["rt_privileges"]["sched_fifo"] == 80 and daq_report["rt_privileges"]["sched_fifo"] == 80
    assert summary["faults"] == [] and link["samples_lost"] == 0 and summary["samples_refused"] == 0
    assert summary["sim_time_s"] >= BUSY_S  # the whole run, and its stop ramp


def test_the_serial_example_beside_a_busy_process_loses_nothing(tmp_path, busy_process):
    daq_words = documented("rt-fake-daq --link serial")
    loop_words = documented("rt-loop --driver serial")
    daq, banner = start_daq(daq_words[1:], tmp_path)
    try:
        device = banner.split()[3].rstrip(":")
        # a 1 s link watchdog, as in the shm test below: a clean-clone CI on a host at high steal once saw the
        # serial DAQ go 100 ms without a block while the loop's thread ran on (its longest pause 0.16 ms) and
        # no sample was lost; what is tested here is the loss, the watchdog's own rule is test_watchdogs.py's
        summary = run_loop([device if word == "/dev/ttyUSB0" else word for word in loop_words[1:]]
                           + ["--watchdog-ms", "1000"], tmp_path)
    finally:
        report = stop_daq(daq)
    assert {thread: got["sched_fifo"] for thread, got in summary["link"]["io_rt_privileges"].items()} == \
        {"rx": 70, "tx": 70}
    check(summary, report, "serial at 2 kHz beside a busy process")


def test_the_shm_example_beside_a_busy_process_loses_nothing(tmp_path, busy_process):
    path = f"/dev/shm/rotorsense-busy-{uuid.uuid4().hex[:12]}"
    try:
        daq, _ = start_daq(["--link", "shm", "--shm-path", path], tmp_path)
        try:
            loop_words = documented("rt-loop --driver shm")  # its --controller fxlms too: the DAQ's amplifier
            # slews a late command in at the rig's limit (hil.daq.slewed_v), as an amplifier does
            assert "--controller" in loop_words
            # the link watchdog raised from its derived 100 ms to 1 s: on a loaded CI host the DAQ's pinned FIFO
            # thread once went 100 ms without writing while the loop ran on (the VM's core 0 held, a stall no
            # priority prevents), and every sample still arrived; what is tested is that nothing is lost
            summary = run_loop([path if word == "/dev/shm/rotorsense" else word for word in loop_words[1:]]
                               + ["--watchdog-ms", "1000"], tmp_path)
        finally:
            report = stop_daq(daq)
    finally:
        Path(path).unlink(missing_ok=True)
    check(summary, report, "shm at 10 kHz beside a busy process")
    print(f"DAQ: commands late {report['commands_late']}, missing {report['commands_missing']}, clock late "
          f"{report['clock_late']}")
