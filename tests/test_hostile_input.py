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


# ---- files that are not what they claim, and output folders that cannot be ------------------------
def test_a_binary_scene_file_is_refused(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(InputError, match=r"scene.toml: not a text file"):
        load_scene(path)


def _atoms_dump(path, count):
    path.write_text(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n"
        f"{count}\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 1\nITEM: ATOMS id x y z vx vy vz radius mass\n"
    )


def test_a_dump_with_a_negative_row_count_is_refused(tmp_path):
    from hybridgran.io.dumps import iter_frames

    path = tmp_path / "atoms.dump"
    _atoms_dump(path, -3)
    with pytest.raises(InputError, match=r"atoms.dump: line 4: row count -3; must be >= 0"):
        list(iter_frames(path, "atoms"))


def test_a_binary_dump_is_refused(tmp_path):
    from hybridgran.io.dumps import iter_frames

    path = tmp_path / "atoms.dump"
    path.write_bytes(b"ITEM: TIMESTEP\n\xff\xfe\xfa\x00\n")
    with pytest.raises(InputError, match=r"atoms.dump: line \d+: not text"):
        list(iter_frames(path, "atoms"))


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_an_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path, where):
    from hybridgran import api

    blocker = tmp_path / "taken"
    blocker.write_text("a user's file")
    out = blocker if where == "file" else blocker / "run"
    message = "is a file, not a folder" if where == "file" else "lies under a file"
    with pytest.raises(InputError, match=message):
        api.collapse("one-sided", overrides={"sph.t_end_s": 0.01}, out=out)
    assert blocker.read_text() == "a user's file"


def test_the_cli_reports_an_unusable_out_as_one_line(tmp_path, capsys):
    from hybridgran.cli import main

    blocker = tmp_path / "taken"
    blocker.write_text("x")
    assert main(["report", str(tmp_path), "--out", str(blocker)]) == 2  # checked before the runs are read
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a folder" in err[0]


def test_a_dump_row_with_nan_is_refused_naming_its_line(tmp_path):
    from hybridgran.io.dumps import iter_frames

    path = tmp_path / "atoms.dump"
    _atoms_dump(path, 2)
    with open(path, "a") as fh:
        fh.write("1 0.5 0.5 0.5 0 0 0 1e-4 1e-8\n2 nan 0.5 0.5 0 0 0 1e-4 1e-8\n")
    with pytest.raises(InputError, match=r"atoms.dump: line 11: non-finite value \(timestep 0\); 1 row"):
        list(iter_frames(path, "atoms"))
