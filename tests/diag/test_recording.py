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
    response = compensation(config, sensors, rotor, voltages="command")
    n = len(rotor.actuator_names)
    for freq_hz in (33.3, 133.33, 150.0, 200.0):  # 2000 to 12000 rpm
        got = response(freq_hz)
        # the chain's band-pass through scipy's freqz (hil.rig.chain_response), one value per displacement
        displacement = chain_response(config, [freq_hz])[0] if sensors == "virtual" else 1.0
        np.testing.assert_allclose(got[:n], displacement, rtol=1e-12, atol=0)
        # the commands' half: the inverse of the held, delayed, amplified path (the stack got P c: the command is
        # that voltage seen through 1 / P), so it leads and is at least 1; the chain's filter is not in it
        assert np.all(np.abs(got[n:]) >= 1.0) and np.all(np.angle(got[n:]) > 0) and not np.allclose(got[n:], got[:n])


def test_a_recording_keeps_its_specs_by_value_and_reads_them_whatever_the_file_says_now(tmp_path, capsys):
    import shutil

    from hil.config import RigConfig, overlay
    from hil.presets import preset_path
    from hil.recording_file import open_recording
    from hil.spec import read_spec
    from rt.session import run

    spec = tmp_path / "rig.toml"
    shutil.copy(preset_path(), spec)
    config = overlay(RigConfig(), pace="fast", duration_s=0.2).replace("model", spec=str(spec))
    assert run(config, record=tmp_path / "r.h5").exit_status == 0
    kept = open_recording(tmp_path / "r.h5").rig_description
    assert kept["model_spec"] == kept["plant_spec"] == preset_path().read_text()
    assert kept["specs"]["model"]["name"] == str(spec)
    recorded = model_rotor(load_recording(tmp_path / "r.h5")[2]).spec
    assert recorded == read_spec(spec)
    spec.write_text(spec.read_text().replace("kyy = 3.733e7", "kyy = 4.5e7"))  # the bearing retuned afterwards
    assert read_spec(spec) != recorded
    assert model_rotor(load_recording(tmp_path / "r.h5")[2]).spec == recorded
    spec.unlink()
    assert model_rotor(load_recording(tmp_path / "r.h5")[2]).spec == recorded
    assert "note:" not in capsys.readouterr().err


def _without_kept_specs(path):
    """Rewrite a recording's rig_description as recordings made before specs were kept by value hold it (each
    file's text only), its index checksum recomputed."""
    import json

    import h5py

    from hil.recording_file import DIGEST_ATTR, index_digest

    with h5py.File(path, "r+") as handle:
        described = json.loads(handle.attrs["rig_description"])
        del described["specs"]
        handle.attrs["rig_description"] = json.dumps(described)
        handle.attrs[DIGEST_ATTR] = index_digest(handle)


def test_an_older_recording_reads_its_kept_text_or_notes_that_the_file_is_read(tmp_path, capsys):
    import dataclasses
    import shutil

    from hil.config import RigConfig, overlay
    from hil.presets import preset_path
    from hil.spec import read_spec
    from rt.session import run

    spec = tmp_path / "rig.toml"
    shutil.copy(preset_path(), spec)
    config = overlay(RigConfig(), pace="fast", duration_s=0.2).replace("model", spec=str(spec))
    assert run(config, record=tmp_path / "r.h5").exit_status == 0
    _without_kept_specs(tmp_path / "r.h5")
    recorded = read_spec(spec)
    spec.write_text(spec.read_text().replace("kyy = 3.733e7", "kyy = 4.5e7"))
    # a text that includes nothing is the whole spec: read from the recording, no note
    read_back = model_rotor(load_recording(tmp_path / "r.h5")[2]).spec
    assert dataclasses.replace(read_back, source="") == dataclasses.replace(recorded, source="")
    assert "note:" not in capsys.readouterr().err
    # one that includes another file was kept incomplete: the file is read as it is now, and a note says so
    (tmp_path / "base.toml").write_text(spec.read_text())
    top = tmp_path / "top.toml"
    top.write_text('include = ["base.toml"]\n')
    config = overlay(RigConfig(), pace="fast", duration_s=0.2).replace("model", spec=str(top))
    assert run(config, record=tmp_path / "i.h5", overwrite=True).exit_status == 0
    _without_kept_specs(tmp_path / "i.h5")
    load_recording(tmp_path / "i.h5")  # the included file may have changed: said even where the top one did not
    assert (f"the model spec {str(top)!r}: this recording, made before specs were kept by value, kept its text "
            "only, not the files it includes" in capsys.readouterr().err)
    top.write_text('include = ["base.toml"]\n# retuned\n')
    load_recording(tmp_path / "i.h5")
    assert "kept its text only, and the file has changed since" in capsys.readouterr().err


