"""Hostile numeric input: NaN and infinity are bad input, refused where they enter with one line naming
the field (a comparison with NaN is false, so a bare range check would let them through)."""

import math

import pytest

from hybridgran.config.materials import load_materials
from hybridgran.config.scene import load_scene
from hybridgran.errors import InputError

NON_FINITE = ("nan", "inf", "-inf")


@pytest.mark.parametrize("text", NON_FINITE)
@pytest.mark.parametrize(
    "key",
    [
        "physics.settle_time_s",
        "sph.t_end_s",
        "sph.spacing_m",
        "sph.hfac",
        "sph.sleep_after_s",
        "physics.initial_packing",
        "physics.gravity_mps2",
        "column.width_m",
        "dem.grain_diameter_m",
    ],
)
def test_non_finite_scene_values_are_refused_naming_the_key(key, text):
    with pytest.raises(InputError, match=rf"'{key}' = .*must be a finite number"):
        load_scene("one-sided", [f"{key}={text}"])


def test_the_error_blames_the_override_and_states_the_allowed_range():
    with pytest.raises(
        InputError, match=r"^--set: 'physics.initial_packing' = nan; must be a finite number \(>= 0.3 and <= 0.74\)$"
    ):
        load_scene("one-sided", ["physics.initial_packing=nan"])


@pytest.mark.parametrize("text", NON_FINITE)
def test_non_finite_materials_are_refused(tmp_path, text):
    from importlib import resources

    packaged = (resources.files("hybridgran") / "data" / "materials" / "glass_beads.toml").read_text()
    assert "density_kgm3 = 2500.0" in packaged
    path = tmp_path / "beads.toml"
    path.write_text(packaged.replace("density_kgm3 = 2500.0", f"density_kgm3 = {text}"))
    with pytest.raises(InputError, match=r"density_kgm3' = .*finite"):
        load_materials(path)


def test_finite_values_still_pass():
    scene = load_scene("one-sided", ["sph.t_end_s=0.5"])
    assert math.isclose(scene.sph["t_end_s"], 0.5)
