"""The comparison report (hybridgran.reporting.html), the profile difference and the published scalings.

Run directories are built by hand in tmp_path: an "sph", a "lammps" and a "liggghts" run of the same
one-sided column (80 mm x 60 mm) relaxing to a 25-degree wedge, each with its own output times and a
tiny packing PNG.
"""

import argparse
import base64
import json
import math
import re
import struct
import zlib

import numpy as np
import pytest

from hybridgran import cli
from hybridgran.cli.report import add_cli
from hybridgran.column.experiments import PAPER_ANGLE_OF_REPOSE_DEG, final_height_scaling, runout_scaling
from hybridgran.errors import InputError
from hybridgran.io.runfolder import load_run
from hybridgran.reporting.compare import profile_difference, report_warnings
from hybridgran.reporting.html import build_report

W0, H0 = 0.08, 0.06  # one-sided column: L0 = W0, a = 0.75


def tiny_png(path, rgb=(200, 30, 30), size=2):
    """A valid size x size RGB PNG written by hand (signature, IHDR, IDAT, IEND)."""

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    raw = b"".join(b"\x00" + bytes(rgb) * size for _ in range(size))
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )
    return path


def wedge(x, runout, height, angle_deg=25.0):
    return np.clip(np.minimum(height, (runout - x) * math.tan(math.radians(angle_deg))), 0.0, None)


def make_run(root, name, engine, times, runout, height, bin_m, *, scene="one-sided", extra=None, n_maps=1, width=W0):
    """A run directory whose profile goes from the column to a wedge ending at ``runout``."""
    d = root / name
    d.mkdir()
    x = (np.arange(int(0.3 / bin_m)) + 0.5) * bin_m
    rows = ["time_s,x_m,height_m"]
    for t in times:
        s = t / times[-1]
        column = np.where(x < width, H0, 0.0)  # width = L0: the half-width when two-sided
        h = (1 - s) * column + s * wedge(x, runout, height)
        rows += [f"{float(t)!r},{float(xi)!r},{float(hi)!r}" for xi, hi in zip(x, h)]
    (d / "profiles.csv").write_text("\n".join(rows) + "\n")
    summary = dict(
        engine=engine,
        scene=scene,
        n_particles=9360,
        n_steps=60000,
        t_end_s=float(times[-1]),
        wall_time_s=42.0,
        initial_width_m=width,
        initial_height_m=H0,
        runout_m=runout,
        final_height_m=height,
        angle_of_repose_deg=25.0,
        at_rest=True,
        law="hybridgran/data/laws/default_law.json",
        materials="glass_beads.toml",
        versions={"hybridgran": "0.1.0", engine: "test"},
    )
    summary.update(extra or {})
    (d / "summary.json").write_text(json.dumps(summary))
    for k in range(n_maps):
        tiny_png(d / f"packing_t{k:03d}.png", rgb=(50 * k % 255, 100, 150))
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("collapse_runs")
    return [
        make_run(
            root,
            "sph_run",
            "sph",
            np.arange(0, 31) * 0.01,
            0.16,
            0.050,
            1.23e-3,
            extra={"spacing_m": 1.23e-3},
            n_maps=2,
        ),
        make_run(
            root, "lammps_run", "lammps", np.arange(0, 18) * 0.02, 0.17, 0.048, 2e-3, extra={"grain_diameter_m": 2e-3}
        ),
        make_run(
            root,
            "liggghts_run",
            "liggghts",
            np.arange(0, 13) * 0.025,
            0.15,
            0.052,
            2e-3,
            extra={"grain_diameter_m": 2e-3},
        ),
    ]


@pytest.fixture(scope="module")
def built(runs, tmp_path_factory):
    """The report of the three runs, built once for the tests that read it."""
    out = tmp_path_factory.mktemp("report")
    return build_report(runs, out), out


# ---------------------------------------------------------------- profile_difference


def test_constant_offset_gives_offset_over_h0():
    x = np.linspace(0.0, 0.1, 51)
    h = np.full_like(x, 0.03)
    assert profile_difference(x, h, x, h + 0.004, 0.06) == pytest.approx(0.004 / 0.06, rel=1e-12)


