"""rt-loop as users run it."""

import json

import numpy as np
import pytest

from hil.config import RigConfig
from rt.cli import main


@pytest.mark.parametrize("given", ["ring=4,gmm=50,deg=90", "plane=ring4,gmm=50,deg=90"])
def test_fast_run_writes_a_summary(given, tmp_path, capsys):
    """``ring=4`` (earlier releases' form) and ``plane=ring4`` give one unbalance on the plane ring4."""
    path = tmp_path / "summary.json"
    code = main(["--driver", "sim", "--pace", "fast", "--duration", "0.3", "--quiet", "--seed", "2",
                 "--unbalance", given, "--summary-json", str(path)])
    assert code == 0
    summary = json.loads(path.read_text())
    assert summary["ticks"] >= 3000 and summary["faults"] == []
    assert summary["sim_unbalances"] == {"test": [{"plane": "ring4", "gmm": 50.0, "deg": 90.0}], "residual_gmm": 10.0,
                                         "from_spec": False}
    out = capsys.readouterr().out
    assert "ran" in out and "sim test unbalances: ring4 50 g mm at 90 deg; the rotor's own residual 10 g mm" in out


@pytest.mark.parametrize("flags, said", [
    ([], "ring2 100 g mm at 0 deg (the spec's default [[test_unbalances]]: a reference run needs --unbalance "
         "plane=ring2,gmm=0)"),
    (["--unbalance", "plane=ring2,gmm=0"], "none;"),
    # the same unbalance given explicitly is the user's: no word of a default
    (["--unbalance", "plane=ring2,gmm=100"], "ring2 100 g mm at 0 deg;"),
])
def test_a_run_says_which_test_unbalance_it_carries(flags, said, capsys):
    """The spec's default test unbalance is never recorded into a run meant as a reference unnoticed."""
    from rt.cli import unbalance_brief

    assert main(["--driver", "sim", "--pace", "fast", "--duration", "0.1", "--quiet", *flags]) == 0
    assert f"sim test unbalances: {said}" in capsys.readouterr().out
    test = [{"plane": "ring2", "gmm": 100.0, "deg": 0.0}] if not flags else [{"plane": "ring2", "gmm": 0.0, "deg": 0.0}]
    assert unbalance_brief({"test": test, "residual_gmm": 10.0}) == ("  unb ring2:100gmm@0" if not flags else
                                                                     "  unb none")
    assert unbalance_brief(None) == ""  # a link or a replay: no sim unbalance to tell


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--driver", "can", "--interface", "nosuchbus", "--rate", "5000"], "python-can interface 'nosuchbus'"),
        (["--duration", "-1"], "--duration must be a finite number > 0, got -1"),
        (["--unbalance", "ring=9,gmm=1"], "unbalance plane 'ring9' is not in the spec"),
        (["--unbalance", "plane=stage6,gmm=1"], "unbalance plane 'stage6' is not in the spec (planes: ring1, ring2, "
                                                "ring3, ring4; or node:N)"),
        (["--config", "/nonexistent.toml"], "cannot read"),
        (["--speed-rpm", "1e9"], "--speed-rpm: the speed program reaches 1e+09 rpm, outside the rig's operating range "
                                 "0..17700 rpm ([limits] of "),
        # a flag with no effect in the combination is an error, not a silent no-op
        (["--device", "/dev/ttyUSB0"], "--device acts on the serial driver only; this run uses the sim driver"),
        (["--driver", "can", "--interface", "virtual", "--baud", "9600"], "--baud acts on the serial driver only"),
        (["--driver", "can", "--interface", "virtual", "--seed", "3"], "--seed acts on the sim driver only"),
        (["--driver", "can", "--interface", "virtual", "--seed", "0"], "--seed acts on the sim driver only"),
        (["--fxlms-on", "1"], "--fxlms-on switches the FxLMS on, but the controller is 'off'"),
        (["--controller", "ppf", "--fxlms-on", "1"], "but the controller is 'ppf'"),
        (["--two-unbalances"], "--two-unbalances needs a live diagnosis: give --reference REF"),
        (["--excite-actuators", "2H"], "--excite-actuators needs an excitation"),
        (["--dwell", "2"], "--dwell is the time at each of --steps-rpm, and the run has no steps"),
    ],
)
def test_bad_input_exits_2_with_a_reason(argv, message, capsys):
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and not any("Traceback" in line for line in err)


