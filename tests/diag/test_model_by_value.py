"""The model by value: a recording keeps the specs it was made on (hil.spec_document), rt-diag estimates with
that copy whatever the file says later, and --model gives another spec, stated in the output."""

import json
import shutil

import pytest

from diag.cli import main as rt_diag
from hil import spec_document
from hil.config import RigConfig, overlay
from hil.presets import preset_path, resolve_spec
from hil.spec import SpecError, read_spec
from rt.session import run

BEARING = "disc_spring_stiffness_n_per_m = 4.35e7 "  # the IMS preset's active bearings' disc spring
RETUNED = "disc_spring_stiffness_n_per_m = 8.7e7 "   # twice as stiff: a model that gives another estimate


def test_a_capture_is_the_include_resolved_spec_and_its_hash_ignores_the_layout(tmp_path):
    captured = spec_document.capture("hp_rotor", resolve_spec("hp_rotor"))  # includes hp_rotor_base
    assert "include" in captured.text and "include" not in json.loads(captured.document)
    assert captured.spec() == read_spec(resolve_spec("hp_rotor"))
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(preset_path().read_text())
    b.write_text("# the same rig, commented\n" + preset_path().read_text())
    first, second = spec_document.capture("a", a), spec_document.capture("b", b)
    assert first.text != second.text and first.sha256 == second.sha256
    reordered = preset_path().read_text().replace(
        "youngs_modulus_pa = 2.1e11     # structural steel\n", "").replace(
        "\npoisson = 0.3\n", "\npoisson = 0.3\nyoungs_modulus_pa = 2.1e11\n")
    assert reordered.index("poisson = 0.3") < reordered.index("youngs_modulus_pa")  # moved after poisson
    b.write_text(reordered)  # the same fields in another order
    assert spec_document.capture("b", b).sha256 == first.sha256
    b.write_text(preset_path().read_text().replace(BEARING, RETUNED))
    assert spec_document.capture("b", b).sha256 != first.sha256


