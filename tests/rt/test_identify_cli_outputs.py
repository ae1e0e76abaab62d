"""rt-identify checks where it will write before it works: a result is never computed and then lost."""

import pytest

from rt.identify_cli import main as identify


@pytest.mark.parametrize("argv,message", [
    (["gain", "{tmp}/absent.h5", "--actuator", "2H", "--permittivity", "{tmp}/p.json", "--out",
      "{tmp}/missing/gain.json"], "rt-identify: --out {tmp}/missing/gain.json: the folder {tmp}/missing does not "
                                  "exist"),
    (["chirp", "{tmp}/absent.h5", "--input", "voltage_2H_v", "--output", "true_2H_m", "--plot",
      "{tmp}/missing/frf.png"], "rt-identify: --plot {tmp}/missing/frf.png: the folder {tmp}/missing does not "
                                "exist"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_step(tmp_path, capsys, argv, message):
    # the recording does not exist either: the output's check comes first, so no work is started at all
    assert identify([a.format(tmp=tmp_path) for a in argv]) == 2
    assert capsys.readouterr().err.strip() == message.format(tmp=tmp_path)
    assert list(tmp_path.iterdir()) == []