@pytest.mark.parametrize("given, message", [
    ("plane=ring2", "--unbalance must be plane=NAME,gmm=G[,deg=P] (a plane of the spec), got 'plane=ring2'"),
    ("plane=,gmm=1", "--unbalance must be plane=NAME,gmm=G[,deg=P]"),
    ("plane=ring2,gmm=1,phase=3", "--unbalance must be plane=NAME,gmm=G[,deg=P]"),
    ("plane=ring2,gmm=x", "--unbalance gmm and deg must be numbers, got 'plane=ring2,gmm=x'"),
    ("plane=ring2,gmm=-1", "--unbalance gmm must be a finite number >= 0 and deg finite"),
    ("plane=ring2,gmm=nan", "--unbalance gmm must be a finite number >= 0 and deg finite"),
    ("plane=ring2,gmm=1,deg=inf", "--unbalance gmm must be a finite number >= 0 and deg finite"),
    ("plane=ring3,plane=ring2,gmm=1", "--unbalance gives plane twice, in 'plane=ring3,plane=ring2,gmm=1'"),
])
def test_a_malformed_unbalance_is_refused_by_its_flag(given, message, capsys):
    with pytest.raises(SystemExit) as caught:
        main(["--unbalance", given, "--quiet"])
    assert caught.value.code == 2 and message in capsys.readouterr().err


def test_bad_config_file_names_the_field(tmp_path, capsys):
    path = tmp_path / "rig.toml"
    path.write_text("[controller]\nmode = 'magic'\n")
    assert main(["--config", str(path), "--quiet"]) == 2
    assert "[controller].mode must be one of" in capsys.readouterr().err


def test_rt_bench_reports_floor_loop_and_naive(tmp_path, capsys):
    from rt.bench import main as bench_main

    out = tmp_path / "bench.json"
    md = tmp_path / "BENCH.md"
    md.write_text("# Benchmarks\n")
    assert bench_main(["--duration", "0.2", "--json", str(out), "--write", str(md)]) == 0
    result = json.loads(out.read_text())
    assert {"stall_floor", "loop", "naive", "ratio"} <= set(result)
    assert result["loop"]["ticks"] >= 2000
    written = md.read_text()
    assert written.count("<!-- rt-bench:begin -->") == written.count("<!-- rt-bench:end -->") == 1
    assert "<!--" not in capsys.readouterr().out  # the markers go into the file, not onto the terminal
    assert bench_main(["--duration", "0.2", "--write", str(md)]) == 0  # a second write replaces the section
    assert md.read_text().count("<!-- rt-bench:begin -->") == 1
    assert bench_main(["--duration", "0"]) == 2
    assert bench_main(["--duration", "0.2", "--write", str(tmp_path / "missing" / "B.md")]) == 2  # before measuring
    assert "--write " in capsys.readouterr().err


def test_identified_selfsense_table_from_the_config_file_is_used(tmp_path, capsys):
    path = tmp_path / "rig.toml"
    path.write_text("[loop]\npace = 'fast'\nduration_s = 0.3\n[selfsense]\namplitude_v = [10.0, 100.0]\n"
                    "capacitance_f = [2.0e-6, 2.1e-6]\nloss_angle_rad = [0.01, 0.02]\n[diagnosis]\nrevolutions = 4\n")
    assert main(["--config", str(path), "--quiet"]) == 0
    path.write_text("[selfsense]\namplitude_v = [10.0]\ncapacitance_f = [-2.0e-6]\nloss_angle_rad = [0.0]\n")
    assert main(["--config", str(path), "--quiet"]) == 2
    assert "negative capacitance" in capsys.readouterr().err


def test_an_unrecorded_fast_run_waits_for_the_diagnosis_thread_and_loses_nothing(tmp_path):
    """A 100-row ring read every 20 ms is always full when read: the loop must leave the reader its last slot."""
    config = tmp_path / "tiny_ring.toml"
    config.write_text("[loop]\nring_seconds = 0.01\n")
    summary = tmp_path / "summary.json"
    assert main(["--driver", "sim", "--config", str(config), "--pace", "fast", "--duration", "0.3", "--quiet",
                 "--summary-json", str(summary)]) == 0
    result = json.loads(summary.read_text())
    assert result["ticks"] >= 3000 and result["diagnosis_thread"]["rows_lost"] == 0