def test_a_damaged_or_incomplete_copy_is_refused(tmp_path):
    kept = spec_document.capture("ims_testbench", preset_path()).as_dict()
    assert spec_document.from_dict(kept, "here").spec() == read_spec(preset_path())
    with pytest.raises(SpecError, match="does not hash to its sha256"):
        spec_document.from_dict({**kept, "document": kept["document"].replace("passive ball bearing", "passive bearing", 1)}, "here")
    with pytest.raises(SpecError, match="here: not a kept spec"):
        spec_document.from_dict({**kept, "format": "other"}, "here")
    with pytest.raises(SpecError, match="includes 'hp_rotor_base', whose text was not kept"):
        spec_document.from_text("hp_rotor", resolve_spec("hp_rotor").read_text(), "hp_rotor.toml")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A reference and a case (80 g mm at ring 3) at two speeds on a copy of the IMS preset in a folder."""
    folder = tmp_path_factory.mktemp("by_value")
    spec = folder / "rig.toml"
    shutil.copy(preset_path(), spec)
    for name, unbalances, seed in (("ref", (), 1), ("case", ({"plane": "ring3", "gmm": 80.0, "deg": 40.0},), 2)):
        config = overlay(RigConfig(), driver="sim", pace="fast", steps_rpm=(8000.0, 12000.0), dwell_s=1.0,
                         seed=seed, unbalances=unbalances).replace("model", spec=str(spec))
        result = run(config, record=folder / f"{name}.h5")
        assert result.exit_status == 0, result.faults
        if name == "ref":
            (folder / "ref.json").write_text(json.dumps(result.reference))
    return folder


def diagnosed(capsys, *argv):
    """rt-diag's JSON result of ``argv``."""
    assert rt_diag([*map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_a_spec_file_edited_or_removed_after_the_recording_changes_nothing(recorded, capsys):
    case, reference, spec = recorded / "case.h5", recorded / "ref.h5", recorded / "rig.toml"
    before = diagnosed(capsys, case, "--reference", reference)
    assert before["location"] == "ring3"
    assert before["model"] == {"spec": str(spec), "sha256": spec_document.capture("x", spec).sha256,
                               "from": "kept in the case recording"}
    original = spec.read_text()
    try:
        spec.write_text(original.replace(BEARING, RETUNED))
        assert diagnosed(capsys, case, "--reference", reference) == before
        # --model naming the recorded spec's own path reads the file as it is now, not the kept copy
        edited = diagnosed(capsys, case, "--reference", reference, "--model", spec)
        assert edited["model"]["sha256"] == spec_document.capture("x", spec).sha256 != before["model"]["sha256"]
        assert abs(edited["magnitude_gmm"] / before["magnitude_gmm"] - 1) > 0.01
        spec.unlink()
        assert diagnosed(capsys, case, "--reference", reference) == before
    finally:
        spec.write_text(original)


def test_model_gives_another_spec_and_says_so(recorded, capsys, tmp_path):
    case, reference = recorded / "case.h5", recorded / "ref.h5"
    before = diagnosed(capsys, case, "--reference", reference)
    retuned = tmp_path / "retuned.toml"
    retuned.write_text(preset_path().read_text().replace(BEARING, RETUNED))
    got = diagnosed(capsys, case, "--reference", reference, "--model", retuned)
    assert got["model"] == {"spec": str(retuned), "sha256": spec_document.capture("x", retuned).sha256,
                            "from": "given by --model"}
    assert abs(got["magnitude_gmm"] / before["magnitude_gmm"] - 1) > 0.01  # the estimate is the other model's
    assert rt_diag([str(case), "--reference", str(reference), "--model", str(retuned)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == \
        f"model: {retuned} (sha256 {spec_document.capture('x', retuned).sha256[:12]}), given by --model"
    assert rt_diag([str(case), "--reference", str(reference), "--model", "hp_rotor"]) == 2
    assert "--model hp_rotor: other actuators or sensors than the model the case was recorded with" in \
        capsys.readouterr().err
    assert rt_diag([str(case), "--reference", str(reference), "--model", str(tmp_path / "nope.toml")]) == 2
    refused = capsys.readouterr().err
    assert f"rt-diag: --model: {tmp_path / 'nope.toml'}: cannot read" in refused
    assert "reading both recordings" not in refused  # refused before the recordings are read


def test_a_reference_is_matched_by_the_hash_of_its_kept_spec_not_its_name(recorded, capsys, tmp_path):
    case = recorded / "case.h5"
    saved = json.loads((recorded / "ref.json").read_text())
    by_h5 = diagnosed(capsys, case, "--reference", recorded / "ref.h5")
    renamed = tmp_path / "renamed.json"
    renamed.write_text(json.dumps({**saved, "spec": "/elsewhere/same_rig.toml"}))  # moved, same content
    assert diagnosed(capsys, case, "--reference", renamed)["location"] == by_h5["location"]
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**saved, "spec_sha256": "0" * 64}))
    assert rt_diag([str(case), "--reference", str(other)]) == 2
    assert "(sha256 000000000000), the case on" in capsys.readouterr().err


def test_the_function_rt_diag_shells_over_takes_recordings_or_operating_points(recorded, capsys):
    from diag.api import diagnose
    from diag.recording import DiagnosisInputError, phasor_points

    case, reference = recorded / "case.h5", recorded / "ref.h5"
    by_paths = diagnose(case, reference)
    assert json.loads(json.dumps(by_paths)) == diagnosed(capsys, case, "--reference", reference)
    points = [phasor_points(path)[0] for path in (case, reference)]
    by_points = diagnose(*points, model=str(recorded / "rig.toml"))
    for key in ("location", "located", "magnitude_gmm", "phase_deg", "margin", "relative_residual"):
        assert by_points[key] == by_paths[key], key
    assert by_points["model"]["from"] == "given"
    with pytest.raises(DiagnosisInputError, match="operating points carry no model"):
        diagnose(*points)


def test_bad_arguments_and_references_are_refused_in_one_line(recorded, capsys, tmp_path):
    from diag.api import diagnose
    from diag.recording import DiagnosisInputError, phasor_points

    case, reference = recorded / "case.h5", recorded / "ref.h5"
    points = [phasor_points(path)[0] for path in (case, reference)]
    with pytest.raises(DiagnosisInputError, match="must be a diag.phasors.OperatingPoint of"):
        diagnose(*points, model="hp_rotor")  # another rig's actuators
    with pytest.raises(DiagnosisInputError, match="both be recordings"):
        diagnose(points[0], reference)
    with pytest.raises(DiagnosisInputError, match="model must be"):
        diagnose(case, reference, model=123)
    saved = json.loads((recorded / "ref.json").read_text())
    for change, words in (({"points": [{**saved["points"][0], "speed_rpm": float("nan")}] + saved["points"][1:]},
                           "a finite speed_rpm > 0"),
                          ({"spec_sha256": 42}, "spec_sha256 must be a hex string")):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**saved, **change}))
        assert rt_diag([str(case), "--reference", str(bad)]) == 2
        assert words in capsys.readouterr().err