def test_rectangles_of_length_L_and_2L():
    """a = H on [0, L), b = H on [0, 2L), zero beyond: differ by H on half the deposit [0, 2L):
    err = sqrt(H^2 / 2) / H0."""
    dx = 1e-3
    x = (np.arange(30) + 0.5) * dx
    H = 0.04
    a = np.where(np.arange(30) < 10, H, 0.0)
    b = np.where(np.arange(30) < 20, H, 0.0)
    assert profile_difference(x, a, x, b, 0.06) == pytest.approx(H / math.sqrt(2) / 0.06, rel=1e-12)
    assert profile_difference(x, b, x, a, 0.06) == pytest.approx(H / math.sqrt(2) / 0.06, rel=1e-12)


def test_a_profile_is_empty_beyond_its_last_point():
    """A profile written only as far as its material reaches counts as h = 0 beyond: the same
    answer as the rectangles above."""
    dx, H = 1e-3, 0.04
    x = (np.arange(20) + 0.5) * dx
    assert profile_difference(x[:10], np.full(10, H), x, np.full(20, H), 0.06) == pytest.approx(
        H / math.sqrt(2) / 0.06, rel=1e-12
    )


def test_triangles_against_the_integral():
    """a = H0 (1 - x/L), b = H0 (1 - x/2L). The deposit ends where b falls below 2 % of H0, at
    x_e = 1.96 L; err^2 H0^2 = (1/x_e) [int_0^L (H0 x / 2L)^2 dx + int_L^x_e H0^2 (1 - x/2L)^2 dx]."""
    L = 0.05
    x = np.linspace(0.0, 3 * L, 30001)
    a = np.clip(H0 * (1 - x / L), 0, None)
    b = np.clip(H0 * (1 - x / (2 * L)), 0, None)
    x_e = 1.96 * L
    integral = H0**2 * L / 12 + 2 * L * H0**2 * (0.5**3 - 0.02**3) / 3
    expected = math.sqrt(integral / x_e) / H0
    assert profile_difference(x, a, x, b, H0) == pytest.approx(expected, rel=1e-3)
    assert expected == pytest.approx(1 / math.sqrt(12), rel=0.02)  # the untruncated value, for scale


def test_union_grid_interpolates_different_bin_widths():
    fine = np.linspace(0.0, 0.2, 401)
    coarse = np.linspace(0.0, 0.2, 41)

    def f(x):  # piecewise linear, kinks at x = 0.05 and 0.15, nodes of both grids
        return np.clip(0.05 * (0.15 - x) / 0.1, 0.0, 0.05)

    assert profile_difference(fine, f(fine), coarse, f(coarse), H0) < 1e-12
    assert profile_difference(coarse, f(coarse), fine, f(fine) + 0.003, H0) == pytest.approx(0.05, rel=0.02)


def test_scattered_grains_beyond_the_front_do_not_count():
    x = (np.arange(200) + 0.5) * 1e-3
    a = wedge(x, 0.12, 0.05)
    b = wedge(x, 0.13, 0.05)
    b_scattered = b.copy()
    b_scattered[180] = 0.002  # one grain far past the front (above 2 % of H0 = 1.2 mm)
    assert profile_difference(x, a, x, b_scattered, H0) == profile_difference(x, a, x, b, H0)


def test_profile_difference_rejects_bad_input():
    x = np.linspace(0, 1, 5)
    with pytest.raises(ValueError):
        profile_difference(x, x, x, x, 0.0)
    with pytest.raises(ValueError):
        profile_difference(x, x[:3], x, x, 1.0)


# ---------------------------------------------------------------- scalings


def test_lube_runout_scaling_branches():
    assert runout_scaling(1.0)[0] == pytest.approx(1.2)
    assert runout_scaling(2.0)[0] == pytest.approx(2.4)
    assert runout_scaling(2.3)[0] == pytest.approx(1.9 * 2.3 ** (2 / 3))
    assert runout_scaling(8.0)[0] == pytest.approx(1.9 * 4.0)
    values, source = runout_scaling(np.array([0.5, 3.0]))
    np.testing.assert_allclose(values, [0.6, 1.9 * 3.0 ** (2 / 3)])
    assert "Lube" in source and "041301" in source and "1.2 a" in source and "1.9 a^(2/3)" in source