def test_sigusr1_clears_a_latched_fault_of_a_running_rt_loop(tmp_path):
    """A DAQ glitch (one NaN current sample, replayed at its original pace) latches a fault; SIGUSR1 to the
    running process clears it, the summary keeps it marked cleared, and the run ends with status 0."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import h5py

    from hil.config import RigConfig, overlay
    from hil.recording_file import open_recording
    from rt.session import run

    source = tmp_path / "sim.h5"
    # 10 s: on a loaded host the recording shows its rows seconds after the loop ran them, and the clear must
    # reach the replay before its end
    assert run(overlay(RigConfig(), pace="fast", duration_s=10.0), record=source,
               record_precision="full").exit_status == 0
    recording = open_recording(source)
    ticks = recording.ticks()
    ticks[5000, recording.columns.index("current_2V_a")] = np.nan  # 0.5 s into the run
    glitched = tmp_path / "glitch.h5"
    with h5py.File(glitched, "w") as handle:  # the single-file format the reader keeps reading
        handle.attrs["rate_hz"] = recording.rate_hz
        handle.attrs["config"] = json.dumps(recording.config)
        handle.create_dataset("ticks", data=ticks).attrs["columns"] = recording.columns
    out, summary, lenient = tmp_path / "out.h5", tmp_path / "s.json", tmp_path / "lenient.toml"
    # real time on a loaded test machine: overruns, a starved replay thread (the link watchdog, 100 ms: beside
    # three busy processes on 2 cores it latched once) and held samples (the stale-input watchdog) must not
    # latch a second fault of their own; what is tested is the clear
    lenient.write_text("[safety]\nmax_consecutive_overruns = 1000000\nwatchdog_ticks = 20000\n"
                       "[driver]\nwatchdog_ms = 2000\ngive_up_s = 10\n")
    process = subprocess.Popen([sys.executable, "-m", "rt.cli", "--driver", "replay", "--recording", str(glitched),
                                "--replay-pace", "original", "--quiet", "--record", str(out), "--summary-json",
                                str(summary), "--config", str(lenient)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    rows = 0
    while time.monotonic() < deadline and rows < 15_000 and process.poll() is None:  # 1 s past the glitch
        time.sleep(0.2)
        if out.exists():
            rows = open_recording(out).rows
    assert rows >= 15_000, process.communicate()[1][-2000:]
    os.kill(process.pid, signal.SIGUSR1)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    faults = json.loads(summary.read_text())["faults"]
    assert len(faults) == 1 and faults[0]["cleared"] and faults[0]["tick"] in (5000, 5001)  # as the loop latched it
    assert faults[0]["reason"].startswith("non-finite input sample")
    assert f"SIGUSR1: cleared the fault at tick {faults[0]['tick']} (" in err


def test_the_self_sensing_band_follows_the_rate_where_the_config_does_not_set_it():
    from hil.config import overlay, selfsense_order, selfsense_pass_hi_hz

    for rate, order, upper in ((10_000.0, 200, 1000.0), (5_000.0, 200, 1000.0), (2_000.0, 100, 800.0)):
        config = overlay(RigConfig(), rate_hz=rate)
        assert (selfsense_order(config), selfsense_pass_hi_hz(config)) == (order, upper)
    given = RigConfig().replace("selfsense", order=120, pass_hi_hz=600.0)
    assert (selfsense_order(given), selfsense_pass_hi_hz(given)) == (120, 600.0)  # the config's own win


def test_the_serial_links_rate_runs_the_sim_and_self_senses_the_1x(tmp_path):
    """docs/drivers.md's serial rate (2 kHz) without a hand-written config: the derived band (order 100,
    40-800 Hz) keeps the self-sensed 1X within 2 % of the true stack elongation's."""
    path = tmp_path / "s.json"
    assert main(["--rate", "2000", "--duration", "2", "--pace", "fast", "--quiet", "--summary-json", str(path)]) == 0
    one_x = json.loads(path.read_text())["one_x"]
    for name, seen in one_x["virtual"].items():
        assert seen["amplitude_um"] == pytest.approx(one_x["true"][name]["amplitude_um"], rel=0.02), name


