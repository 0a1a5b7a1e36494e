"""The engine-neutral collapse outputs (hybridgran.column.output) on hand-built particle sets,
and the ``collapse`` subcommand's front door."""

import argparse
import json

import numpy as np
import pytest

from hybridgran.column.geometry import CollapseGeometry
from hybridgran.column.output import (
    PACKING_RANGE,
    STRAIN_NAMES,
    STRESS_NAMES,
    VTU_FIELDS,
    CollapseRecorder,
    half_profiles,
    surface_profile,
)
from hybridgran.errors import InputError
from hybridgran.io.files import read_csv
from hybridgran.io.runfolder import SUMMARY_SCHEMA


def heap(slope_deg, length, spacing, x0=0.0, sign=1):
    """Particles filling a triangle of the given slope from x0 outward (2-D, (x, z))."""
    pts = []
    tan = np.tan(np.radians(slope_deg))
    for i in range(int(length / spacing)):
        x = (i + 0.5) * spacing
        for k in range(int((length - x) * tan / spacing)):
            pts.append((x0 + sign * x, (k + 0.5) * spacing))
    return np.array(pts)


def test_geometry_of_the_three_kinds():
    g = CollapseGeometry.for_box(["right"], 0.08, 0.06, 0.001)
    assert (g.kind, g.origin_x_m, g.initial_width_m) == ("one-sided", 0.0, 0.08)
    g = CollapseGeometry.for_box(["left"], 0.08, 0.06, 0.001)
    assert g.distance(np.array([0.08, 0.0]))[1] == pytest.approx(0.08)
    g = CollapseGeometry.for_box(["left", "right"], 0.08, 0.06, 0.001)
    assert g.kind == "two-sided" and g.initial_width_m == 0.04 and g.aspect_ratio == pytest.approx(1.5)
    np.testing.assert_allclose(g.distance([0.0, 0.08]), [0.04, 0.04])


def test_profile_and_deposit_of_a_known_heap(tmp_path):
    s = 1e-3
    pts = heap(30.0, 0.1, s)
    g = CollapseGeometry.for_box(["right"], 0.05, 0.05, s)
    rec = CollapseRecorder(tmp_path, g, engine="test", vtu=False, figures=False)
    rec.add_frame(0.5, pts, 0.5 * s, packing=np.full(len(pts), 0.6))
    dep = rec.deposit()
    assert dep["angle_of_repose_deg"] == pytest.approx(30.0, abs=1.5)
    assert dep["runout_m"] == pytest.approx(0.1, abs=3 * s)
    assert dep["final_height_m"] == pytest.approx(0.1 * np.tan(np.radians(30)), abs=2 * s)
    summary = rec.finish(
        {
            "scene": "hand-built",
            "n_particles": len(pts),
            "n_steps": 0,
            "t_end_s": 0.5,
            "wall_time_s": 0.0,
            "at_rest": True,
        }
    )
    assert set(SUMMARY_SCHEMA) <= set(summary)
    prof = read_csv(tmp_path / "profiles.csv")
    assert list(prof) == ["time_s", "x_m", "height_m"] and np.all(prof["time_s"] == 0.5)


def test_two_sided_folds_both_halves_by_the_larger_height(tmp_path):
    s = 1e-3
    left = heap(30.0, 0.05, s, x0=0.04, sign=-1)
    right = heap(20.0, 0.05, s, x0=0.04, sign=1)
    g = CollapseGeometry.for_box(["left", "right"], 0.08, 0.05, s)
    xc, h = surface_profile(g, np.vstack([left, right]), 0.5 * s)
    _, hm, hp = half_profiles(g, np.vstack([left, right]), 0.5 * s, xc[-1] + 0.5 * s)
    np.testing.assert_allclose(h[: len(hm)], np.maximum(hm, hp)[: len(h)])
    assert hm[10] > hp[10]  # the steeper left half is higher near the centre
    rec = CollapseRecorder(tmp_path, g, engine="test", vtu=False, figures=False)
    rec.add_frame(0.0, np.vstack([left, right]), 0.5 * s)
    dep = rec.deposit()
    assert dep["angle_of_repose_minus_deg"] == pytest.approx(30.0, abs=2)
    assert dep["angle_of_repose_plus_deg"] == pytest.approx(20.0, abs=2)
    assert dep["symmetry_max_height_difference_m"] > 5 * s