def test_lube_final_height_scaling_branches():
    assert final_height_scaling(0.75)[0] == pytest.approx(0.75)
    assert final_height_scaling(2.0)[0] == pytest.approx(2**0.4)
    assert final_height_scaling(32.0)[0] == pytest.approx(4.0)
    _, source = final_height_scaling(1.0)
    assert "Phys. Rev. E 72, 041301" in source and "a^(2/5)" in source and "1.15" in source


def test_unconfirmed_scaling_says_so_and_bad_arguments_fail():
    value, source = runout_scaling(1.0, "lajeunesse2005")
    assert value == pytest.approx(1.8) and "not confirmed" in source
    with pytest.raises(ValueError):
        runout_scaling(0.0)
    with pytest.raises(ValueError):
        final_height_scaling(1.0, "nobody2099")
    assert PAPER_ANGLE_OF_REPOSE_DEG == 25.0


# ---------------------------------------------------------------- the report

SECTIONS = ("profiles", "deposit-table", "profile-difference", "packing-maps", "experiments", "provenance")


def _images(html_text):
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html_text)]


def test_report_has_every_section_and_embedded_images(built):
    path, out = built
    assert path == out / "report.html"
    text = path.read_text()
    for section in SECTIONS:
        assert f'<section id="{section}"' in text, section
    assert 'id="warnings"' not in text  # consistent one-sided runs at rest: nothing to warn about
    for label in ("SPH, one-sided, spacing 1.23 mm, law default_law", "LAMMPS, one-sided, grains 2 mm"):
        assert label in text
    assert "25°" in text and "Lube, Huppert, Sparks &amp; Freundt (2005)" in text
    assert "sqrt(mean over G of (h_a(x) − h_b(x))²) / H0" in text
    for unit in ("runout L∞ (mm)", "final height H∞ (mm)", "angle of repose (°)", "wall time (s)"):
        assert unit in text
    assert "default_law.json" in text and "versions.lammps" in text and "spacing_m" in text
    images = _images(text)
    assert len(images) == 2 + 4  # profiles + scalings figures, 2 + 1 + 1 packing maps
    assert all(img[:8] == b"\x89PNG\r\n\x1a\n" for img in images)
    for name in ("profiles.png", "scalings.png", "report.json"):
        assert (out / name).is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_report_numbers(runs, built):
    data = json.loads((built[1] / "report.json").read_text())
    loaded = [load_run(d) for d in runs]
    panels = data["profile_panels"]
    assert len(panels) == 4 and panels[-1]["title"] == "final profile"
    assert panels[-1]["times_s"] == [float(r.times[-1]) for r in loaded]
    for panel in panels[:-1]:
        target = float(panel["title"].split("≈")[1].split()[0])
        for run, t in zip(loaded, panel["times_s"]):
            spacing = float(np.diff(run.times).max())
            assert t in run.profiles and abs(t - target) <= spacing / 2 + 1e-12
    diffs = {(d["reference"], d["other"]): d["error"] for d in data["profile_differences"]}
    assert len(diffs) == 3
    sph, lmp = loaded[0], loaded[1]
    expected = profile_difference(*sph.final_profile, *lmp.final_profile, sph.H0_m)
    assert diffs[(sph.label, lmp.label)] == pytest.approx(expected)
    assert 0.0 < expected < 0.2
    exp = data["experiments"][1]
    assert exp["aspect_ratio"] == pytest.approx(H0 / W0)
    assert exp["runout_norm"] == pytest.approx((0.17 - W0) / W0)
    assert exp["final_height_norm"] == pytest.approx(0.048 / W0)
    assert exp["runout_norm_lube2005"] == pytest.approx(1.2 * H0 / W0)
    assert exp["final_height_norm_lube2005"] == pytest.approx(H0 / W0)


