"""Identification in the HIL: chirp runs through rt-loop, FRFs and anti-resonances against the plant's truth."""

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from rt.identify_cli import main as identify
from hil.rig import load_rotor, model_rotor
from hil.config import RigConfig, load_config, overlay
from rt.session import run


def loop_run(config_path=None, record=None, **options):
    """A run through the session API: the config file (if any) with run options on it, fast; a clean end."""
    base = load_config(config_path) if config_path else RigConfig()
    result = run(overlay(base, pace="fast", **options), record=record)
    assert result.exit_status == 0, result.faults
    return result

CHIRP = "[excitation]\nf0_hz = 20.0\nf1_hz = 300.0\nduration_s = 12.0\namplitude_v = 50.0\n"


@pytest.fixture(scope="module")
def chirps(tmp_path_factory):
    folder = tmp_path_factory.mktemp("chirps")
    (folder / "chirp.toml").write_text(CHIRP)
    paths = {}
    for actuator in ("2H", "3H"):
        paths[actuator] = folder / f"chirp_{actuator}.h5"
        loop_run(folder / "chirp.toml", paths[actuator], speed_rpm=0.0, excite="chirp", excite_actuators=(actuator,))
    return paths


def true_antiresonance(actuator):
    """The plant's own notch: the minimum of its model's voltage -> stack FRF near 110 Hz (only the test knows)."""
    rotor = load_rotor("ims_testbench")
    magnitude = lambda f: abs(rotor.frf(f"voltage:{actuator}", f"stack:{actuator}", np.array([f]), 0.0)[0])  # noqa: E731
    return minimize_scalar(magnitude, bounds=(108.5, 115.0), method="bounded", options={"xatol": 1e-3}).x


@pytest.mark.parametrize("actuator,pronounced", [("2H", True), ("3H", False)])
def test_the_anti_resonance_is_found_within_2_percent_and_judged_as_the_thesis_did(chirps, actuator, pronounced,
                                                                                  tmp_path, capsys):
    status = identify(["antiresonance", str(chirps[actuator]), "--actuator", actuator, "--out",
                       str(tmp_path / "anti.json"), "--plot", str(tmp_path / "anti.png")])
    found = json.loads((tmp_path / "anti.json").read_text())
    truth = true_antiresonance(actuator)
    assert found["freq_hz"] == pytest.approx(truth, rel=0.02)
    assert found["pronounced"] is pronounced and status == (0 if pronounced else 1)
    assert ("NOT pronounced" in capsys.readouterr().out) is not pronounced


def test_the_chirp_frf_matches_the_plants_model_where_it_is_coherent(chirps, tmp_path):
    assert identify(["chirp", str(chirps["2H"]), "--input", "voltage_2H_v", "--output", "true_2H_m",
                     "--out", str(tmp_path / "frf.npz"), "--plot", str(tmp_path / "frf.png")]) == 0
    saved = np.load(tmp_path / "frf.npz")
    freq, h1, coherence = saved["freq_hz"], saved["h1"], saved["coherence"]
    band = (freq >= 30) & (freq <= 280) & (coherence >= 0.9) & ((freq < 100) | (freq > 120))
    model = load_rotor("ims_testbench").frf("voltage:2H", "stack:2H", freq[band], 0.0)
    assert band.sum() > 200
    assert np.median(np.abs(h1[band] / model - 1)) < 0.05
    assert np.median(np.abs(np.angle(h1[band] / model, deg=True))) < 5.0


def test_an_frf_from_an_actuator_nobody_excited_is_flagged(chirps, capsys):
    status = identify(["chirp", str(chirps["2H"]), "--input", "voltage_3V_v", "--output", "true_2H_m"])
    assert status == 1 and "FLAGGED" in capsys.readouterr().out


def test_the_anti_resonance_of_an_actuator_the_run_did_not_excite_alone_is_refused(chirps, capsys):
    assert identify(["antiresonance", str(chirps["2H"]), "--actuator", "3H"]) == 2
    assert "needs a run exciting it alone (--excite-actuators 3H)" in capsys.readouterr().err


def test_a_run_without_excitation_is_refused_with_what_to_do(tmp_path, capsys):
    loop_run(record=tmp_path / "plain.h5", duration_s=0.1)
    assert identify(["chirp", str(tmp_path / "plain.h5"), "--input", "voltage_2H_v", "--output", "true_2H_m"]) == 2
    assert "recorded without an excitation" in capsys.readouterr().err


