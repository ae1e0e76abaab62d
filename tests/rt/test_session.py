"""The session API: a run from Python returns what rt-loop's --summary-json writes; flags go on a config in one
place (hil.config.overlay)."""

import gc
import json

import pytest

from hil.recording_file import RecordingError
from hil.config import ConfigError, RigConfig, overlay, steps_duration_s
from rt.cli import main
from rt.session import RunResult, Session, run

FAST = dict(pace="fast", duration_s=0.5, seed=4, controller="ppf")


def test_a_run_returns_exactly_what_rt_loop_writes_as_its_summary(tmp_path):
    result = run(overlay(RigConfig(), **FAST))
    assert isinstance(result, RunResult) and result.exit_status == 0 and result.faults == []
    assert main(["--pace", "fast", "--duration", "0.5", "--seed", "4", "--controller", "ppf", "--quiet",
                 "--summary-json", str(tmp_path / "s.json")]) == 0
    written = json.loads((tmp_path / "s.json").read_text())
    assert set(written) == set(result.summary)
    assert written["ticks"] == result.summary["ticks"] == 5026
    assert written["actuators"] == result.summary["actuators"]  # the same seed: the same run, bit for bit
    assert result.reference["format"] == "rotorsense-reference-1"


def test_a_recorded_run_says_where_and_how_much(tmp_path):
    result = run(overlay(RigConfig(), **FAST), record=tmp_path / "r.h5")
    recording = result.summary["recording"]
    on_disk = (tmp_path / "r.h5").stat().st_size + sum(p.stat().st_size for p in (tmp_path / "r.h5.parts").iterdir())
    assert recording == {"file": str(tmp_path / "r.h5"), "rows": 5026, "rows_lost": 0, "error": None,
                         "rows_not_recorded": 0, "precision": "compact", "bytes": on_disk, "values_saturated": 0}
    with pytest.raises(ValueError, match="record_precision must be one of compact, full, got 'half'"):
        Session(overlay(RigConfig(), **FAST), record=tmp_path / "x.h5", record_precision="half")
    assert not (tmp_path / "x.h5").exists()


def test_bad_input_is_refused_before_any_tick(tmp_path):
    with pytest.raises(ConfigError, match=r"\[controller\].mode must be one of"):
        overlay(RigConfig(), controller="magic")
    with pytest.raises(RecordingError, match="the folder .*missing does not exist"):
        Session(overlay(RigConfig(), **FAST), record=tmp_path / "missing" / "r.h5")
    session = Session(overlay(RigConfig(), **FAST))
    session.run()
    with pytest.raises(RuntimeError, match="a Session runs once"):
        session.run()


def test_a_speed_given_replaces_the_configs_speed_program():
    steps = RigConfig().replace("sim", steps_rpm=(8000.0, 9000.0), ramp_rpm=(1.0, 2.0, 3.0))
    assert overlay(steps, speed_rpm=7000.0).sim.steps_rpm == () and overlay(steps, speed_rpm=7000.0).sim.ramp_rpm == ()
    ramped = overlay(steps, ramp_rpm=(4000.0, 8000.0, 18.0))
    assert ramped.sim.steps_rpm == () and ramped.sim.ramp_rpm == (4000.0, 8000.0, 18.0)
    kept = overlay(steps, seed=3)
    assert kept.sim.steps_rpm == (8000.0, 9000.0) and kept.loop.duration_s == steps_duration_s(kept.sim) == 7.0
    assert overlay(steps, seed=3, duration_s=2.0).loop.duration_s == 2.0
    excited = overlay(RigConfig(), excite="chirp", excite_actuators=("2V",))
    assert excited.excitation.actuators == ("2V",) and excited.loop.duration_s == 0.5 + 20.0 + 0.5
    with pytest.raises(ConfigError, match="unknown run option 'colour'"):
        overlay(RigConfig(), colour="red")


def test_rt_loop_s_speed_flag_overrides_a_configs_steps(tmp_path, capsys):
    (tmp_path / "rig.toml").write_text("[sim]\nsteps_rpm = [8000.0, 9000.0]\n")
    assert main(["--config", str(tmp_path / "rig.toml"), "--speed-rpm", "6000", "--pace", "fast", "--quiet",
                 "--summary-json", str(tmp_path / "s.json")]) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["ticks"] == 100026  # the default 10 s, not the steps' 7 s
    assert summary["one_x"]["speed_rpm"] == pytest.approx(6000.0)  # at 6000 rpm, not 8000 then 9000


def test_a_callback_that_fails_ends_the_run_cleanly(tmp_path):
    """The loop is stopped, the diagnosis thread joined and the recording closed: the file reads back."""
    import threading

    import h5py

    def broken(status):
        raise BrokenPipeError("the status display went away")

    session = Session(overlay(RigConfig(), pace="realtime", duration_s=5.0), record=tmp_path / "r.h5")
    with pytest.raises(BrokenPipeError):
        session.run(status=broken)
    assert not [t for t in threading.enumerate() if t.name in ("rt-loop", "rt-diagnosis", "rt-recorder")]
    with h5py.File(tmp_path / "r.h5", "r") as handle:  # closed: plain h5py opens it
        assert handle["ticks"].shape[0] > 0


def test_a_session_that_never_runs_releases_its_recording(tmp_path):
    session = Session(overlay(RigConfig(), **FAST), record=tmp_path / "r.h5")
    session.close()
    assert list(tmp_path.iterdir()) == []  # no run, no recording left to block the path
    Session(overlay(RigConfig(), **FAST), record=tmp_path / "r.h5").close()  # and no lock held


def test_a_session_walks_only_what_its_run_allocated_while_the_loop_runs():
    cfg = RigConfig().replace("loop", duration_s=0.6, pace="realtime", status_hz=5.0)
    seen = []
    Session(cfg).run(status=lambda status: seen.append((gc.get_freeze_count(), len(gc.get_objects()))))
    assert seen, "no status while the loop ran"
    frozen, walked = seen[-1]
    # out of reach of a full collection (0.2 s for them): the model, numba and scipy the build made
    assert frozen > 100_000 and walked < frozen / 10
    assert gc.get_freeze_count() == 0
