"""docs/drivers.md's CAN, serial and shm examples at their documented rates against rt-fake-daq, flags only.

The commands are read from docs/drivers.md itself; no config file is written. Changed from the page, and
why: the serial device is the pty rt-fake-daq prints (the page's /dev/ttyUSB0 is a real adapter); CAN runs
on python-can's ``virtual`` interface with both ends in this process (the page's socketcan needs a vcan
interface and root); the DAQ runs ``--pace lockstep``, so the run does not depend on this host's scheduling
(joining a DAQ streaming in real time is tests/drivers/test_rig_pc_lifecycle.py's), and both ends get a
``--duration``; the shm example's segment gets a name of its own (two test runs on one host); the CAN and serial
runs get a link watchdog of 1 s (lockstep paces the samples, not the wall clock a watchdog counts: beside a busy
process an unprivileged DAQ's answer took 100 ms; the derived watchdogs under load with the real-time setup are
tests/drivers/test_busy_host.py's). What must hold with the rate-derived defaults otherwise:
the run ends normally, no sample is lost, no fault latches, and the self-sensed 1X at the first actuator
agrees with the strain gauge's.
"""

import json
import re
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from drivers.fake_daq_cli import main as fake_daq_main
from rt.cli import main as rt_loop
from tests.docs_blocks import ROOT
from rt.links import unique_channel

DRIVERS_MD = " ".join((ROOT / "docs" / "drivers.md").read_text().split())  # inline commands wrap lines
LOOP_S = 2.0


def documented(start):
    """The words of the inline command of docs/drivers.md that starts with ``start`` (exactly one)."""
    found = re.findall(r"`(" + re.escape(start) + r"[^`]*)`", DRIVERS_MD)
    assert len(found) == 1, f"docs/drivers.md has {len(found)} commands starting {start!r}"
    return shlex.split(found[0])


def check_summary(path, rate_hz):
    summary = json.loads(path.read_text())
    # at the documented rate, none short; past the duration only the stop ramp (to the offset at the slew limit)
    assert round(LOOP_S * rate_hz) <= summary["ticks"] < round((LOOP_S + 0.01) * rate_hz)
    assert summary["faults"] == [] and summary["link"]["samples_lost"] == 0
    latency = summary["link"]["latency_us"]
    assert latency["p50"] <= latency["p99"] <= latency["p99_9"] <= latency["max"]  # never a percentile above the max
    one_x = summary["one_x"]
    first = next(iter(one_x["virtual"]))
    virtual, true = one_x["virtual"][first]["amplitude_um"], one_x["true"][first]["amplitude_um"]
    assert true > 0.5  # the 1X of 100 g mm at 8000 rpm, about 1.7 um
    assert abs(virtual / true - 1) < 0.05, (virtual, true)  # self-sensing holds at this rate's derived filter
    return summary


def test_the_serial_example_at_2_khz_against_rt_fake_daq_in_another_process(tmp_path):
    daq_words = documented("rt-fake-daq --link serial")
    loop_words = documented("rt-loop --driver serial")
    assert "--rate" in daq_words and "--rate" in loop_words and "--config" not in daq_words + loop_words
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", *daq_words[1:], "--pace", "lockstep"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        banner = daq.stdout.readline()
        assert banner.startswith("fake DAQ on /dev/pts/"), banner + daq.stderr.read()
        device = banner.split()[3].rstrip(":")
        argv = [device if word == "/dev/ttyUSB0" else word for word in loop_words[1:]]
        assert device in argv
        # a link watchdog of 1 s, as for the CAN run: the DAQ process runs unprivileged (test_busy_host.py gives
        # it SCHED_FIFO), and beside a busy process its lockstep answer once took 100 ms
        status = rt_loop([*argv, "--duration", str(LOOP_S), "--quiet", "--watchdog-ms", "1000",
                          "--summary-json", str(tmp_path / "s.json")])
    finally:
        daq.send_signal(signal.SIGINT)
        out, err = daq.communicate(timeout=180)  # a cold cache: the DAQ compiles its plant step first
    assert status == 0
    assert daq.returncode == 0, err
    summary = check_summary(tmp_path / "s.json", float(loop_words[loop_words.index("--rate") + 1]))
    assert json.loads(out.strip().splitlines()[-1])["command_blocks_received"] == summary["link"]["command_blocks_sent"]