def test_an_unknown_column_is_refused_with_the_columns(chirps, capsys):
    assert identify(["chirp", str(chirps["2H"]), "--input", "volts", "--output", "true_2H_m"]) == 2
    assert "no column 'volts' (columns: time_s" in capsys.readouterr().err


SINE = "[excitation]\nfreqs_hz = [{freq}]\namplitudes_v = [{amplitudes}]\ndwell_s = 0.6\n"


def sine_run(folder, name, freq, amplitudes):
    (folder / f"{name}.toml").write_text(SINE.format(freq=freq, amplitudes=", ".join(str(a) for a in amplitudes)))
    path = folder / f"{name}.h5"
    loop_run(folder / f"{name}.toml", path, speed_rpm=0.0, excite="sine", excite_actuators=("2H",))
    return path


@pytest.fixture(scope="module")
def sine_2h(tmp_path_factory, chirps):
    folder = tmp_path_factory.mktemp("sine")
    assert identify(["antiresonance", str(chirps["2H"]), "--actuator", "2H", "--out", str(folder / "anti.json")]) == 0
    freq = json.loads((folder / "anti.json").read_text())["freq_hz"]
    return sine_run(folder, "sine", round(freq, 2), (10.0, 30.0, 60.0, 120.0, 200.0)), folder / "anti.json"


