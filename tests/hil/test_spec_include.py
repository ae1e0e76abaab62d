"""A spec's include: a family of rigs shares one description (hil.spec.read_document)."""

import pytest

from hil.spec import SpecError, read_document, read_spec

BASE = """
[materials.steel]
youngs_modulus_pa = 2.1e11
density_kg_m3 = 7850.0

[[shaft]]
length_m = 0.5
outer_diameter_m = 0.05
elements = 4

[[bearings]]
name = "left"
node = 0
kyy = 1e7
kzz = 1e7
"""


def test_arrays_of_tables_add_up_in_include_order(tmp_path):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "rig.toml").write_text('include = ["base.toml"]\n[rotor]\nname = "rig"\n'
                                       '[[bearings]]\nname = "right"\nnode = 4\nkyy = 2e7\nkzz = 2e7\n')
    document = read_document(tmp_path / "rig.toml")
    assert [b["name"] for b in document["bearings"]] == ["left", "right"] and "include" not in document
    spec = read_spec(tmp_path / "rig.toml")
    assert spec.name == "rig" and [b.name for b in spec.bearings] == ["left", "right"]


def test_a_preset_is_included_by_its_name(tmp_path):
    (tmp_path / "rig.toml").write_text('include = ["hp_rotor_base"]\n[rotor]\nname = "mine"\n')
    assert read_spec(tmp_path / "rig.toml").unbalance_planes[5].name == "stage6"


@pytest.mark.parametrize("files, message", [
    ({"rig.toml": 'include = ["base.toml"]\n[materials.alu]\nyoungs_modulus_pa = 7e10\ndensity_kg_m3 = 2700.0\n'},
     "rig.toml: materials is defined in base.toml already (an included file's table is not overridden; arrays of "
     "tables add up)"),
    ({"rig.toml": 'include = ["a.toml"]\n', "a.toml": 'include = ["rig.toml"]\n'}, "includes itself"),
    ({"rig.toml": 'include = ["nowhere"]\n'}, "include 'nowhere': no preset 'nowhere' (available: "),
    ({"rig.toml": 'include = "base.toml"\n'}, "include must be an array of spec names or paths, got 'base.toml'"),
    # a table of a nested include is named by the file that defines it
    ({"rig.toml": 'include = ["mid.toml"]\n[materials.alu]\nyoungs_modulus_pa = 7e10\ndensity_kg_m3 = 2700.0\n',
      "mid.toml": 'include = ["base.toml"]\n'}, "rig.toml: materials is defined in base.toml already"),
])
def test_bad_includes_are_named(tmp_path, files, message):
    (tmp_path / "base.toml").write_text(BASE)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(SpecError) as caught:
        read_spec(tmp_path / "rig.toml")
    assert message in str(caught.value)


def test_an_error_in_an_included_entry_names_its_file_and_own_index(tmp_path):
    """The merged arrays are the included files' entries then the file's own: an error's index is the merged
    one (what parse_spec sees), so the message adds which file's entry that is, through a nested include too."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "mid.toml").write_text('include = ["base.toml"]\n[[bearings]]\nname = "mid"\nnode = 2\nkyy = -1.0\n'
                                       'kzz = 1e7\n')
    (tmp_path / "rig.toml").write_text('include = ["mid.toml"]\n[[bearings]]\nname = "right"\nnode = 4\nkyy = 2e7\n'
                                       'kzz = 2e7\n')
    with pytest.raises(SpecError, match=r"rig.toml: bearings\[1\].kyy must be >= 0, got -1 \(bearings\[1\] is "
                                        r"mid.toml's bearings\[0\]\)"):
        read_spec(tmp_path / "rig.toml")
    (tmp_path / "mid.toml").write_text('include = ["base.toml"]\n')
    (tmp_path / "rig.toml").write_text('include = ["mid.toml"]\n[[bearings]]\nname = "right"\nnode = 40\nkyy = 2e7\n'
                                       'kzz = 2e7\n')
    with pytest.raises(SpecError, match=r"bearings\[1\]\.node .* \(bearings\[1\] is rig.toml's bearings\[0\]\)"):
        read_spec(tmp_path / "rig.toml")
    (tmp_path / "plain.toml").write_text(BASE.replace("kyy = 1e7", "kyy = -1e7"))
    with pytest.raises(SpecError) as caught:  # no include: the index is the file's own, nothing to add
        read_spec(tmp_path / "plain.toml")
    assert "bearings[0].kyy" in str(caught.value) and " is " not in str(caught.value).split("got")[-1]


def test_odd_arrays_and_same_named_files_still_give_a_clear_error(tmp_path):
    """A list of non-tables in an including file, an empty array against a table, and an included file named
    as the includer (in another folder): each a SpecError naming the right file, never a traceback."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "rig.toml").write_text('include = ["base.toml"]\nbearings = [3]\n')
    with pytest.raises(SpecError, match=r"bearings\[1\] must be a table, got int \(bearings\[1\] is rig.toml's "
                                        r"bearings\[0\]\)"):
        read_spec(tmp_path / "rig.toml")
    (tmp_path / "empty.toml").write_text("connections = []\n")
    (tmp_path / "rig.toml").write_text('include = ["empty.toml"]\n[connections]\nkind = "sfd"\n')
    with pytest.raises(SpecError, match="rig.toml: connections is defined in empty.toml already"):
        read_spec(tmp_path / "rig.toml")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text(BASE.replace("kyy = 1e7", "kyy = -5.0"))
    (tmp_path / "top").mkdir()
    (tmp_path / "top" / "base.toml").write_text('include = ["../sub/base.toml"]\n')
    with pytest.raises(SpecError) as caught:
        read_spec(tmp_path / "top" / "base.toml")
    assert str(caught.value).endswith(f"(bearings[0] is {(tmp_path / 'sub' / 'base.toml').resolve()}'s bearings[0])")


def test_a_file_included_twice_through_two_includes_is_named(tmp_path):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "da.toml").write_text('include = ["base.toml"]\n')
    (tmp_path / "db.toml").write_text('include = ["base.toml"]\n')
    (tmp_path / "rig.toml").write_text('include = ["da.toml", "db.toml"]\n')
    with pytest.raises(SpecError, match=r"base.toml is included twice \(by da.toml and by db.toml\): include it once"):
        read_spec(tmp_path / "rig.toml")
    (tmp_path / "arrays.toml").write_text('[[bearings]]\nname = "extra"\nnode = 2\nkyy = 1e7\nkzz = 1e7\n')
    (tmp_path / "rig.toml").write_text('include = ["base.toml", "arrays.toml", "arrays.toml"]\n')
    with pytest.raises(SpecError, match=r"arrays.toml is included twice \(by rig.toml and by rig.toml\)"):
        read_spec(tmp_path / "rig.toml")  # arrays only: no table would have clashed
