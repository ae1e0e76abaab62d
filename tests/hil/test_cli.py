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
