"""Scene files: the built-in scenes, overrides, and clear errors for bad input."""

import json

import pytest

from hybridgran.config.scene import DEM_FIELDS, SCHEMA, builtin_scenes, load_scene
from hybridgran.errors import InputError


def test_builtin_scenes_are_the_paper_bed():
    assert {"one-sided", "two-sided"} <= set(builtin_scenes())
    one = load_scene("one-sided")
    two = load_scene("two-sided")
    assert one.lattice == (65, 48) and two.lattice == (65, 48)
    assert one.physics["dimension"] == 3 and one.sph["depth_layers"] == 3  # 65 x 48 x 3 = 9360 particles
    assert one.kind == "one-sided" and one.removed_walls == ("right",)
    assert two.kind == "two-sided" and two.removed_walls == ("left", "right")
    assert one.depth_m == pytest.approx(0.005)
    assert one.physics["phi_critical"] == pytest.approx(0.523)
    assert one.dem["grain_diameter_m"] == pytest.approx(1.5e-3)
    assert set(DEM_FIELDS) <= set(SCHEMA)


def test_overrides_from_set_strings_and_dict():
    sc = load_scene(
        "one-sided", ["sph.spacing_m=0.004", "walls.remove=[]", "physics.kinetic_stress=false", "physics.dimension=2"]
    )
    assert sc.spacing_m == 0.004 and sc.kind == "static" and sc.physics["kinetic_stress"] is False
    sc = load_scene("two-sided", {"column.width_m": 0.04})
    assert sc.width_m == 0.04


def write(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


BASE = """
[column]
width_m = {width}
height_m = 0.05
[domain]
length_m = 0.2
[sph]
spacing_m = {spacing}
{extra}
"""


def test_a_minimal_file_gets_the_defaults(tmp_path):
    sc = load_scene(write(tmp_path, BASE.format(width=0.05, spacing=0.005, extra="")))
    assert sc.name == "scene" and sc.removed_walls == ("right",) and sc.sph["hfac"] == 1.3


@pytest.mark.parametrize(
    "width, spacing, extra, field",
    [
        (0.05, 0.005, "typo_key = 1", "sph.typo_key"),
        (-0.05, 0.005, "", "column.width_m"),
        (0.05, 0.04, "", "sph.spacing_m"),
        (0.05, 0.005, "dt_factor = -1.0", "sph.dt_factor"),
        (0.05, 0.005, "[walls]\nremove = ['front']", "walls.remove"),
        (0.05, 0.005, "[physics]\ndimension = 4", "physics.dimension"),
        (0.05, 0.005, "[physics]\ninitial_packing = 0.9", "physics.initial_packing"),
    ],
)
def test_bad_scene_files_name_the_field(tmp_path, width, spacing, extra, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        load_scene(write(tmp_path, BASE.format(width=width, spacing=spacing, extra=extra)))


def test_range_is_in_the_message(tmp_path):
    with pytest.raises(InputError, match=r"must be <= 0\.025"):
        load_scene(write(tmp_path, BASE.format(width=0.05, spacing=0.04, extra="")))


def test_unknown_scene_and_unknown_override():
    with pytest.raises(InputError, match="not a built-in scene"):
        load_scene("three-sided")
    with pytest.raises(InputError, match="sph.nope"):
        load_scene("one-sided", ["sph.nope=1"])


def test_law_file_of_the_wrong_version(tmp_path):
    from hybridgran.constitutive.lawfile import default_law_path
    from hybridgran.sph.state import make_setup

    data = json.loads(default_law_path().read_text())
    data["version"] = 99
    bad = tmp_path / "law.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(InputError, match="version"):
        make_setup(load_scene("one-sided"), law=bad)