def true_table(freq, amplitudes, rate=10_000.0):
    """The plant's own electrical charge (no mechanics) fitted the same way: what only the test knows."""
    from dsp.hysteresis import fit_table
    from hil.plant import stack_charge_c

    electrics = load_rotor("ims_testbench").spec.actuator("2H").electrics  # the sim's plant is the preset itself
    t = np.arange(int(rate * 0.6)) / rate
    runs = []
    for amplitude in amplitudes:
        u = amplitude * np.sin(2 * np.pi * freq * t)
        runs.append((u[t.size // 2:], stack_charge_c(electrics, u, rate)[t.size // 2:]))
    return fit_table(runs)[0]


def test_the_permittivity_table_is_within_2_percent_of_the_plants(sine_2h, tmp_path, capsys):
    run, anti = sine_2h
    assert identify(["permittivity", str(run), "--actuator", "2H", "--antiresonance", str(anti),
                     "--out", str(tmp_path / "perm.json"), "--plot", str(tmp_path / "loops.png")]) == 0
    found = json.loads((tmp_path / "perm.json").read_text())
    truth = true_table(found["freq_hz"], found["amplitude_v"])
    assert np.allclose(found["capacitance_f"], truth.capacitance_f, rtol=0.02)
    assert np.allclose(found["loss_angle_rad"], truth.loss_angle_rad, atol=np.radians(0.5))
    assert "residual" in capsys.readouterr().out  # the plant's loops are richer than ellipses: stated per amplitude


def test_without_the_reference_the_anti_resonance_alone_leaves_mechanical_charge_in(sine_2h, tmp_path):
    run, _ = sine_2h
    assert identify(["permittivity", str(run), "--actuator", "2H", "--no-reference", "--out",
                     str(tmp_path / "perm.json")]) == 0
    found = json.loads((tmp_path / "perm.json").read_text())
    truth = true_table(found["freq_hz"], found["amplitude_v"])
    assert np.all(np.asarray(found["capacitance_f"]) / truth.capacitance_f > 1.15)  # the 6 dB notch decouples little


def test_a_permittivity_run_off_the_anti_resonance_warns_with_both_frequencies(sine_2h, tmp_path, capsys):
    _, anti = sine_2h
    run = sine_run(tmp_path, "off", 150.0, (30.0,))
    assert identify(["permittivity", str(run), "--actuator", "2H", "--antiresonance", str(anti)]) == 1
    assert "the run's 150.00 Hz is 35." in capsys.readouterr().out


def test_permittivity_from_a_chirp_run_is_refused(chirps, capsys):
    assert identify(["permittivity", str(chirps["2H"]), "--actuator", "2H"]) == 2
    assert "needs a sine run at several amplitudes" in capsys.readouterr().err


@pytest.fixture(scope="module")
def run_up(tmp_path_factory):
    path = tmp_path_factory.mktemp("runup") / "runup.h5"
    loop_run(record=path, ramp_rpm=(4000.0, 8000.0, 8.0), duration_s=8.0)
    return path


GRID_HZ = (40.0, 60.0, 80.0, 100.0, 120.0, 130.0, 136.0, 160.0, 200.0, 260.0, 320.0)
STEPPED = "[excitation]\nfreqs_hz = [{grid}]\namplitude_v = 20.0\ndwell_s = 0.5\nstart_s = 1.0\n"


@pytest.fixture(scope="module")
def stepped(tmp_path_factory):
    """Stepped sines at 8000 rpm (the FxLMS demo's speed), one run per FxLMS actuator."""
    folder = tmp_path_factory.mktemp("stepped")
    (folder / "stepped.toml").write_text(STEPPED.format(grid=", ".join(str(f) for f in GRID_HZ)))
    paths = []
    for actuator in ("2H", "2V"):
        paths.append(folder / f"stepped_{actuator}.h5")
        loop_run(folder / "stepped.toml", paths[-1], speed_rpm=8000.0, excite="stepped_sine",
                 excite_actuators=(actuator,))
    return paths


@pytest.fixture(scope="module")
def identified(sine_2h, run_up, stepped, tmp_path_factory):
    folder = tmp_path_factory.mktemp("identified")
    run, anti = sine_2h
    assert identify(["permittivity", str(run), "--actuator", "2H", "--out", str(folder / "perm.json")]) == 0
    assert identify(["gain", str(run_up), "--actuator", "2H", "--permittivity", str(folder / "perm.json"),
                     "--out", str(folder / "gain.json")]) == 0
    assert identify(["secondary-path", *map(str, stepped), "--out", str(folder / "path.npz")]) == 0
    return folder


def test_the_secondary_path_is_within_5_percent_and_5_deg_of_the_plants_over_the_grid(identified):
    """Truth: the FE model's path through the chain, transport, hold and amplifier (the plant is unperturbed)."""
    from diag.ident.secondary_path import load_secondary_path
    from diag.ident.secondary_path import model_secondary_path
    from rt.build import build

    found = load_secondary_path(identified / "path.npz")
    assert np.allclose(found.table.freq_hz, GRID_HZ) and found.speed_rpm == pytest.approx(8000.0, abs=1)
    config = RigConfig()
    truth = model_secondary_path(model_rotor(config), build(config).chain, ("2H", "2V"), ("2H", "2V"),
                           np.asarray(GRID_HZ), 8000.0, config.loop.rate_hz)
    for m in range(2):
        direct = truth.response[:, m, m]
        ratio = found.table.response[:, m, m] / direct
        assert np.max(np.abs(np.abs(ratio) - 1)) < 0.05 and np.max(np.abs(np.angle(ratio, deg=True))) < 5.0
        assert np.all(found.coherence[:, m, m] > 0.99)  # the 130 and 136 Hz steps too, beside the 1X at 133 Hz
        cross = found.table.response[:, m, 1 - m] - truth.response[:, m, 1 - m]
        assert np.max(np.abs(cross) / np.abs(direct)) < 0.05  # the cross paths, 25x smaller, to 5 % of the direct


def test_the_f1_gain_from_a_run_up_is_within_2_percent_and_linear(identified):
    found = json.loads((identified / "gain.json").read_text())
    bearing = load_rotor("ims_testbench").spec.bearing_of("2H")
    truth = 1.0 / (bearing.n_d33_m_per_v * bearing.stack_stiffness_n_per_m)
    assert found["gain_m_per_c"] == pytest.approx(truth, rel=0.02)
    assert found["linear"] and found["spread"] < 0.05 and found["residual"] < 0.05


def test_rt_loop_with_the_identified_config_attenuates_as_with_the_model_derived_one(identified, tmp_path, capsys):
    from rt.links import one_x_amplitude as one_x

    assert identify(["config", "--permittivity", str(identified / "perm.json"), "--gain",
                     str(identified / "gain.json"), "--secondary-path", str(identified / "path.npz"),
                     "--out", str(tmp_path / "identified.toml")]) == 0
    capsys.readouterr()

    def attenuation(name):
        path = tmp_path / f"{name}.h5"
        loop_run(tmp_path / "mu.toml", path, controller="fxlms", fxlms_on_s=0.5, duration_s=3.0)
        from hil.recording_file import open_recording

        rows = open_recording(path).ticks()
        return 1 - one_x(rows[22500:27500], 8, 8000.0) / one_x(rows[1000:5000], 8, 8000.0)

    (tmp_path / "mu.toml").write_text("[controller]\nfxlms_mu = 0.2\n")
    model = attenuation("model")
    text = (tmp_path / "identified.toml").read_text()
    assert "secondary_path" in text
    (tmp_path / "mu.toml").write_text(text.replace("[controller]", "[controller]\nfxlms_mu = 0.2"))
    with_identified = attenuation("identified")
    print(f"1X true 2H attenuation: model-derived {model:.4f}, identified {with_identified:.4f}")
    assert model > 0.9 and abs(with_identified - model) <= 0.05, (model, with_identified)


def test_gain_refuses_a_file_that_is_not_a_permittivity_table(run_up, sine_2h, capsys):
    _, anti = sine_2h
    assert identify(["gain", str(run_up), "--actuator", "2H", "--permittivity", str(anti)]) == 2
    assert "not a rotorsense-permittivity-1 file" in capsys.readouterr().err


def test_rt_identify_all_runs_every_step_and_writes_a_config_rt_loop_reads(tmp_path, capsys):

    assert identify(["all", "--out-dir", str(tmp_path / "all"), "--path-step-hz", "20"]) == 0
    out = capsys.readouterr().out
    assert "[7/7] secondary path and the config" in out and "identified in" in out
    config = load_config(tmp_path / "all" / "identified.toml")
    bearing = load_rotor("ims_testbench").spec.bearing_of("2H")
    assert config.selfsense.gain_m_per_c == pytest.approx(1 / (bearing.n_d33_m_per_v * bearing.stack_stiffness_n_per_m),
                                                          rel=0.02)
    truth = true_table(json.loads((tmp_path / "all" / "permittivity.json").read_text())["freq_hz"],
                       config.selfsense.amplitude_v)
    assert np.allclose(config.selfsense.capacitance_f, truth.capacitance_f, rtol=0.02)
    assert config.controller.secondary_path.endswith("secondary_path.npz")
    for name in ("chirp.h5", "frf.png", "antiresonance.json", "permittivity.png", "gain.json", "secondary_path.npz"):
        assert (tmp_path / "all" / name).exists(), name
    loop_run(tmp_path / "all" / "identified.toml", duration_s=0.3, controller="fxlms")


def test_rt_identify_all_stops_at_the_step_that_fails_with_its_reason(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("[safety]\nslew_v_per_s = 1000.0\n")
    assert identify(["all", "--out-dir", str(tmp_path / "all"), "--config", str(tmp_path / "bad.toml")]) == 2
    assert "[excitation]: the excitation needs" in capsys.readouterr().err


PERTURBED = {"stack_stiffness": 1.15, "disc_spring_stiffness": 0.85, "bearing_stiffness": 1.15, "disk_mass": 0.85,
             "youngs_modulus": 1.15}
BOUNDS = ["stack_stiffness=0.9e8:1.8e8", "disc_spring_stiffness=2.5e7:5.5e7", "bearing_stiffness=2.5e7:5.5e7",
          "disk_mass=8:16", "youngs_modulus=1.6e11:3.0e11"]


@pytest.fixture(scope="module")
def perturbed_spec(tmp_path_factory, chirps):
    """The IMS spec with five parameters 15 % off, and the three FRFs of the chirp runs (the plant's truth)."""
    import tomllib

    from diag.ident.updating import scale_spec_document
    from hil.presets import resolve_spec
    from hil.config import dump_toml

    folder = tmp_path_factory.mktemp("update")
    with open(resolve_spec("ims_testbench"), "rb") as handle:
        document = tomllib.load(handle)
    (folder / "perturbed.toml").write_text(dump_toml(scale_spec_document(document, PERTURBED), "perturbed"))
    frfs = []
    for chirp_run, source, target in (("2H", "2H", "2H"), ("2H", "2H", "3H"), ("3H", "3H", "3H")):
        frfs.append(folder / f"frf_{source}_{target}.npz")
        assert identify(["chirp", str(chirps[chirp_run]), "--input", f"voltage_{source}_v", "--output", f"true_{target}_m",
                         "--out", str(frfs[-1])]) == 0
    return folder, frfs


def test_model_updating_recovers_the_eigenfrequencies_and_cuts_the_frf_error_tenfold(perturbed_spec, tmp_path):
    from hil.presets import resolve_spec
    from hil.rotor import RotorModel
    from hil.spec import read_spec

    folder, frfs = perturbed_spec
    argv = ["update", "--spec", str(folder / "perturbed.toml"), *[f"--frf={f}" for f in frfs],
            *[f"--param={b}" for b in BOUNDS], "--popsize", "5", "--maxiter", "8", "--step-hz", "10",
            "--out", str(tmp_path / "updated.toml"), "--report", str(tmp_path / "update.json"),
            "--plot", str(tmp_path / "update.png")]
    assert identify(argv) == 0
    report = json.loads((tmp_path / "update.json").read_text())
    assert report["objective_before"][1] / report["objective_after"][1] >= 10
    def natural_frequencies(spec_path, count=3):
        """The lowest modes at standstill, each once (the y and z planes share them)."""
        freqs = RotorModel(read_spec(spec_path)).natural_frequencies_hz(0.0)
        return freqs[np.r_[True, np.diff(freqs) > 1e-3 * freqs[1:]]][:count]

    truth = natural_frequencies(resolve_spec("ims_testbench"))
    start = natural_frequencies(folder / "perturbed.toml")
    updated = natural_frequencies(tmp_path / "updated.toml")
    assert np.max(np.abs(start / truth - 1)) > 0.05  # the start was off
    assert np.max(np.abs(updated / truth - 1)) < 0.005  # the three modes up to 350 Hz, within 0.5 %


def test_bounds_that_exclude_the_start_fail_with_the_parameter_named(perturbed_spec, tmp_path, capsys):
    folder, frfs = perturbed_spec
    assert identify(["update", "--spec", str(folder / "perturbed.toml"), f"--frf={frfs[0]}",
                     "--param=stack_stiffness=1.5e8:1.8e8", "--out", str(tmp_path / "u.toml")]) == 2
    assert "stack_stiffness: the bounds [1.5e+08, 1.8e+08] exclude the start value 1.3455e+08" in capsys.readouterr().err


def test_an_unknown_parameter_is_refused_with_the_list(perturbed_spec, tmp_path, capsys):
    folder, frfs = perturbed_spec
    assert identify(["update", "--spec", str(folder / "perturbed.toml"), f"--frf={frfs[0]}",
                     "--param=shaft_colour=1:2", "--out", str(tmp_path / "u.toml")]) == 2
    assert "unknown parameter 'shaft_colour' (parameters: disk_mass" in capsys.readouterr().err


@pytest.mark.parametrize("source, target, expected", [
    ("voltage_left_v", "true_up_m", ("voltage:left", "stack:up")),
    ("voltage_M_y_v", "true_B_z_m", ("voltage:M_y", "stack:B_z")),
])
def test_model_updating_reads_an_frf_between_any_actuators(tmp_path, source, target, expected):
    from diag.ident.updating import measured_from_npz

    freq = np.arange(0.0, 301.0)
    h1 = 1e-8 / (1 + 1j * freq / 100.0)
    np.savez(tmp_path / "frf.npz", freq_hz=freq, h1=h1, coherence=np.ones_like(freq), input=source, output=target)
    measured = measured_from_npz(tmp_path / "frf.npz", (20.0, 300.0), 5.0, 0.8)
    assert (measured.input_name, measured.output_name) == expected and measured.freq_hz[0] == 20.0


def test_model_updating_refuses_an_frf_that_is_not_voltage_to_elongation(tmp_path):
    from diag.ident.updating import UpdatingInputError, measured_from_npz

    freq = np.arange(0.0, 301.0)
    np.savez(tmp_path / "frf.npz", freq_hz=freq, h1=np.ones_like(freq, dtype=complex), coherence=np.ones_like(freq),
             input="command_left_v", output="true_up_m")
    with pytest.raises(UpdatingInputError, match="compares stack voltage \\(voltage_NAME_v\\)"):
        measured_from_npz(tmp_path / "frf.npz", (20.0, 300.0), 5.0, 0.8)
