"""The Python API (hybridgran.api, ``import hybridgran as hg``): the same run as the CLI, the final
particles, one-line InputErrors for bad arguments, a light package import."""

import json
import subprocess
import sys

import numpy as np
import pytest

import hybridgran as hg
from hybridgran.cli import main

# a 2-D one-sided bed of 16 x 12 particles for 0.02 s: a few seconds once the kernels are compiled
TINY = {
    "physics.dimension": 2,
    "sph.spacing_m": 0.005,
    "sph.t_end_s": 0.02,
    "output.vtu": False,
    "output.figures": False,
}
TIMINGS = ("wall_time_s", "stepping_wall_time_s", "particle_steps_per_s", "awake_particle_steps_per_s")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(CLI folder, API result in a folder, API result in a temporary folder) of the TINY scene."""
    base = tmp_path_factory.mktemp("api")
    sets = [arg for key, value in TINY.items() for arg in ("--set", f"{key}={str(value).lower()}")]
    assert main(["collapse", "--scene", "one-sided", *sets, "--out", str(base / "cli"), "--quiet"]) == 0
    return base / "cli", hg.collapse("one-sided", overrides=TINY, out=base / "api"), hg.collapse(overrides=TINY)


def without_timings(summary):
    return {k: v for k, v in summary.items() if k not in TIMINGS}


def test_collapse_gives_the_cli_run(runs):
    cli, kept, temporary = runs
    expected = without_timings(json.loads((cli / "summary.json").read_text()))
    assert without_timings(kept.summary) == expected
    assert without_timings(temporary.summary) == expected
    assert (kept.path / "profiles.csv").read_bytes() == (cli / "profiles.csv").read_bytes()
    assert temporary.path is None
    for result in (kept, temporary):
        np.testing.assert_array_equal(result.profiles.columns()["height_m"], kept.profiles.height_m)
    np.testing.assert_allclose(temporary.profiles.times, [0.0, 0.01, 0.02], atol=1e-12)
    x, h = temporary.profiles.final
    assert len(x) == len(h) and np.all(np.diff(x) > 0) and h.max() <= expected["initial_height_m"] + 0.005


def test_final_particles_conserve_count_and_mass(runs):
    _, kept, temporary = runs
    p, n = temporary.particles, temporary.summary["n_particles"]
    assert n == 16 * 12 and len(p) == n
    assert p.positions.shape == p.velocities.shape == (n, 2)
    assert p.packing_fraction.shape == p.mass.shape == (n,)
    assert p.time_s == pytest.approx(temporary.summary["t_end_s"])
    scene = hg.load_scene("one-sided", TINY)
    materials = temporary.summary["materials"]
    lattice_mass = n * scene.physics["initial_packing"] * materials["density_kgm3"] * scene.spacing_m**2 * scene.depth_m
    assert p.mass.sum() == pytest.approx(lattice_mass, rel=1e-12)
    assert 0.45 < np.median(p.packing_fraction) < 0.7 and np.all(p.positions[:, 1] > 0)
    np.testing.assert_array_equal(kept.particles.positions, p.positions)


def test_scene_object_with_overrides():
    scene = hg.load_scene("one-sided", TINY)
    result = hg.collapse(scene, overrides={"sph.t_end_s": 0.01})
    assert (
        result.summary["t_end_s"] == pytest.approx(0.01) and result.summary["scene_values"]["sph"]["spacing_m"] == 0.005
    )


def test_report_takes_results_and_folders(runs, tmp_path):
    cli, _, temporary = runs
    path = hg.report([temporary, cli], out=tmp_path / "report")
    assert path.name == "report.html" and path.is_file()
    assert (tmp_path / "report" / "runs" / "1-sph-one-sided" / "profiles.csv").is_file()


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda: hg.collapse(scene=42),
            r"scene: expected a built-in scene name \(one-sided, two-sided\), .* got 42 \(int\)",
        ),
        (lambda: hg.collapse(scene="one-sidd"), r"scene 'one-sidd': not a built-in scene \(one-sided, two-sided\)"),
        (lambda: hg.collapse(overrides=["sph.t_end_s=0.1"]), r"overrides: expected a dict"),
        (lambda: hg.collapse(overrides={"sph.t_end": 0.1}), r"--set sph.t_end: unknown key"),
        (lambda: hg.collapse(overrides={"sph.t_end_s": -1.0}), r"sph.t_end_s"),
        (lambda: hg.collapse(law=3), r"law: expected a law JSON path"),
        (lambda: hg.collapse(materials=3), r"materials: expected a materials TOML path"),
        (lambda: hg.collapse(overrides=TINY, resume=True), r"resume: needs out"),
        (lambda: hg.crosscheck(engine="lamps"), r"engine 'lamps': unknown; engines: lammps, liggghts"),
        (lambda: hg.crosscheck(ranks=0), r"ranks: expected a whole number >= 1, got 0"),
        (lambda: hg.calibrate(preset="fast"), r"--preset 'fast': allowed"),
        (lambda: hg.calibrate(packings=("remove9",)), r"--packing remove9: allowed values"),
        (lambda: hg.calibrate(jobs=0), r"jobs: expected a whole number >= 1"),
        (lambda: hg.report(42), r"runs: expected run folders or CollapseResults"),
        (lambda: hg.run(engine="lamps"), r"engine 'lamps': unknown"),
        (lambda: hg.run(scene="one-sidd"), r"scene 'one-sidd': not a built-in scene"),
    ],
)
def test_bad_arguments_raise_one_line_input_errors(call, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing is written where the tests run
    with pytest.raises(hg.InputError, match=message) as info:
        call()
    assert "\n" not in str(info.value)


def test_packaged_default_law_loads():
    law = hg.Law.load()
    lo, hi = law.valid_density_range
    assert 0 < lo <= hi
    a = law.coefficients([1e-3], [1e-3], [0.5 * (lo + hi)])
    assert a.shape == (1, 6) and np.all(np.isfinite(a))


def test_verbs_stay_callable_when_every_subpackage_is_imported():
    import inspect

    import hybridgran.column.output  # a subpackage named like a verb would rebind hg.<verb> on import
    import hybridgran.reporting

    assert callable(hg.collapse) and callable(hg.report) and hg.collapse is hybridgran.api.collapse
    assert hybridgran.reporting.build_report.__module__ == "hybridgran.reporting.html"
    assert "overrides" in inspect.signature(hg.collapse).parameters
    assert hg.InstabilityError is hybridgran.errors.InstabilityError and issubclass(hg.EngineError, hg.HybridgranError)


def test_import_is_light():
    code = (
        "import sys, hybridgran; heavy = [m for m in ('numba', 'lammps', 'matplotlib') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_crosscheck_and_calibrate_pass_their_arguments_and_read_the_folder(runs, tmp_path, monkeypatch):
    """The engines' runs are tested in test_crosscheck.py and test_calibrate.py; this checks the wiring."""
    import shutil

    import hybridgran.dem.calibration
    import hybridgran.dem.collapse
    from hybridgran.constitutive.lawfile import default_law_path
    from hybridgran.io.files import write_csv, write_json

    cli = runs[0]
    calls = []

    def fake_crosscheck(engine, scene, preset, overrides, out_dir, materials=None, nprocs=1, overwrite=False):
        calls.append((engine, scene, preset, overrides, nprocs))
        shutil.copytree(cli, out_dir)

    def fake_calibrate(preset, packings, out_dir, materials=None, seed=0, jobs=1, nprocs=1, progress=False):
        calls.append((preset, packings, seed, jobs, nprocs))
        out_dir.mkdir()
        shutil.copy(default_law_path(), out_dir / "law.json")
        write_csv(out_dir / "states.csv", {"time_s": [0.0, 1.0], "stage": ["compression", "shear"]})
        summary = {"law": str(out_dir / "law.json")}
        write_json(out_dir / "summary.json", summary)
        return summary

    monkeypatch.setattr(hybridgran.dem.collapse, "run_crosscheck", fake_crosscheck)
    monkeypatch.setattr(hybridgran.dem.calibration, "calibrate", fake_calibrate)
    dem = hg.crosscheck("liggghts", "two-sided", "full", {"dem.t_end_s": 0.5}, tmp_path / "dem", ranks=2)
    assert calls[-1] == ("liggghts", "two-sided", "full", {"dem.t_end_s": 0.5}, 2)
    assert dem.path == tmp_path / "dem" and dem.particles is None and dem.summary["n_particles"] == 192
    cal = hg.calibrate("paper", "settled,remove7", tmp_path / "cal", seed=7, jobs=1, ranks=2)
    assert calls[-1] == ("paper", ("settled", "remove7"), 7, 1, 2)
    assert isinstance(cal.law, hg.Law) and list(cal.states["stage"]) == ["compression", "shear"]
    np.testing.assert_array_equal(cal.states["time_s"], [0.0, 1.0])