def test_mixed_sidedness_is_warned_and_uses_half_width(tmp_path):
    one = make_run(tmp_path, "one", "sph", [0.0, 0.1, 0.2], 0.16, 0.05, 1.23e-3)
    geometry = {
        "kind": "two-sided",
        "origin_x_m": 0.04,
        "direction": 1,
        "initial_width_m": 0.02,
        "initial_height_m": H0,
        "bin_width_m": 2e-3,
    }  # as hybridgran.column.output writes it
    two = make_run(
        tmp_path,
        "two",
        "lammps",
        [0.0, 0.1, 0.2],
        0.09,
        0.05,
        2e-3,
        scene="my_bed.toml",
        extra={"grain_diameter_m": 2e-3, "geometry": geometry},
        width=0.02,
        n_maps=0,
    )
    path = build_report([one, two], tmp_path / "out")
    text = path.read_text()
    assert 'id="warnings"' in text and "One-sided and two-sided runs are mixed" in text
    assert "no packing-fraction PNG" in text
    for section in SECTIONS:
        assert f'<section id="{section}"' in text
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["experiments"][1]["L0_m"] == pytest.approx(0.02)  # the half-width
    assert data["experiments"][1]["aspect_ratio"] == pytest.approx(H0 / 0.02)
    assert "geometry.kind" in text  # provenance shows the nested geometry


@pytest.mark.parametrize(
    "extra, two_sided, warning",
    [
        ({}, False, None),  # scene "one-sided"
        ({"scene": "two_sided"}, True, None),
        ({"scene": "bed.toml"}, False, "assumed one-sided"),
        ({"sides": "two-sided", "scene": "bed.toml"}, True, None),
        ({"aspect_ratio": H0 / (2 * W0)}, False, "initial_width_m must be L0"),
        ({"at_rest": False}, False, "not at rest"),
        ({"angle_of_repose_deg": None}, False, "angle_of_repose_deg is null"),
    ],
)
def test_sidedness_and_warnings(tmp_path, extra, two_sided, warning):
    run = load_run(make_run(tmp_path, "r", "sph", [0.0, 0.2], 0.16, 0.05, 2e-3, extra=extra))
    assert run.two_sided is two_sided and run.L0_m == W0
    warnings = report_warnings([run])
    if warning is None:
        assert warnings == []
    else:
        assert len(warnings) == 1 and warning in warnings[0]


def _break(tmp_path, how):
    d = make_run(tmp_path, "bad", "lammps", [0.0, 0.1], 0.16, 0.05, 2e-3, extra={"grain_diameter_m": 2e-3})
    summary = json.loads((d / "summary.json").read_text())
    if how == "no summary":
        (d / "summary.json").unlink()
    elif how == "bad json":
        (d / "summary.json").write_text('{"engine": "lammps", ')
    elif how == "missing field":
        del summary["runout_m"]
        (d / "summary.json").write_text(json.dumps(summary))
    elif how == "no grain size":
        del summary["grain_diameter_m"]
        (d / "summary.json").write_text(json.dumps(summary))
    elif how == "unknown engine":
        summary["engine"] = "yade"
        (d / "summary.json").write_text(json.dumps(summary))
    elif how == "no profiles":
        (d / "profiles.csv").unlink()
    elif how == "missing column":
        text = (d / "profiles.csv").read_text().replace("height_m", "h_m", 1)
        (d / "profiles.csv").write_text(text)
    elif how == "bad number":
        (d / "profiles.csv").write_text("time_s,x_m,height_m\n0.0,0.001,abc\n")
    return d


@pytest.mark.parametrize(
    "how, file, what",
    [
        ("no summary", "summary.json", "missing"),
        ("bad json", "summary.json", "not valid JSON"),
        ("missing field", "summary.json", "runout_m"),
        ("no grain size", "summary.json", "grain_diameter_m"),
        ("unknown engine", "summary.json", "yade"),
        ("no profiles", "profiles.csv", "missing"),
        ("missing column", "profiles.csv", "height_m"),
        ("bad number", "profiles.csv", "line 2"),
    ],
)
def test_bad_inputs_name_the_file(tmp_path, how, file, what):
    d = _break(tmp_path, how)
    with pytest.raises(InputError) as err:
        build_report([d], tmp_path / "out")
    assert str(d / file) in str(err.value) and what in str(err.value)
    assert not (tmp_path / "out" / "report.html").exists()


