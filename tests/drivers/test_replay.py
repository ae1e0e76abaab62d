"""The replay driver: a recording fed back through the DAQ-paced loop reproduces what the loop computed."""

import h5py
import numpy as np
import pytest

from hil.rig import model_rotor, rig_layout
from hil.config import RigConfig, overlay
from hil.recording_file import open_recording
from rt.cli import main
from rt.session import run

RATE_HZ = 10_000.0


def record(path, precision="full", **options):
    """A sim run at full precision (the replay sees what the loop saw, to the bit), read back."""
    result = run(overlay(RigConfig(), pace="fast", duration_s=0.3, controller="fxlms", fxlms_on_s=0.05, **options),
                 record=path, record_precision=precision)
    assert result.exit_status == 0
    recording = open_recording(path)
    return recording.columns, recording.ticks(), recording.gaps


def test_replaying_a_sim_recording_reproduces_its_virtual_displacement_and_commands_bit_for_bit(tmp_path):
    columns, original, _ = record(tmp_path / "sim.h5")
    assert main(["--driver", "replay", "--recording", str(tmp_path / "sim.h5"), "--replay-pace", "fast",
                 "--controller", "fxlms", "--fxlms-on", "0.05", "--quiet", "--record", str(tmp_path / "replay.h5"),
                 "--record-precision", "full", "--summary-json", str(tmp_path / "replay.json")]) == 0
    replayed = open_recording(tmp_path / "replay.h5").ticks()
    running = int(0.3 * RATE_HZ)  # before the original's stop ramp
    for name in ("virtual_2H_m", "virtual_3V_m", "filtered_voltage_2V_v", "command_2H_v", "command_2V_v",
                 "eddy_a_y", "eddy_b_z", "strain_3V", "force_2H"):  # the spec sensors come back as recorded
        k = columns.index(name)
        assert np.array_equal(replayed[:running, k], original[:running, k]), name
    assert np.max(np.abs(original[:running, columns.index("command_2H_v")] - 500.0)) > 0.01  # the FxLMS acted
    assert np.allclose(replayed[:running, 0], original[:running, 0], atol=1e-9)


def test_a_recorded_gap_comes_back_as_lost_samples_on_the_same_time_axis(tmp_path):
    columns, ticks, _ = record(tmp_path / "sim.h5")
    with h5py.File(tmp_path / "sim.h5", "r") as source, h5py.File(tmp_path / "cut.h5", "w") as handle:
        # the same run with 8 rows cut out (more than watchdog_ticks would fault), as a single-file recording
        for key in ("rate_hz", "config"):
            handle.attrs[key] = source.attrs[key]
        kept = np.r_[ticks[:1000], ticks[1008:]]
        handle.create_dataset("ticks", data=kept).attrs["columns"] = columns
    assert main(["--driver", "replay", "--recording", str(tmp_path / "cut.h5"), "--replay-pace", "fast",
                 "--quiet", "--record", str(tmp_path / "replay.h5"), "--duration", "0.3"]) == 0
    replayed = open_recording(tmp_path / "replay.h5").ticks()
    lost = replayed[:, columns.index("input_lost")] == 1
    assert lost.sum() == 8 and np.flatnonzero(lost)[0] == 1000
    assert np.allclose(np.diff(replayed[:2500, 0]), 1 / RATE_HZ)


def test_a_recording_without_spec_sensor_columns_replays_with_them_nan(tmp_path):
    columns, ticks, _ = record(tmp_path / "sim.h5")
    stacks = columns.index("input_lost") + 1  # what a recording held before the ring carried the spec sensors
    with h5py.File(tmp_path / "sim.h5", "r") as source, h5py.File(tmp_path / "old.h5", "w") as handle:
        for key in ("rate_hz", "config"):
            handle.attrs[key] = source.attrs[key]
        handle.create_dataset("ticks", data=ticks[:, :stacks]).attrs["columns"] = columns[:stacks]
    assert main(["--driver", "replay", "--recording", str(tmp_path / "old.h5"), "--replay-pace", "fast",
                 "--quiet", "--record", str(tmp_path / "replay.h5"), "--record-precision", "full"]) == 0
    replayed = open_recording(tmp_path / "replay.h5").ticks()
    assert np.all(np.isnan(replayed[:, stacks:])) and replayed.shape[1] == len(columns)
    k = columns.index("virtual_2H_m")
    assert np.array_equal(replayed[:2500, k], ticks[:2500, k])


def test_a_recording_without_raw_inputs_is_refused_with_the_reason(tmp_path, capsys):
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as handle:
        handle.attrs["rate_hz"] = RATE_HZ
        columns = rig_layout(model_rotor(RigConfig())).ring_columns[:21]  # before the raw voltage and current
        handle.create_dataset("ticks", data=np.zeros((10, 21))).attrs["columns"] = columns
    assert main(["--driver", "replay", "--recording", str(path), "--quiet"]) == 2
    assert "the recording has no column 'voltage_2H_v'" in capsys.readouterr().err


@pytest.mark.parametrize("argv,message", [
    (["--driver", "replay"], "[driver].recording: the replay driver needs a recording"),
    (["--driver", "replay", "--recording", "/nonexistent.h5"], "/nonexistent.h5: no such file"),
])
def test_bad_replay_input_is_one_line(argv, message, capsys):
    assert main(argv + ["--quiet"]) == 2
    assert message in capsys.readouterr().err


def test_original_pace_is_never_faster_than_the_recording(tmp_path):
    import time

    record(tmp_path / "sim.h5")
    began = time.monotonic()
    assert main(["--driver", "replay", "--recording", str(tmp_path / "sim.h5"), "--quiet",
                 "--summary-json", str(tmp_path / "s.json")]) == 0
    assert time.monotonic() - began >= 0.3  # 0.3 s of samples at their rate; only slower is possible


@pytest.mark.parametrize("sampling, stack_force", [("held", "charge"), ("ideal", "voltage")])
def test_a_replay_is_sampled_as_the_recorded_run_was(tmp_path, sampling, stack_force):
    """Its frames are the recorded DAQ's: the replay's config, and so its recording and its diagnosis, take the
    recorded run's [driver] sampling and what drove its stacks' force, not the defaults."""
    from diag.recording import diagnosis_stack_force
    from rt.build import build

    path = tmp_path / "sim.h5"
    assert run(overlay(RigConfig().replace("driver", sampling=sampling).replace("sim", stack_force=stack_force),
                       pace="fast", duration_s=0.1), record=path).exit_status == 0
    setup = build(RigConfig().replace("driver", name="replay", recording=str(path))
                  .replace("diagnosis", stack_force="charge" if stack_force == "voltage" else "voltage"))
    assert setup.config.driver.sampling == sampling
    assert diagnosis_stack_force(setup.config) == stack_force
