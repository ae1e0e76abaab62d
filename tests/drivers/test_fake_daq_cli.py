"""rt-fake-daq in its own process on a pseudo-terminal, rt-loop --driver serial --device /dev/pts/N against it."""

import json
import signal
import subprocess
import sys

import pytest

from drivers.fake_daq_cli import main as fake_daq_main
from rt.cli import main


def test_rt_loop_over_a_pty_against_rt_fake_daq_in_another_process(tmp_path):
    (tmp_path / "rig.toml").write_text("[loop]\nrate_hz = 2000.0\n")
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", "--link", "serial", "--config",
                            str(tmp_path / "rig.toml"), "--pace", "lockstep", "--drop-every", "10",
                            "--watchdog-ms", "500"], stdout=subprocess.PIPE, text=True)
    try:
        banner = daq.stdout.readline()
        assert banner.startswith("fake DAQ on /dev/pts/"), banner
        device = banner.split()[3].rstrip(":")
        status = main(["--driver", "serial", "--device", device, "--config", str(tmp_path / "rig.toml"),
                       "--duration", "0.5", "--pace", "fast", "--quiet", "--watchdog-ms", "1000",
                       "--summary-json", str(tmp_path / "s.json")])
    finally:
        daq.send_signal(signal.SIGINT)
        # generous: on a cold cache (a fresh CI clone) the DAQ compiles its plant step in its thread, which holds
        # the GIL while numba compiles, so its Ctrl-C is taken only when that compile ends
        out, _ = daq.communicate(timeout=180)
    assert status == 0
    injected = json.loads(out.strip().splitlines()[-1])
    link = json.loads((tmp_path / "s.json").read_text())["link"]
    assert injected["dropped"] > 0
    # the DAQ went on dropping after rt-loop closed: rt-loop saw the ones before its last block
    assert link["samples_lost"] == 5 * ((link["blocks_received"] - 1) // 9)


@pytest.mark.parametrize("argv,message", [
    (["--link", "serial", "--rate", "0"], "--rate must be a finite rate > 0 Hz, got 0"),
    (["--link", "serial", "--rate", "nan"], "--rate must be a finite rate > 0 Hz, got nan"),
    (["--link", "serial", "--duration", "inf"], "--duration must be a finite number of seconds > 0, got inf"),
    (["--link", "serial", "--duration", "0"], "--duration must be a finite number of seconds > 0, got 0"),
    (["--link", "serial", "--channel", "vcan1"], "--channel acts on --link can only; this DAQ uses --link serial"),
    (["--link", "serial", "--bus-off-at", "3"], "--bus-off-at acts on --link can only"),
    (["--link", "can", "--samples-per-block", "4"], "--samples-per-block acts on --link serial only"),
    (["--link", "can", "--disconnect-at", "3"], "--disconnect-at acts on --link serial only"),
    (["--link", "serial", "--bus-off-ms", "100"], "--bus-off-ms acts on --link can only"),
    (["--link", "serial", "--samples-per-block", "0"], "--samples-per-block must lie in 1..255, got 0"),
    (["--link", "shm", "--dbc", "rig.dbc"], "--dbc acts on --link can and serial only"),
])
def test_bad_fake_daq_flags_are_one_line_and_exit_2(argv, message, capsys):
    assert fake_daq_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rt-fake-daq: {message}")


def test_ctrl_c_pressed_again_and_again_never_loses_the_report_or_the_exit_status(tmp_path):
    """Ctrl-C, then Ctrl-C every 10 ms until the process is gone (an impatient user): the first stops the DAQ,
    the others change nothing, through the report and the interpreter's shutdown."""
    import time

    path = tmp_path.name  # a segment of this test's own
    daq = subprocess.Popen([sys.executable, "-m", "drivers.fake_daq_cli", "--link", "shm", "--shm-path",
                            f"/dev/shm/rotorsense-ctrlc-{path}", "--ring-ms", "100"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        banner = daq.stdout.readline()  # printed once its segment exists and its clock is compiled
        assert banner.startswith("fake DAQ on shared memory"), banner + daq.stderr.read()
        time.sleep(0.2)
        while daq.poll() is None:
            try:
                daq.send_signal(signal.SIGINT)
            except ProcessLookupError:
                break
            time.sleep(0.01)
        out, err = daq.communicate(timeout=60)
    finally:
        if daq.poll() is None:
            daq.kill()
    assert daq.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["ended"] == "SIGINT" and "Traceback" not in err
