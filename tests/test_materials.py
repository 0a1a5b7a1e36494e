import pytest

from hybridgran.config.materials import load_materials
from hybridgran.errors import InputError


def test_packaged_materials():
    m = load_materials()
    assert m.diameter_m == pytest.approx(2e-4)
    assert 1e-7 < m.rayleigh_time_s() < 1e-4


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t.replace("diameter_m = 2.0e-4\n", ""), "missing required key 'particle.diameter_m'"),
        (lambda t: t.replace("friction = 0.5", "friction = -0.5"), "contact.friction"),
        (lambda t: t + "\n[contact2]\nx = 1\n", "unknown key"),
        (lambda t: t.replace("poisson_ratio = 0.25", 'poisson_ratio = "a"'), "must be float"),
    ],
)
def test_bad_materials_name_the_field(tmp_path, edit, match):
    from hybridgran.config.materials import load_materials as load

    text = open(load().source).read()
    path = tmp_path / "m.toml"
    path.write_text(edit(text))
    with pytest.raises(InputError, match=match):
        load(path)


def test_provenance_names_packaged_files_the_same_on_every_machine(tmp_path):
    from hybridgran.config.materials import load_materials

    assert load_materials().as_dict()["source"] == "hybridgran/data/materials/glass_beads.toml"
    mine = tmp_path / "mine.toml"
    mine.write_text(
        (tmp_path.parent / "x").as_posix() and load_materials().source and open(load_materials().source).read()
    )
    assert load_materials(mine).as_dict()["source"] == str(mine)
