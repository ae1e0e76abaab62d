"""rt-diag through the whole HIL chain: rt-loop recordings (virtual sensors, noise, the plant's own hysteresis,
reference and case with different seeds) -> phasors -> LS / WLS -> location (thesis Table 6.2 (b) situation)."""

import json

import pytest

from diag.api import diagnose

from diag.cli import main as diag_main
from rt.cli import main as loop_main
from hil.config import CLOSED_LOOP_FIT_AMPLITUDES_V, RigConfig, overlay
from rt.session import run
from tests.diag._runs import SPEEDS, ring, stationary_run


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("diag")
    paths = {}
    for name, unbalance, seed in (("case", ring(2, 100), 11), ("reference", ring(2, 0), 12)):
        paths[name] = folder / f"{name}.h5"
        stationary_run([unbalance], seed, record=paths[name])
    paths["two"] = folder / "two.h5"
    stationary_run([ring(2, 100), ring(4, 60, 90)], 14, record=paths["two"])
    paths["one_speed"] = folder / "one.h5"
    assert run(overlay(RigConfig(), pace="fast", speed_rpm=9000.0, duration_s=1.0, seed=13),
               record=paths["one_speed"]).exit_status == 0
    return paths


@pytest.mark.parametrize("method", ["ls", "wls"])
def test_finds_ring_2_magnitude_and_phase_from_virtual_sensors(recordings, method, capsys, tmp_path):
    plot = tmp_path / "residual.png"
    assert diag_main([str(recordings["case"]), "--reference", str(recordings["reference"]), "--method", method,
                      "--json", "--plot", str(plot)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["detected"] and result["location"] == "ring2" and result["margin"] > 5
    assert result["magnitude_gmm"] == pytest.approx(100.0, rel=0.05)
    assert abs(result["phase_deg"]) <= 3.0
    assert len(result["operating_points"]) == 3
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_two_simultaneous_unbalances_through_the_hil_chain(recordings, capsys):
    assert diag_main([str(recordings["two"]), "--reference", str(recordings["reference"]), "--method", "ls",
                      "--two-unbalances", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    pair = result["two_unbalances"]
    assert pair["location"] == ["ring2", "ring4"]
    assert pair["magnitude_gmm"] == pytest.approx([100.0, 60.0], rel=0.05)
    assert abs(pair["phase_deg"][0]) <= 3.0 and abs(pair["phase_deg"][1] - 90.0) <= 3.0
    assert pair["relative_residual"] < 0.2 * pair["single_relative_residual"]  # one unbalance cannot explain it
    assert pair["pairs_skipped_inseparable"] == 1


def test_a_saved_reference_serves_as_the_recording_does(recordings, tmp_path, capsys):
    """The loop saves the operating points it computed from its own (float64) rows: the same as rt-diag takes
    from a full-precision recording of that run, and within the last printed digit of a compact one."""
    saved, full = tmp_path / "ref.json", tmp_path / "full.h5"
    saved.write_text(json.dumps(stationary_run([ring(2, 0)], 12, record=full, record_precision="full").reference))
    results = []
    for reference in (full, saved, recordings["reference"]):  # the same run (seed 12): full, saved, compact
        assert diag_main([str(recordings["case"]), "--reference", str(reference), "--json"]) == 0
        results.append(json.loads(capsys.readouterr().out))
    assert results[1]["magnitude_gmm"] == pytest.approx(results[0]["magnitude_gmm"], rel=1e-9)
    assert results[1]["phase_deg"] == pytest.approx(results[0]["phase_deg"], abs=1e-7)
    assert results[2]["magnitude_gmm"] == pytest.approx(results[0]["magnitude_gmm"], abs=0.005)  # printed: 0.01
    assert results[2]["phase_deg"] == pytest.approx(results[0]["phase_deg"], abs=0.005)
    assert results[2]["magnitude_gmm"] != results[0]["magnitude_gmm"]  # the compact one is quantised


@pytest.mark.parametrize("content, message", [
    (b"{}", "not a rotorsense reference"),
    (b"\x00\x01binary", "neither HDF5 nor JSON"),
    (b'{"format": "rotorsense-reference-1", "sensors": "true", "window_revolutions": 16, "bin_rpm": 100.0}',
     "taken with sensors = 'true'"),
    (b'{"format": "rotorsense-reference-1", "sensors": "virtual", "window_revolutions": 16, "bin_rpm": 100.0, '
     b'"spec": "ims_testbench", "points": [{"speed_rpm": 8000, "windows": 3, "phasors": [[1, 0]]}]}',
     "8 finite phasors"),
])
def test_a_bad_reference_file_is_refused_with_the_reason(recordings, tmp_path, capsys, content, message):
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    assert diag_main([str(recordings["case"]), "--reference", str(bad)]) == 2
    assert message in capsys.readouterr().err


def test_one_common_speed_is_not_enough(recordings, capsys):
    assert diag_main([str(recordings["one_speed"]), "--reference", str(recordings["reference"])]) == 2
    assert "at least two operating points" in capsys.readouterr().err


def test_a_file_that_is_no_recording_is_refused(tmp_path, capsys):
    bogus = tmp_path / "x.h5"
    bogus.write_bytes(b"not hdf5")
    assert diag_main([str(bogus), "--reference", str(bogus)]) == 2
    assert "not an rt-loop recording" in capsys.readouterr().err


def test_rt_loop_diagnoses_live_against_a_reference(recordings, tmp_path, capsys):
    """Through rt-loop's flags: its summary JSON and its printed summary say the same."""
    summary = tmp_path / "summary.json"
    assert loop_main(["--driver", "sim", "--pace", "fast", "--steps-rpm", ",".join(f"{s:g}" for s in SPEEDS),
                      "--dwell", "1.5", "--quiet", "--seed", "15", "--unbalance", "ring=4,gmm=80,deg=60",
                      "--reference", str(recordings["reference"]), "--summary-json", str(summary)]) == 0
    diagnosis = json.loads(summary.read_text())["diagnosis"]
    assert diagnosis["status"] == "estimated" and diagnosis["detected"] and diagnosis["location"] == "ring4"
    assert diagnosis["magnitude_gmm"] == pytest.approx(80.0, rel=0.05) and abs(diagnosis["phase_deg"] - 60.0) <= 3.0
    assert set(diagnosis["relative_residual"]) == {"ring1", "ring2", "ring3", "ring4"}
    assert diagnosis["method"] == "wls" and len(diagnosis["operating_points"]) == 3 and diagnosis["margin"] > 5
    assert "location ring4" in capsys.readouterr().out


def test_rt_loop_refuses_a_reference_it_cannot_use(recordings, tmp_path, capsys):
    assert loop_main(["--driver", "sim", "--pace", "fast", "--duration", "0.1", "--quiet",
                      "--reference", str(recordings["one_speed"])]) == 2
    assert "at least two stationary speeds" in capsys.readouterr().err
    assert loop_main(["--driver", "sim", "--pace", "fast", "--duration", "0.1", "--quiet",
                      "--reference", str(tmp_path / "none.h5")]) == 2
    assert "not an rt-loop recording" in capsys.readouterr().err


def test_closed_loop_correction_finds_the_unbalance_while_fxlms_cancels_it(tmp_path, capsys):
    """Thesis Table 6.8 situation: FxLMS on 2H/2V at 8000 and 10000 rpm, 74 g mm at ring 3; off-line and live."""
    paths = {name: tmp_path / f"{name}.h5" for name in ("case", "reference")}
    runs = {}
    for name, unbalance, seed, reference in (("reference", ring(3, 0), 32, None),
                                             ("case", ring(3, 74, 120), 31, paths["reference"])):
        config = overlay(RigConfig(), pace="fast", steps_rpm=(8000.0, 10000.0), dwell_s=6.0, controller="fxlms",
                         unbalances=(unbalance,), seed=seed)
        runs[name] = run(config, record=paths[name], reference=reference)
        assert runs[name].exit_status == 0
    capsys.readouterr()
    results, warned = {}, {}
    for flag in ([], ["--closed-loop"]):
        assert diag_main([str(paths["case"]), "--reference", str(paths["reference"]), "--method", "ls", "--json"]
                         + flag) == 0
        printed = capsys.readouterr()
        results[bool(flag)] = json.loads(printed.out)
        warned[bool(flag)] = [line for line in printed.err.splitlines() if line.startswith("rt-diag: warning:")]
    # FxLMS holds 2H/2V at a few volts, below the default table's 10 V row: said, for the closed-loop reading only
    assert warned[False] == [] and results[False]["warnings"] == []
    assert len(warned[True]) == 1 and results[True]["warnings"] == [warned[True][0][len("rt-diag: warning: "):]]
    assert "first row (10 V)" in warned[True][0] and ": 2H " in warned[True][0] and "3H" not in warned[True][0]
    live = runs["case"].summary["diagnosis"]
    for corrected in (results[True], live):
        assert corrected["location"] == "ring3" and corrected["closed_loop"]
        assert corrected["magnitude_gmm"] == pytest.approx(74.0, rel=0.10)
        assert abs(corrected["phase_deg"] - 120.0) <= 10.0
    assert abs(results[False]["magnitude_gmm"] - 74.0) > 0.2 * 74.0  # without eq. 5.36 the controller hides it
    # with the true elongations both voltage sources give the unbalance within the issue's 2 % / 1.5 deg, located
    # (tools/closed_loop_budget.py: worst over its grid 0.17 % / 0.13 deg with the commands, 0.16 % / 0.09 deg
    # measured); the commands through the path inverted (the build before) put estimates up to 9 deg off
    for voltages in ("command", "measured"):
        owned = diagnose(paths["case"], paths["reference"], method="ls", sensors="true", closed_loop=True,
                         voltages=voltages)
        assert owned["magnitude_gmm"] == pytest.approx(74.0, rel=0.02) and owned["located"]
        assert abs(owned["phase_deg"] - 120.0) <= 1.5 and owned["voltages"] == voltages


def test_closed_loop_self_sensed_diagnosis_within_the_issues_bounds_with_the_table_fitted_down_to_half_a_volt(
        tmp_path, capsys):
    """FxLMS holds the driven stacks at a few volts: with rows down to 0.5 V the self-sensed displacement gives the
    unbalance within 2 % / 1.5 deg, located, off-line and live (tools/closed_loop_budget.py --fit-amplitudes
    closed-loop: worst over its grid 0.14 % / 0.30 deg; the default table's 4.35 % / 1.88 deg)."""
    paths = {name: tmp_path / f"{name}.h5" for name in ("case", "reference")}
    runs = {}
    for name, unbalance, seed, reference in (("reference", ring(2, 0), 42, None),
                                             ("case", ring(2, 103, 30), 41, paths["reference"])):
        config = overlay(RigConfig().replace("selfsense", fit_amplitudes_v=CLOSED_LOOP_FIT_AMPLITUDES_V), pace="fast",
                         steps_rpm=(8000.0, 10000.0), dwell_s=6.0, controller="fxlms", unbalances=(unbalance,),
                         seed=seed)
        runs[name] = run(config, record=paths[name], reference=reference)
        assert runs[name].exit_status == 0
    capsys.readouterr()
    assert diag_main([str(paths["case"]), "--reference", str(paths["reference"]), "--method", "ls", "--json",
                      "--closed-loop"]) == 0
    printed = capsys.readouterr()
    held = json.loads(printed.out)
    assert held["warnings"] == [] and "warning" not in printed.err  # the table starts below the stacks' 1X
    for result in (held, runs["case"].summary["diagnosis"]):
        assert result["location"] == "ring2" and result["located"] and result["closed_loop"]
        assert result["magnitude_gmm"] == pytest.approx(103.0, rel=0.02) and abs(result["phase_deg"] - 30.0) <= 1.5
    # the DAQ's hold modelled, the measured voltages and the commands agree (the grid: within 0.1 deg)
    command = diagnose(paths["case"], paths["reference"], method="ls", closed_loop=True, voltages="command")
    assert abs(command["phase_deg"] - held["phase_deg"]) < 0.1 and held["sampling"] == "held"
    # --sampling ideal reads both recordings as the diagnosis before the hold was modelled: the measured voltages'
    # hold lag and the stacks' images left in (1.36 deg of voltage phase at 10000 rpm here)
    assert diag_main([str(paths["case"]), "--reference", str(paths["reference"]), "--method", "ls", "--json",
                      "--closed-loop", "--sampling", "ideal"]) == 0
    ideal = json.loads(capsys.readouterr().out)
    assert ideal["sampling"] == "ideal" and abs(ideal["phase_deg"] - held["phase_deg"]) > 0.2


def test_closed_loop_diagnosis_of_stacks_whose_force_follows_their_charge(tmp_path, capsys):
    """[sim] stack_force = "charge": the stroke carries the plays' hysteresis, so eq. 5.36 with the force linear in
    the voltage phasor leaves the unbalance a few percent off (tools/closed_loop_budget.py --stack-force charge
    --fit-amplitudes closed-loop: worst over its grid 3.14 % / 0.88 deg); through each stack's stroke describing
    function at its voltage's amplitude (the diagnosis's default for such a recording, and the live one's) within
    2 % / 1.5 deg, located (the grid: 0.41 % / 0.39 deg). The grid's worst linear reading is a case of 103 g mm
    at 30 deg at ring 2, where FxLMS needs the most voltage."""
    paths = {name: tmp_path / f"{name}.h5" for name in ("case", "reference")}
    runs = {}
    for name, unbalance, seed, reference in (("reference", ring(2, 0), 52, None),
                                             ("case", ring(2, 103, 30), 51, paths["reference"])):
        config = overlay(RigConfig().replace("selfsense", fit_amplitudes_v=CLOSED_LOOP_FIT_AMPLITUDES_V)
                         .replace("sim", stack_force="charge"), pace="fast", steps_rpm=(8000.0, 10000.0), dwell_s=6.0,
                         controller="fxlms", unbalances=(unbalance,), seed=seed)
        runs[name] = run(config, record=paths[name], reference=reference)
        assert runs[name].exit_status == 0
    capsys.readouterr()
    results = {}
    for flag in ([], ["--stack-force", "voltage"]):
        assert diag_main([str(paths["case"]), "--reference", str(paths["reference"]), "--method", "ls", "--json",
                          "--closed-loop"] + flag) == 0
        results["voltage" if flag else "recorded"] = json.loads(capsys.readouterr().out)
    assert diag_main([str(paths["case"]), "--reference", str(paths["reference"]), "--method", "ls",
                      "--closed-loop"]) == 0
    assert "eq. 5.36 with the measured voltages through the charge-driven stroke\n" in capsys.readouterr().out
    for result in (results["recorded"], runs["case"].summary["diagnosis"]):
        assert result["location"] == "ring2" and result["located"] and result["stack_force"] == "charge"
        assert result["magnitude_gmm"] == pytest.approx(103.0, rel=0.02) and abs(result["phase_deg"] - 30.0) <= 1.5
    linear, through = results["voltage"], results["recorded"]
    assert linear["stack_force"] == "voltage" and abs(linear["magnitude_gmm"] / 103.0 - 1.0) > 0.015
    assert abs(linear["magnitude_gmm"] / 103.0 - 1.0) > 3 * abs(through["magnitude_gmm"] / 103.0 - 1.0)
    # the stroke lags its voltage (the describing function's imaginary part): its phase is the closer one too
    assert abs(linear["phase_deg"] - 30.0) > abs(through["phase_deg"] - 30.0) + 0.2


@pytest.mark.parametrize("plot,message", [
    ("{tmp}/missing/r.png", "rt-diag: --plot {tmp}/missing/r.png: the folder {tmp}/missing does not exist"),
    ("{tmp}", "rt-diag: --plot {tmp}: is a folder, not a file name"),
])
def test_a_plot_that_cannot_be_written_is_refused_before_the_diagnosis(tmp_path, capsys, plot, message):
    absent = tmp_path / "absent.h5"  # would fail later, in the work: the plot's check comes first
    assert diag_main([str(absent), "--reference", str(absent), "--plot", plot.format(tmp=tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == message.format(tmp=tmp_path)


def test_a_plot_without_matplotlib_names_the_extra_to_install(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    absent = tmp_path / "absent.h5"
    assert diag_main([str(absent), "--reference", str(absent), "--plot", str(tmp_path / "r.png")]) == 2
    assert "drawing needs matplotlib, which is not installed: pip install 'rotorsense[plot]'" in capsys.readouterr().err