def test_vtu_series_figures_and_no_nan(tmp_path):
    import meshio

    s = 2e-3
    pts = heap(30.0, 0.05, s)
    n = len(pts)
    g = CollapseGeometry.for_box(["right"], 0.03, 0.03, s)
    rec = CollapseRecorder(tmp_path, g, engine="test")
    rng = np.random.default_rng(1)
    ids = rng.permutation(n) + 7
    stress, strain = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    for t in (0.0, 0.01, 0.05):
        rec.add_frame(
            t,
            np.column_stack([pts[:, 0], np.zeros(n), pts[:, 1]]),
            0.5 * s,
            ids=ids,
            velocity=rng.normal(size=(n, 3)),
            packing=rng.uniform(*PACKING_RANGE, n),
            stress=stress,
            strain=strain,
            point_data={"asleep": np.arange(n) % 3 == 0},
        )
    with pytest.raises(ValueError, match="stress"):
        rec.add_frame(0.1, pts, 0.5 * s, stress=np.full((n, 6), np.nan))
    rec.finish({"scene": "x"})
    pvd = (tmp_path / "collapse.pvd").read_text()
    assert pvd.count("<DataSet") == 3 and "compressive positive" in pvd
    mesh = meshio.read(tmp_path / "frames" / "frame_00002.vtu")
    data = mesh.point_data
    assert data["id"].dtype == np.int64 and np.array_equal(data["id"], ids)
    assert data["asleep"].dtype == np.uint8 and np.array_equal(data["asleep"], np.arange(n) % 3 == 0)
    # each named component is its column of the (xx, yy, zz, xy, yz, zx) 6-vector
    for k, (sname, ename) in enumerate(zip(STRESS_NAMES, STRAIN_NAMES)):
        assert np.array_equal(data[sname], stress[:, k]) and np.array_equal(data[ename], strain[:, k])
    assert STRESS_NAMES[3] == "stress_xy_Pa" and STRAIN_NAMES[5] == "gamma_zx"
    assert data["velocity_mps"].shape == (n, 3)
    assert mesh.field_data["TimeValue"][0] == 0.05 and mesh.field_data["compressive_stress_positive"][0] == 1
    assert set(data) <= set(VTU_FIELDS)
    assert (tmp_path / "packing_maps.png").is_file() and (tmp_path / "profiles.png").is_file()
    assert sorted(rec.maps) == [0.01, 0.05]


@pytest.mark.parametrize("compression", ["zlib", "lzma"])
def test_compressed_frames_hold_the_same_arrays_in_fewer_bytes(tmp_path, compression):
    import meshio

    s = 2e-3
    pts = heap(30.0, 0.05, s)
    g = CollapseGeometry.for_box(["right"], 0.03, 0.03, s)
    frames = {}
    for name in ("none", compression):
        rec = CollapseRecorder(tmp_path / name, g, engine="test", figures=False, vtu_compression=name)
        rec.add_frame(0.0, pts, 0.5 * s, packing=np.full(len(pts), 0.6), strain=np.zeros((len(pts), 6)))
        frames[name] = tmp_path / name / "frames" / "frame_00000.vtu"
    raw, packed = (meshio.read(frames[k]) for k in ("none", compression))
    assert np.array_equal(raw.points, packed.points)
    for key in raw.point_data:
        assert np.array_equal(raw.point_data[key], packed.point_data[key]), key
    assert frames[compression].stat().st_size < 0.5 * frames["none"].stat().st_size  # zeros and constants


def cli(argv):
    from hybridgran.cli.collapse import add_cli

    parser = argparse.ArgumentParser()
    add_cli(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_collapse_runs_a_scene_file(tmp_path, capsys):
    scene = tmp_path / "tiny.toml"
    scene.write_text(
        "[column]\nwidth_m = 0.03\nheight_m = 0.03\n[domain]\nlength_m = 0.12\n"
        "[sph]\nspacing_m = 0.005\nt_end_s = 0.2\n[output]\nvtu = false\nfigures = false\n"
    )
    out = tmp_path / "out"
    assert (
        cli(["collapse", "--scene", str(scene), "--out", str(out), "--quiet", "--set", "physics.kinetic_stress=false"])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "sph" and summary["scene"] == "tiny" and summary["n_particles"] == 36
    assert summary["scene_values"]["physics"]["kinetic_stress"] is False
    assert "runout" in capsys.readouterr().out


def test_cli_rejects_a_bad_override(tmp_path):
    with pytest.raises(InputError, match="column.width_m"):
        cli(["collapse", "--scene", "one-sided", "--out", str(tmp_path), "--set", "column.width_m=-1.0"])