def test_missing_directory(tmp_path):
    with pytest.raises(InputError, match="not a directory"):
        build_report([tmp_path / "nowhere"], tmp_path / "out")


def test_cli_passes_dirs_and_prints_the_report_path(runs, tmp_path, capsys, monkeypatch):
    import hybridgran.reporting

    assert cli.report in cli.COMMANDS
    calls = []

    def fake_build(run_dirs, out_dir, calibration=None):  # the report itself is tested above; this checks the wiring
        calls.append((run_dirs, out_dir))
        return out_dir / "report.html"

    monkeypatch.setattr(hybridgran.reporting, "build_report", fake_build)
    parser = argparse.ArgumentParser()
    add_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["report", *map(str, runs[:2]), "--out", str(tmp_path / "r")])
    assert args.func(args) == 0
    assert calls == [(list(runs[:2]), tmp_path / "r")]
    assert capsys.readouterr().out.strip() == str(tmp_path / "r" / "report.html")


# ---------------------------------------------------------------- where engines disagree; calibration


def test_engine_disagreement_is_measured_against_the_run_to_run_spread(tmp_path):
    from hybridgran.reporting.compare import RUN_TO_RUN_SPREAD

    times = np.arange(0, 11) * 0.02
    sph = make_run(tmp_path, "sph", "sph", times, 0.16, 0.05, 2e-3, extra={"angle_of_repose_deg": 24.6})
    dem = {"grain_diameter_m": 2e-3}
    lammps = make_run(tmp_path, "a", "lammps", times, 0.16, 0.05, 2e-3, extra={**dem, "angle_of_repose_deg": 32.7})
    liggghts = make_run(tmp_path, "b", "liggghts", times, 0.16, 0.05, 2e-3, extra={**dem, "angle_of_repose_deg": 25.5})
    path = build_report([sph, lammps, liggghts], tmp_path / "out")
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    angles = [d for d in data["engine_disagreements"] if d["quantity"] == "angle_of_repose_deg"]
    assert len(angles) == 3  # every pair of different engines
    sph_dem = 0.5 * sum(RUN_TO_RUN_SPREAD[e]["angle_of_repose_deg"][1] for e in ("sph", "dem"))
    sph_lammps, sph_liggghts, lammps_liggghts = angles
    assert sph_lammps["difference"] == pytest.approx(24.6 - 32.7) and sph_lammps["spread"] == pytest.approx(sph_dem)
    assert sph_lammps["beyond_spread"] and not sph_liggghts["beyond_spread"]  # 8.1 and 0.9 deg against 1.8 deg
    assert lammps_liggghts["beyond_spread"] and lammps_liggghts["spread"] == pytest.approx(1.0)
    text = path.read_text()
    assert "8.1° apart, beyond the run-to-run spread (1.8°)" in text
    assert "0.9° apart, within the run-to-run spread (1.8°)" in text
    # equal runouts: within the spread
    assert not any(d["beyond_spread"] for d in data["engine_disagreements"] if d["quantity"] == "runout_norm")


def test_the_report_carries_the_calibration(runs, tmp_path):
    from hybridgran.constitutive.lawfile import Law, default_law_path

    calibration = tmp_path / "calibration"
    calibration.mkdir()
    (calibration / "law.json").write_text(default_law_path().read_text())
    tiny_png(calibration / "fig2_stress_history.png")
    path = build_report(runs, tmp_path / "out", calibration=calibration)
    text = path.read_text()
    assert '<section id="calibration"' in text and "fig2_stress_history.png" in text
    assert "law_A_surfaces.png" in text and "law_mu_i.png" in text  # the default law has its mu(I) section
    rms = Law.load().data["fit_residuals"]["unloading"]["shear"]["rms_Pa"]
    assert f"<td>{rms:.3g}</td>" in text
    assert len(_images(text)) == 2 + 4 + 3  # the run figures and maps, the A-surfaces, mu(I), the stress history
    assert (tmp_path / "out" / "law_A_surfaces.png").is_file()