def test_the_can_example_at_5_khz_against_rt_fake_daq_on_the_virtual_bus(tmp_path):
    channel = unique_channel()
    daq_words = documented("rt-fake-daq --link can")
    loop_words = documented("rt-loop --driver can")
    assert "--config" not in daq_words + loop_words

    def on_virtual(words):
        swapped = {"socketcan": "virtual", "vcan0": channel, "can0": channel}
        return [swapped.get(word, word) for word in words[1:]]

    # the DAQ offers its first block every 20 ms until rt-loop answers; a few blocks more than the loop takes,
    # so that the loop never waits for a block that will not come
    daq_argv = on_virtual(daq_words) + ["--pace", "lockstep", "--duration", str(LOOP_S + 0.05), "--watchdog-ms", "20"]
    daq_status = []
    daq = threading.Thread(target=lambda: daq_status.append(fake_daq_main(daq_argv)), daemon=True)
    daq.start()
    # both ends share this test process, its GIL and its whole heap: the derived link watchdog (100 ms) would
    # time this host (a CI run saw the bus silent for 1.2 s), not the link; raised as for a bench on a busy PC
    status = rt_loop([*on_virtual(loop_words), "--duration", str(LOOP_S), "--quiet", "--watchdog-ms", "1000",
                      "--summary-json", str(tmp_path / "s.json")])
    daq.join(timeout=60)
    assert not daq.is_alive(), "rt-fake-daq did not end at its --duration"
    assert status == 0 and daq_status == [0]
    check_summary(tmp_path / "s.json", float(loop_words[loop_words.index("--rate") + 1]))


def test_the_shm_example_at_10_khz_against_rt_fake_daq_in_another_process(tmp_path, capsys):
    import uuid

    daq_words = documented("rt-fake-daq --link shm")
    loop_words = documented("rt-loop --driver shm")
    assert "--config" not in daq_words + loop_words and loop_words[loop_words.index("--shm-path") + 1] == \
        "/dev/shm/rotorsense"  # the default, spelled out on the page
    path = f"/dev/shm/rotorsense-doc-{uuid.uuid4().hex[:12]}"
    daq_argv = [("lockstep" if word == "realtime" else word) for word in daq_words[1:]] + ["--shm-path", path]
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", *daq_argv], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        banner = daq.stdout.readline()  # printed once the segment exists (after a compile, on a cold cache)
        assert banner.startswith(f"fake DAQ on shared memory {path}: 10000 Hz"), banner + daq.stderr.read()
        argv = [path if word == "/dev/shm/rotorsense" else word for word in loop_words[1:]]
        # not --quiet: the status line of a shm link is printed as the page's command prints it; a 1 s link
        # watchdog: in lockstep the loop waits on the DAQ's process, which a busy host can hold 100 ms (beside
        # a CPU-bound process this test failed once in three runs here; what it tests is the link, not the rule)
        status = rt_loop([*argv, "--duration", str(LOOP_S), "--summary-json", str(tmp_path / "s.json"),
                          "--watchdog-ms", "1000"])
        out, err = daq.communicate(timeout=120)  # lockstep: it ends --peer-gone-s (2 s) after rt-loop left
    finally:
        if daq.poll() is None:
            daq.kill()
    printed = capsys.readouterr()
    assert status == 0 and daq.returncode == 0, err + printed.out[-3000:] + printed.err[-2000:]
    assert "  link smp " in printed.err and f"link shared memory {path}: " in printed.out
    summary = json.loads((tmp_path / "s.json").read_text())
    assert round(LOOP_S * 10_000) <= summary["ticks"] < round((LOOP_S + 0.01) * 10_000)
    link = summary["link"]
    assert summary["faults"] == [] and link["samples_lost"] == link["torn"] == link["overwritten"] == 0
    latency = link["latency_us"]
    assert latency["p50"] <= latency["p99"] <= latency["p99_9"] <= latency["max"]
    report = json.loads(out.strip().splitlines()[-1])
    assert report["ended"] == "peer_gone" and report["command_blocks_received"] == link["command_blocks_sent"]
    assert report["commands_late"] == 0 and not Path(path).exists()  # the DAQ removed its segment


@pytest.mark.parametrize("start", ["rt-fake-daq --link can", "rt-fake-daq --link serial", "rt-loop --driver can",
                                   "rt-loop --driver serial"])
def test_the_examples_name_their_rate(start):
    words = documented(start)
    assert words[words.index("--rate") + 1] in ("5000", "2000")
