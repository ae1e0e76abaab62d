"""rt-model, called as users call it."""

import json
import subprocess
import sys

import pytest

from hil.cli import main


def test_json_gives_frequencies_per_speed(capsys):
    assert main(["ims_testbench", "--speeds-rpm", "0,10000", "--json", "--modes", "4"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["speeds_rpm"] == [0.0, 10000.0]
    assert len(result["natural_frequencies_hz"]) == 2 and len(result["natural_frequencies_hz"][0]) == 4
    assert result["natural_frequencies_hz"][0][0] == pytest.approx(109.0, rel=0.01)


def test_a_large_model_s_lowest_modes_sparse_with_progress(capsys):
    """The 5000-element long_shaft preset (20 004 DOF) as printed in docs/rotor-model.md: each speed said on
    stderr as it is solved; the first bending pair near the pinned beam's 25.39 Hz (its bearings' 1e8 N/m
    and the Timoshenko terms lower it 0.2 %: within 0.5 %), split by the gyroscopics at 10000 rpm."""
    assert main(["long_shaft", "--modes", "4", "--speeds-rpm", "0,10000", "--json"]) == 0
    captured = capsys.readouterr()
    assert ("solving the lowest 4 modes of 20004 DOF at 0 rpm (sparse, 1/2) ...\n"
            "solving the lowest 4 modes of 20004 DOF at 10000 rpm (sparse, 2/2) ...\n") == captured.err
    rest, spinning = json.loads(captured.out)["natural_frequencies_hz"]
    assert rest[:2] == pytest.approx([25.39, 25.39], rel=5e-3) and rest[0] == pytest.approx(rest[1], rel=1e-6)
    assert spinning[0] < rest[0] < spinning[1]  # backward and forward whirl


def test_campbell_and_frf_pngs_are_written(tmp_path, capsys):
    campbell, frf = tmp_path / "campbell.png", tmp_path / "frf.png"
    code = main(["ims_testbench", "--campbell", str(campbell), "--max-rpm", "12000",
                 "--frf", "voltage:2H", "strain_2H", "--freq-hz", "50:200:1", "--png", str(frf)])
    assert code == 0
    for path in (campbell, frf):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "FRF voltage:2H -> strain_2H" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["nope"], "no preset 'nope'"),
        (["ims_testbench", "--frf", "voltage:9X", "strain_2H"], "actuator must be one of"),
        (["ims_testbench", "--frf", "voltage:2H", "nothing"], "unknown output 'nothing'"),
        (["ims_testbench", "--png", "x.png"], "--png needs --frf"),
        (["ims_testbench", "--frf", "voltage:2H", "strain_2H", "--freq-hz", "9:1:1"], "--freq-hz"),
        (["ims_testbench", "--campbell", "/nonexistent/c.png"],
         "--campbell /nonexistent/c.png: the folder /nonexistent does not exist"),
        (["ims_testbench", "--frf", "voltage:2H", "strain_2H", "--png", "/nonexistent/f.png"],
         "--png /nonexistent/f.png: the folder /nonexistent does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1  # one line: refused before "drawing ..." or any output


def test_bad_spec_file_names_field(tmp_path, capsys):
    spec = tmp_path / "r.toml"
    spec.write_text("[materials.s]\nyoungs_modulus_pa = 2e11\ndensity_kg_m3 = 7850\n"
                    "[[shaft]]\nlength_m = 1\nouter_diameter_m = 0.03\n[[disks]]\nnode = 4\nmass_kg = 1\n"
                    "polar_inertia_kgm2 = 0\ntransverse_inertia_kgm2 = 0\n")
    assert main([str(spec)]) == 2
    assert "disks[0].node 4 is out of range 0..1" in capsys.readouterr().err


def test_module_runs_as_a_program_with_help():
    done = subprocess.run([sys.executable, "-m", "hil.cli", "--help"], capture_output=True, text=True, check=True)
    assert "--campbell" in done.stdout and "voltage:ACTUATOR" in done.stdout


def test_write_spec_copies_the_preset_and_scale_changes_what_it_describes(tmp_path, capsys):
    """--write-spec gives a file with the preset's frequencies; --scale stack_stiffness=1.15 gives those of the
    preset's TOML text with its stack stiffness edited by hand (the independent route)."""
    from hil.presets import preset_path

    copied, scaled = tmp_path / "my_rig.toml", tmp_path / "stiffer.toml"
    assert main(["ims_testbench", "--write-spec", str(copied), "--json"]) == 0
    preset = json.loads(capsys.readouterr().out.splitlines()[-1])["natural_frequencies_hz"]
    assert main([str(copied), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["natural_frequencies_hz"] == preset

    assert main(["ims_testbench", "--scale", "stack_stiffness=1.15", "--write-spec", str(scaled), "--json"]) == 0
    from_flag = json.loads(capsys.readouterr().out.splitlines()[-1])["natural_frequencies_hz"]
    text = preset_path().read_text()
    assert text.count("stack_stiffness_n_per_m = 1.17e8") == 1
    (tmp_path / "by_hand.toml").write_text(text.replace("stack_stiffness_n_per_m = 1.17e8",
                                                        f"stack_stiffness_n_per_m = {1.17e8 * 1.15!r}"))
    assert main([str(tmp_path / "by_hand.toml"), "--json"]) == 0
    by_hand = json.loads(capsys.readouterr().out)["natural_frequencies_hz"]
    assert from_flag == by_hand and from_flag != preset
    assert main([str(scaled), "--json"]) == 0 and json.loads(capsys.readouterr().out)["natural_frequencies_hz"] == by_hand


@pytest.mark.parametrize("argv,message", [
    (["--scale", "colour=2"], "--scale unknown parameter 'colour' (parameters: disk_mass"),
    (["--scale", "disk_mass"], "--scale must be PARAM=FACTOR, got 'disk_mass'"),
    (["--scale", "disk_mass=0"], "--scale disk_mass: the factor must be a finite number > 0, got 0"),
    (["--scale", "disk_mass=nan"], "--scale disk_mass: the factor must be a finite number > 0, got nan"),
    (["--scale", "disk_mass=2", "--scale", "disk_mass=3"], "--scale disk_mass given twice"),
])
def test_bad_scales_exit_2_with_one_line(argv, message, capsys):
    assert main(["ims_testbench", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rt-model: {message}"), err


def test_write_spec_never_replaces_a_file(tmp_path, capsys):
    target = tmp_path / "mine.toml"
    target.write_text("# my own rig\n")
    assert main(["ims_testbench", "--write-spec", str(target)]) == 2
    assert f"--write-spec {target} exists" in capsys.readouterr().err
    assert target.read_text() == "# my own rig\n"


def test_scaling_a_parameter_the_spec_has_no_field_for_is_an_error_and_writes_nothing(tmp_path, capsys):
    from hil.presets import preset_path

    text = preset_path().read_text()
    start = text.index("[damping]")
    end = text.index("\n[", start + 1)
    (tmp_path / "undamped.toml").write_text(text[:start] + text[end + 1:])
    target = tmp_path / "scaled.toml"
    assert main([str(tmp_path / "undamped.toml"), "--scale", "damping_alpha=3", "--write-spec", str(target)]) == 2
    assert "damping_alpha: the spec has no such field (damping.alpha_per_s): nothing to scale" in capsys.readouterr().err
    assert not target.exists()
    assert main(["ims_testbench", "--modes", "0", "--write-spec", str(target)]) == 2 and not target.exists()
