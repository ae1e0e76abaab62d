"""diag.recording's compensation: the chain filter's response, evaluated per window as the taps' DTFT, against
scipy's freqz (hil.rig.chain_response)."""

import numpy as np
import pytest

from diag.recording import compensation, load_recording
from hil.config import RigConfig
from hil.rig import chain_response, model_rotor


@pytest.mark.parametrize("sensors", ["virtual", "true"])
def test_compensation_is_the_chain_filter_and_the_held_amplified_command(sensors):
    config = RigConfig()
    rotor = model_rotor(config)
    response = compensation(config, sensors, rotor)
    n = len(rotor.actuator_names)
    for freq_hz in (33.3, 133.33, 150.0, 200.0):  # 2000 to 12000 rpm
        got = response(freq_hz)
        # the chain's band-pass through scipy's freqz (hil.rig.chain_response), one value per displacement
        displacement = chain_response(config, [freq_hz])[0] if sensors == "virtual" else 1.0
        np.testing.assert_allclose(got[:n], displacement, rtol=1e-12, atol=0)
        # the commands' half: unchanged by the speed-up, and the chain's filter is not in it
        assert np.all(np.abs(got[n:]) <= 1.0) and not np.allclose(got[n:], got[:n])


def test_a_recording_keeps_its_rig_description_and_a_changed_spec_file_is_noted(tmp_path, capsys):
    import shutil

    from hil.config import RigConfig, overlay
    from hil.presets import preset_path
    from hil.recording_file import open_recording
    from rt.session import run

    spec = tmp_path / "rig.toml"
    shutil.copy(preset_path(), spec)
    config = overlay(RigConfig(), pace="fast", duration_s=0.2).replace("model", spec=str(spec))
    assert run(config, record=tmp_path / "r.h5").exit_status == 0
    kept = open_recording(tmp_path / "r.h5").rig_description
    assert kept["model_spec"] == kept["plant_spec"] == preset_path().read_text()
    load_recording(tmp_path / "r.h5")
    assert "note:" not in capsys.readouterr().err  # the file as recorded
    spec.write_text(spec.read_text() + "\n# retuned\n")
    load_recording(tmp_path / "r.h5")
    assert f"the model spec {str(spec)!r} has changed since this recording was made" in capsys.readouterr().err