def test_a_rate_the_plant_cannot_step_names_the_lowest_that_can(capsys):
    import math

    import scipy.linalg

    from hil.rig import model_rotor

    rotor = model_rotor(RigConfig())
    first_mode_hz = np.sqrt(scipy.linalg.eigh(rotor.K, rotor.M, eigvals_only=True).min()) / (2 * np.pi)
    assert main(["--rate", "123", "--duration", "1", "--pace", "fast", "--quiet", "--speed-rpm", "3000"]) == 2
    err = capsys.readouterr().err
    above_hz = math.ceil(first_mode_hz * 10) / 10
    assert f"the rotor's first mode is at {first_mode_hz:.1f} Hz, which a rate of at least " \
           f"{math.ceil(above_hz / 0.4)} Hz can step with max_mode_hz >= {above_hz:.1f} Hz" in err
    assert "sim: sim:" not in err and "[driver] sim: the plant: " in err


def test_a_max_mode_hz_above_what_the_rate_steps_is_refused_naming_both(capsys, tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text("[sim]\nmax_mode_hz = 9000\n")
    assert main(["--config", str(config), "--duration", "0.1", "--pace", "fast", "--quiet"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == ("rt-loop: [sim].max_mode_hz must be <= 0.4 x [loop].rate_hz = 4000 Hz (the plant's RK4 step is "
                    "unstable above), got 9000: lower it or raise the rate")


def test_a_rate_too_low_for_the_derived_self_sensing_filter_is_refused_with_the_way_out(capsys):
    assert main(["--rate", "600", "--duration", "1", "--pace", "fast", "--quiet", "--speed-rpm", "3000"]) == 2
    assert ("[loop].rate_hz 600 Hz: the self-sensing filter is derived from the rate from 800 Hz up (order 40 "
            "there); below, set [selfsense].order and pass_hi_hz yourself") in capsys.readouterr().err


def test_the_fxlms_step_follows_the_rate_where_the_config_does_not_set_it():
    from hil.config import fxlms_mu, overlay

    for rate, mu in ((10_000.0, 0.03), (5_000.0, 0.06), (2_000.0, 0.15), (500.0, 0.5), (100.0, 0.5)):
        assert fxlms_mu(overlay(RigConfig(), rate_hz=rate)) == pytest.approx(mu, rel=1e-12), rate
    assert fxlms_mu(RigConfig()) == 0.03  # exactly: the documented 10 kHz runs stay bit for bit
    assert fxlms_mu(overlay(RigConfig(), rate_hz=2000.0).replace("controller", fxlms_mu=0.2)) == 0.2


def _fxlms_residuals(rate_hz, mu=0.0):
    """1X of the true 2H elongation 0.5 and 1.5 s after an FxLMS switch-on at 0.5 s, as fractions of before."""
    from hil.config import overlay
    from rt import loop
    from rt.build import build
    from rt.links import one_x_amplitude as one_x

    config = overlay(RigConfig(), pace="fast", duration_s=2.2, controller="fxlms", fxlms_on_s=0.5, rate_hz=rate_hz)
    setup = build(config.replace("controller", fxlms_mu=mu))
    loop.run_loop(*setup.kernel_args())
    rows, _ = setup.ring.reader().read()
    column = setup.layout.ring_columns.index("true_2H_m")

    def amplitude(start_s, stop_s):
        inside = (rows[:, 0] >= start_s) & (rows[:, 0] < stop_s)
        return one_x(rows[inside], column, config.sim.speed_rpm)

    before = amplitude(0.1, 0.5)
    return np.array([amplitude(1.0, 1.15), amplitude(2.0, 2.15)]) / before


def test_fxlms_adapts_in_the_same_loop_time_at_the_serial_rate_as_at_10_khz():
    """The derived step (0.15 at 2 kHz) leaves the same fraction of the 1X 0.5 s and 1.5 s after switch-on as
    0.03 at 10 kHz, within 3 points; the 10 kHz step taken at 2 kHz would leave far more."""
    at_10_khz = _fxlms_residuals(10_000.0)
    at_2_khz = _fxlms_residuals(2_000.0)
    assert at_10_khz[1] < 0.3  # adapting, not yet settled: the comparison can tell rates apart
    np.testing.assert_allclose(at_2_khz, at_10_khz, atol=0.03)
    unscaled = _fxlms_residuals(2_000.0, mu=0.03)
    assert np.all(unscaled > at_10_khz + 0.2)


@pytest.fixture
def fast_rig(tmp_path):
    """A config whose rig is the IMS preset stated to run up to 100000 rpm ([limits], [adc]), so that a speed
    program can reach beyond the self-sensing band (what the band's refusal is about) within the rig's range."""
    from hil.presets import preset_path

    text = preset_path("ims_testbench").read_text()
    assert "speed_max_rpm = 17700.0" in text
    spec = tmp_path / "fast_rig.toml"
    # its speed coded 0..131070 rpm, its currents +-3.3 A (at 70000 rpm the stacks draw about 1 A)
    spec.write_text(text.replace("speed_max_rpm = 17700.0", "speed_max_rpm = 100000.0")
                    .replace("[limits]\n", "[limits]\ncurrent_max_a = 3.0\n")
                    + "\n[adc]\nspeed_resolution_rpm = 2.0\nspeed_centre_rpm = 65536.0\ncurrent_resolution_a = 1e-4\n")
    config = tmp_path / "fast.toml"
    config.write_text(f'[sim]\nspec = "{spec}"\n')
    return config


@pytest.mark.parametrize("argv,message", [
    (["--speed-rpm", "70000"],
     "[selfsense]: the run's 1X reaches 1166.67 Hz (70000 rpm), above the self-sensing band's upper edge "
     "pass_hi_hz = 1000 Hz, so the controllers would act on an attenuated displacement; set "
     "[selfsense].pass_hi_hz between 1166.67 and 4545.45 Hz (its stop edge 1.1 x pass_hi_hz below half the rate), "
     "the band derived from the rate stops at 1000 Hz"),
    (["--rate", "2000", "--ramp-rpm", "8000:54000:10"],  # 900 Hz at the top; 800 Hz the band at 2 kHz
     "[selfsense]: the run's 1X reaches 900 Hz (54000 rpm), above the self-sensing band's upper edge "
     "pass_hi_hz = 800 Hz, so the controllers would act on an attenuated displacement; set "
     "[selfsense].pass_hi_hz between 900 and 909.091 Hz (its stop edge 1.1 x pass_hi_hz below half the rate), "
     "or leave it 0 and run at 2250 Hz or more, where the band derived from the rate reaches it"),
    (["--rate", "2000", "--ramp-rpm", "8000:57000:10"],  # 950 Hz: beyond any band edge at 2 kHz (909 Hz)
     "[selfsense]: the run's 1X reaches 950 Hz (57000 rpm), above the self-sensing band's upper edge "
     "pass_hi_hz = 800 Hz, so the controllers would act on an attenuated displacement; no pass_hi_hz at 2000 Hz "
     "holds it (its stop edge 1.1 x pass_hi_hz must lie below half the rate): run at 2090 Hz or more and set "
     "pass_hi_hz, or leave it 0 and run at 2375 Hz or more, where the band derived from the rate reaches it"),
])
def test_a_controlled_run_whose_1x_leaves_the_self_sensing_band_is_refused(argv, message, capsys, fast_rig):
    assert main([*argv, "--controller", "ppf", "--duration", "0.1", "--pace", "fast", "--quiet",
                 "--config", str(fast_rig)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"rt-loop: {message}"


def test_an_uncontrolled_run_above_the_band_still_runs(fast_rig):
    assert main(["--speed-rpm", "70000", "--duration", "0.05", "--pace", "fast", "--quiet",
                 "--config", str(fast_rig)]) == 0


def test_a_speed_beyond_the_rigs_stated_range_is_refused_open_loop_too(capsys):
    """The IMS preset states 0-17700 rpm ([limits]); 70000 rpm is refused before anything is built, controller
    or not (the self-sensing would read 0.1 um against a true 9 um there)."""
    assert main(["--speed-rpm", "70000", "--duration", "0.05", "--pace", "fast", "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("rt-loop: --speed-rpm: the speed program reaches 70000 rpm, outside "
                                              "the rig's operating range 0..17700 rpm ([limits] of ")


def test_the_summary_of_a_run_without_a_tick_prints_without_percentiles():
    # a link that never delivered leaves no tick to time (beside a busy process a second rig PC once did):
    # the summary says so instead of raising on the missing percentiles
    import io

    from hil.config import overlay
    from rt.cli import print_summary
    from rt.session import run

    summary = run(overlay(RigConfig(), pace="fast", duration_s=0.05)).summary
    summary = {**summary, "pace": "realtime", "compute_time_us": dict.fromkeys(summary["compute_time_us"]),
               "lateness_us": dict.fromkeys(summary["lateness_us"])}
    out = io.StringIO()
    print_summary(summary, out)
    assert "tick compute p50 none, p99 none, p99.9 none, max none;" in out.getvalue()
    assert "wake lateness p50 none, p99 none, max none" in out.getvalue()