@pytest.mark.parametrize("delay_ticks", [0, 1, 5])
def test_the_voltage_phasors_are_compensated_for_the_command_delay_the_run_stated(delay_ticks):
    # closed form: a command answering sample k acts d samples later, held one sample: it lags (d - 0.5)
    # samples, then the amplifier's first-order lag; d = 0 (a recording from before runs stated it) reads as
    # the sim's 1
    config = RigConfig().replace("driver", command_delay_ticks=delay_ticks)
    rotor = model_rotor(config)
    response = compensation(config, "true", rotor, voltages="command")
    n = len(rotor.actuator_names)
    d = delay_ticks or 1
    for freq_hz in (33.3, 150.0):
        expected = np.array([np.exp(-2j * np.pi * freq_hz * (d - 0.5) / 1e4)
                             / (1 + 1j * freq_hz / a.electrics.amplifier_bandwidth_hz) for a in rotor.spec.actuators])
        np.testing.assert_allclose(1.0 / response(freq_hz)[n:], expected, rtol=1e-12, atol=0)
    # the measured stack voltages taken as the voltage that drove the stacks ("ideal"): nothing to divide out
    measured = compensation(config.replace("driver", sampling="ideal"), "true,strain", rotor,
                            voltages="measured")
    np.testing.assert_array_equal(measured(150.0), np.ones(2 * n + len([s for s in rotor.spec.sensors
                                                                         if s.kind == "strain"])))


def held_amplified_sine(rate_hz, freq_hz, amplifier_hz, periods=60, substeps=400):
    """(driving voltage's 1X phasor, end-of-hold samples' 1X phasor), both per unit command phasor, by brute force:
    a sampled cosine command held over each sample through a first-order amplifier integrated exactly on a fine
    grid (``substeps`` per sample), the continuous voltage's 1X taken over the fine grid, the samples' at the end
    of each hold; after 0.1 s of settling."""
    period_s, tau = 1.0 / rate_hz, 1.0 / (2 * np.pi * amplifier_hz)
    settle = int(0.1 * rate_hz)
    n = settle + int(round(periods * rate_hz / freq_hz))
    command = np.cos(2 * np.pi * freq_hz * np.arange(n) * period_s)
    step = 1.0 - np.exp(-period_s / substeps / tau)
    voltage, fine, ends = 0.0, np.empty((n, substeps)), np.empty(n)
    for k in range(n):
        for m in range(substeps):
            voltage += (command[k] - voltage) * step
            fine[k, m] = voltage
        ends[k] = voltage
    keep = slice(settle, n)
    fine_t = (np.arange(n)[:, None] + (np.arange(substeps)[None, :] + 0.5) / substeps) * period_s
    turn = np.exp(-2j * np.pi * freq_hz * fine_t[keep])
    # the fine samples' midpoint rule: voltage at the end of each substep, the substep's middle within 1/substeps
    driving = 2 * np.mean(fine[keep] * turn)
    ends_t = (np.arange(n) + 1) * period_s
    sampled = 2 * np.mean(ends[keep] * np.exp(-2j * np.pi * freq_hz * ends_t[keep]))
    return driving, sampled


@pytest.mark.parametrize("rate_hz", [10_000.0, 5_000.0])
def test_a_voltage_sampled_at_the_end_of_each_hold_is_compensated_to_the_voltage_that_drove_the_stack(rate_hz):
    """The default [driver] sampling: the measured phasor divided by hil.rig.measured_voltage_path is the
    driving voltage's, against a brute-force hold and amplifier (1.36 deg of lag at 10000 rpm, 10 kHz)."""
    config = RigConfig().replace("loop", rate_hz=rate_hz)
    rotor = model_rotor(config)
    n = len(rotor.actuator_names)
    measured = compensation(config, "true", rotor, voltages="measured")
    amplifier_hz = rotor.spec.actuators[0].electrics.amplifier_bandwidth_hz
    for freq_hz in (133.33, 166.67):
        driving, sampled = held_amplified_sine(rate_hz, freq_hz, amplifier_hz)
        corrected = sampled / measured(freq_hz)[n]
        assert abs(np.angle(corrected / driving, deg=True)) < 0.02
        # the command path drops the hold's amplitude, sinc(pi f T) = 1 - (pi f T)^2 / 6 (1.8e-3 at 5 kHz)
        assert abs(abs(corrected / driving) - 1.0) < (np.pi * freq_hz / rate_hz) ** 2 / 6 + 2e-4
        assert abs(np.angle(sampled / driving, deg=True)) > 0.8  # what the compensation takes out


def test_the_secondary_path_and_the_diagnosis_share_one_command_path():
    from diag.ident.secondary_path import model_secondary_path
    from dsp import selfsense
    from rt.build import build

    setup = build(RigConfig())
    assert setup.config.driver.command_delay_ticks == 1  # the sim's, stated in the run's config
    rotor, chain = setup.rotor, setup.chain
    first = rotor.actuator_names[0]
    grid = np.array([40.0, 133.3])
    for delay_ticks in (1, 5):
        voltages = compensation(setup.config.replace("driver", command_delay_ticks=delay_ticks), "true", rotor,
                                voltages="command")
        table = model_secondary_path(rotor, chain, (first,), (first,), grid, 8000.0, 1e4, delay_ticks)
        plain = rotor.frf(f"voltage:{first}", f"stack:{first}", grid, 8000.0) * selfsense.chain_response(chain, grid)
        np.testing.assert_allclose(table.response[:, 0, 0] / plain, [1.0 / voltages(f)[len(rotor.actuator_names)]
                                                                     for f in grid], rtol=1e-9)
