"""DEM collapse cross-check: input checks (no engine), the deck/Python contract, the coarse-graining,
and one quick collapse per engine on a small scene (the paper bed at half scale, 1.5 mm grains, about
1,750 grains; ~1-2 min per engine on 2 cores) whose outputs several tests share.

Engine tests carry ``@pytest.mark.lammps`` / ``@pytest.mark.liggghts``: tests/conftest.py skips them
with the reason when the engine is absent, and fails them when CI is set. The quick collapses are in
the slow tier (``-m slow``).
"""

import math
import re

import numpy as np
import pytest

from hybridgran import engines
from hybridgran.cli import crosscheck as crosscheck_cli
from hybridgran.config.materials import load_materials
from hybridgran.dem import collapse as crosscheck
from hybridgran.dem.packing import packing_grid
from hybridgran.engines.liggghts import prime_seeds
from hybridgran.errors import EngineError, InputError
from hybridgran.io.files import read_csv, read_json
from hybridgran.io.runfolder import SUMMARY_SCHEMA

# The quick preset of the one-sided scene: the paper bed at half scale, a 40 mm x 29.5 mm column
# (a = 0.74) in the 5 mm channel, 1.5 mm grains: ~1,750 grains, 20 grains high, 3.3 across the depth.
D_SMALL = crosscheck.QUICK_GRAIN_DIAMETER_M
SMALL = {"output.vtu": False}

# Engine agreement on SMALL. Measured here (seeds 11, 12): LAMMPS runout 76.5 mm, angle 33.1 deg;
# LIGGGHTS 72-75 mm, 32.7-32.8 deg: one engine's seed-to-seed scatter is ~3 mm (0.08 L0) and ~1 deg.
# With 2 mm grains (2.5 across the depth) the scatter was +-3-8 deg, and a column sometimes jammed
# between the front and back walls, so the test uses 1.5 mm. The engines share the elastic, damping
# and friction laws and differ in the rolling spring and the twisting model
# (hybridgran/engines/liggghts.py); the bounds are about 3 x the scatter seen.
ANGLE_TOLERANCE_DEG = 5.0
RUNOUT_TOLERANCE_L0 = 0.2


# ---- no engine needed ---------------------------------------------------------------------------
def test_unknown_engine_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match=r"engine 'yade'.*lammps, liggghts"):
        crosscheck.run_crosscheck("yade", "one-sided", "quick", out_dir=tmp_path)


def test_grain_larger_than_depth_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match=r"not smaller than the\s+depth 0.005 m"):
        crosscheck.run_crosscheck("lammps", "one-sided", "quick", {"dem.grain_diameter_m": 5e-3}, out_dir=tmp_path)


def test_periodic_depth_needs_two_grains(tmp_path):
    with pytest.raises(InputError, match="periodic depth"):
        crosscheck.run_crosscheck(
            "liggghts",
            "one-sided",
            "quick",
            ["dem.depth_treatment=periodic", "dem.grain_diameter_m=3e-3"],
            out_dir=tmp_path,
        )


def test_column_of_few_grains_and_too_many_grains_are_refused(tmp_path):
    with pytest.raises(InputError, match="less than four grains"):
        crosscheck.run_crosscheck("lammps", "one-sided", "quick", {"column.height_m": 0.005}, out_dir=tmp_path)
    with pytest.raises(InputError, match="grains of 5e-05 m; must be <="):
        crosscheck.run_crosscheck("lammps", "one-sided", "quick", {"dem.grain_diameter_m": 5e-5}, out_dir=tmp_path)


def test_unknown_preset_and_unknown_key(tmp_path):
    with pytest.raises(InputError, match="preset 'huge'"):
        crosscheck.run_crosscheck("lammps", "one-sided", "huge", out_dir=tmp_path)
    with pytest.raises(InputError, match="dem.grain_size"):
        crosscheck.run_crosscheck("lammps", "one-sided", "quick", ["dem.grain_size=1e-3"], out_dir=tmp_path)


def test_missing_liggghts_is_a_clear_error(tmp_path, monkeypatch):
    liggghts = engines.get("liggghts")
    monkeypatch.setattr(liggghts, "executable", lambda: None)
    with pytest.raises(EngineError, match="LIGGGHTS executable 'liggghts' not found.*apt-get install liggghts"):
        crosscheck.run_crosscheck("liggghts", "one-sided", "quick", SMALL, out_dir=tmp_path)
    with pytest.raises(EngineError, match="not found"):
        liggghts.run(engines.deck_path(liggghts.deck_name), {}, tmp_path)


def _parser():
    import argparse

    parser = argparse.ArgumentParser(prog="hybridgran")
    crosscheck_cli.add_cli(parser.add_subparsers(dest="command"))
    return parser


def test_cli_rejects_unknown_engine_and_parses_overrides(capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(["crosscheck", "--engine", "yade", "--out", "x"])
    assert exc.value.code == 2
    assert "invalid choice: 'yade'" in capsys.readouterr().err
    args = _parser().parse_args(
        [
            "crosscheck",
            "--engine",
            "liggghts",
            "--scene",
            "two-sided",
            "--set",
            "dem.seed=7",
            "column.width_m=0.03",
            "--set",
            "dem.t_end_s=1",
            "--np",
            "2",
            "--out",
            "x",
        ]
    )
    assert args.set == ["dem.seed=7", "column.width_m=0.03", "dem.t_end_s=1"] and args.np == 2
    assert args.preset == "quick" and args.func is crosscheck_cli.handler


def test_cli_reports_a_bad_scene_as_one_line(tmp_path, capsys):
    args = _parser().parse_args(
        ["crosscheck", "--engine", "lammps", "--set", "dem.grain_diameter_m=6e-3", "--out", str(tmp_path)]
    )
    with pytest.raises(InputError, match="not smaller than the"):
        args.func(args)


@pytest.mark.parametrize("engine", engines.ENGINES)
def test_every_deck_variable_is_declared_in_the_deck(engine):
    """Python passes only variables the deck declares with a default (so the deck runs on its own)."""
    scene = crosscheck.resolve_scene("two-sided", "quick")
    variables = crosscheck.deck_variables(scene, load_materials(), engine)
    text = engines.deck_path(engines.get(engine).deck_name).read_text()
    declared = set(re.findall(r"^variable\s+(\w+)\s+index\s", text, flags=re.M))
    assert set(variables) <= declared, set(variables) - declared
    assert variables["remove_left"] == 1 and variables["remove_right"] == 1
    lo, hi = float(variables["floor_xlo"]), float(variables["floor_xhi"])
    assert math.isclose(0.5 * (lo + hi), 0.5 * scene.width_m) and math.isclose(hi - lo, scene.floor_length_m)


@pytest.mark.parametrize(
    "removed, expected",
    [
        (["right"], (0.0, 0.2)),  # from the wall that stays, over floor_length
        (["left"], (0.04 - 0.2, 0.04)),
        (["left", "right"], (0.02 - 0.1, 0.02 + 0.1)),  # centred on the column
        ([], (0.0, 0.04)),  # nothing removed: under the column only
    ],
)
def test_floor_span_by_hand(removed, expected):
    from hybridgran.column.geometry import floor_span

    assert floor_span(0.04, 0.2, removed) == pytest.approx(expected)
    assert floor_span(0.04, 0.01, ["right"]) == pytest.approx((0.0, 0.04))  # never shorter than the column


def test_the_dem_floor_is_the_scene_floor():
    s = crosscheck.resolve_scene("one-sided", "quick")
    assert crosscheck.floor_span(s) == pytest.approx((0.0, max(s.floor_length_m, s.width_m)))


def test_time_step_is_a_fraction_of_the_rayleigh_time():
    scene = crosscheck.resolve_scene("one-sided", "quick")
    materials = load_materials()
    dt = crosscheck.time_step(scene, materials)
    assert math.isclose(dt, 0.2 * materials.rayleigh_time_s(1.5e-3))
    assert 1e-5 < dt < 2e-5


def test_presets_scale_the_scene_and_set_the_grain_size():
    quick = crosscheck.resolve_scene("two-sided", "quick")
    full = crosscheck.resolve_scene("two-sided", "full", ["dem.t_end_s=1.5"])
    assert (quick.width_m, quick.height_m, quick.depth_m) == (0.04, 0.0295, 0.005)
    assert quick.floor_length_m == 0.2 and quick.removed_walls == ("left", "right")
    assert quick.dem["grain_diameter_m"] == 1.5e-3
    assert (full.width_m, full.height_m) == (0.08, 0.059) and full.dem["t_end_s"] == 1.5
    assert full.dem["grain_diameter_m"] == crosscheck.FULL_GRAIN_DIAMETER_M
    mine = crosscheck.resolve_scene("one-sided", "quick", {"column.width_m": 0.03, "dem.grain_diameter_m": 1e-3})
    assert (mine.width_m, mine.height_m, mine.dem["grain_diameter_m"]) == (0.03, 0.0295, 1e-3)


def test_prime_seeds_are_distinct_primes_above_10000():
    seeds = prime_seeds(4242, 7)
    assert len(set(seeds)) == 7 and min(seeds) > 10000
    assert all(all(p % k for k in range(2, int(p**0.5) + 1)) for p in seeds)
    assert prime_seeds(4242, 7) == seeds and prime_seeds(4243, 7) != seeds


def test_packing_grid_of_a_cubic_lattice_is_pi_over_6():
    """Spheres of diameter a on a simple cubic lattice of spacing a fill pi/6 of space: the grid
    gives that inside, and the renormalisation at the floor (the grid's edge) keeps the first layer
    within 15 % of it (grain centres stand a radius off the floor, so it cannot be exact there)."""
    a, depth = 1e-3, 5e-3
    ix, iy, iz = np.meshgrid(np.arange(40), np.arange(5), np.arange(20), indexing="ij")
    x, z = (ix.ravel() + 0.5) * a, (iz.ravel() + 0.5) * a
    r = np.full(x.shape, 0.5 * a)
    xc, zc, phi = packing_grid(x, z, r, depth, (0.0, 40 * a), 0.4 * a, a, z_max=30 * a)
    inside = np.ix_((xc > 4 * a) & (xc < 36 * a), (zc > 4 * a) & (zc < 16 * a))
    assert np.allclose(phi[inside], math.pi / 6, rtol=0.01)
    floor = np.ix_((xc > 4 * a) & (xc < 36 * a), zc < a)
    assert np.allclose(phi[floor], math.pi / 6, rtol=0.15)
    assert np.all(phi[:, zc > 22 * a] < 0.01)  # nothing above the bed


def test_engine_runner_stops_the_engine_when_progress_raises(tmp_path):
    """An error in the outputs fed during the run (run_logged's progress) must not leave the engine running."""
    import sys
    import time

    from hybridgran.engines.base import run_logged

    log = tmp_path / "log.fake"
    log.write_text("Step Time\n  100 0.001\n")  # a thermo line: progress is called with step 100
    calls = []

    def progress(step):
        calls.append(step)
        raise EngineError("bad frame")

    start = time.perf_counter()
    with pytest.raises(EngineError, match="bad frame"):
        run_logged([sys.executable, "-c", "import time; time.sleep(60)"], tmp_path, log, progress)
    assert calls == [100] and time.perf_counter() - start < 10.0


# ---- engine runs on the small scene -------------------------------------------------------------
@pytest.fixture(scope="module")
def lammps_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lammps")
    return out, crosscheck.run_crosscheck("lammps", "one-sided", "quick", SMALL, out_dir=out)


@pytest.fixture(scope="module")
def liggghts_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("liggghts")
    return out, crosscheck.run_crosscheck("liggghts", "one-sided", "quick", SMALL, out_dir=out)


def _check_collapse(out, summary, engine):
    for key in tuple(SUMMARY_SCHEMA) + ("grain_diameter_m", "n_particles", "n_scattered", "materials", "versions"):
        assert key in summary, key
    assert summary["engine"] == engine and summary["grain_diameter_m"] == D_SMALL
    # particle count conserved from the levelled bed to the end, in every dump
    n = summary["n_particles"]
    assert 1200 < n < 2500 and summary["n_particles_final"] == n
    dumps = sorted((out / "dem").glob("dump.collapse.*.txt"))
    assert len(dumps) >= 10
    for path in dumps[:: max(1, len(dumps) // 5)]:
        assert int(path.read_text().split("ITEM: NUMBER OF ATOMS\n", 1)[1].split()[0]) == n
    assert summary["settled"] and summary["at_rest"]
    # lower and wider than the column
    h0, l0 = summary["initial_height_m"], summary["initial_width_m"]
    assert abs(h0 - 0.0295) < 2e-3
    assert summary["runout_m"] > 1.3 * l0
    assert summary["final_height_m"] < h0 + 0.5 * summary["grain_diameter_m"]
    prof = read_csv(out / "profiles.csv")
    assert set(prof) == {"time_s", "x_m", "height_m"}
    t_end = prof["time_s"].max()
    first, last = prof["time_s"] == 0.0, prof["time_s"] == t_end
    area0 = np.sum(prof["height_m"][first]) * D_SMALL
    mean_h_end = np.sum(prof["height_m"][last]) * D_SMALL / summary["runout_m"]
    assert mean_h_end < 0.8 * area0 / l0  # the deposit is lower on average than the column
    assert 20.0 < summary["angle_of_repose_deg"] < 45.0
    assert (out / "packing_grid.npz").is_file() and (out / "summary.json").is_file()
    assert read_json(out / "summary.json")["n_particles"] == n
    # the outputs are fed while the engine runs: every collapse dump exactly once, in time order
    # (plus the final state when it is later than the last dump)
    times = np.unique(prof["time_s"])
    assert summary["n_frames"] == len(times) and len(dumps) <= summary["n_frames"] <= len(dumps) + 1
    steps = sorted(int(p.name.split(".")[2]) for p in dumps)
    np.testing.assert_allclose(times[: len(steps)], np.array(steps) * summary["dt_s"], rtol=1e-12)


@pytest.mark.slow
@pytest.mark.lammps
def test_lammps_quick_collapse(lammps_run):
    out, summary = lammps_run
    _check_collapse(out, summary, "lammps")
    assert summary["deck"] == "hybridgran/engines/decks/collapse.in"  # the same on every machine
    model = summary["contact_model"]  # granular_model.in, its inputs as passed and what it derived
    assert model["file"] == "granular_model.in" and model["inputs"]["mur"] == load_materials().rolling_friction
    assert set(model["derived"]) >= {"Fref", "kR", "xgt"}


@pytest.mark.slow
@pytest.mark.liggghts
def test_liggghts_quick_collapse(liggghts_run):
    out, summary = liggghts_run
    _check_collapse(out, summary, "liggghts")
    # the contact model as passed: LIGGGHTS' mapping of granular_model.in with the materials file's values
    model = summary["contact_model"]
    assert model["file"] == "granular_model.liggghts.in"
    assert model["inputs"]["rest"] == load_materials().restitution and model["inputs"]["d"] == D_SMALL


@pytest.mark.slow
@pytest.mark.lammps
@pytest.mark.liggghts
def test_lammps_and_liggghts_agree(lammps_run, liggghts_run):
    """Same scene, materials and grains: final angle within ANGLE_TOLERANCE_DEG and runout within
    RUNOUT_TOLERANCE_L0 * L0 (the bounds and their reason are stated at the top of this file)."""
    (_, a), (_, b) = lammps_run, liggghts_run
    assert abs(a["angle_of_repose_deg"] - b["angle_of_repose_deg"]) <= ANGLE_TOLERANCE_DEG
    assert abs(a["runout_m"] - b["runout_m"]) <= RUNOUT_TOLERANCE_L0 * a["initial_width_m"]
    assert abs(a["n_particles"] - b["n_particles"]) < 0.05 * a["n_particles"]


def _write_atoms_dump(path, step, ids, pos, vel, radius):
    values = np.column_stack([pos, vel, radius])
    rows = [" ".join([str(i), *map(repr, map(float, row)), "1e-6"]) for i, row in zip(ids, values)]
    header = f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(ids)}\nITEM: BOX BOUNDS ff ff ff\n"
    header += "0 0.2\n0 0.005\n0 0.1\nITEM: ATOMS id x y z vx vy vz radius mass\n"
    path.write_text(header + "\n".join(rows) + "\n")


def test_dem_frames_carry_each_grains_id_radius_and_velocity(tmp_path):
    """A dump lists grains in any order (LAMMPS does not sort them): each VTU frame keeps every grain's
    id beside its own position, velocity and radius."""
    import meshio

    from hybridgran.config.materials import load_materials

    scene = crosscheck.resolve_scene("one-sided", "quick")
    d = crosscheck.dem_settings(scene)["grain_diameter_m"]
    ix, iz = np.meshgrid(np.arange(20), np.arange(15), indexing="ij")
    pos = np.column_stack([(ix.ravel() + 0.5) * d, np.full(ix.size, 2.5e-3), (iz.ravel() + 0.5) * d])
    ids = np.arange(1, len(pos) + 1)
    radius = 0.5 * d * (1 + 0.05 * np.sin(ids))
    rng = np.random.default_rng(3)
    run_dir = tmp_path / "dem"
    run_dir.mkdir()
    _write_atoms_dump(run_dir / "dump.settled.txt", 0, ids, pos, np.zeros_like(pos), radius)
    for step in (0, 1000):
        order = rng.permutation(len(ids))
        vel = np.column_stack([ids * 1e-3, np.zeros(len(ids)), -ids * 1e-4])
        moved = pos + step * 1e-8 * vel
        _write_atoms_dump(
            run_dir / f"dump.collapse.{step}.txt", step, ids[order], moved[order], vel[order], radius[order]
        )
    outputs = crosscheck.CollapseOutputs(tmp_path, run_dir, scene, load_materials(), "lammps", 1e-5)
    outputs.poll(finished=True)
    mesh = meshio.read(tmp_path / "frames" / "frame_00001.vtu")
    got = mesh.point_data
    assert got["id"].dtype == np.int64 and sorted(got["id"]) == ids.tolist()
    k = got["id"] - 1  # row of each written grain in the unshuffled arrays
    vel = np.column_stack([ids * 1e-3, np.zeros(len(ids)), -ids * 1e-4])
    np.testing.assert_allclose(mesh.points, pos[k] + 1000 * 1e-8 * vel[k], rtol=1e-15)
    np.testing.assert_array_equal(got["radius_m"], radius[k])
    np.testing.assert_array_equal(got["velocity_mps"], vel[k])
    assert mesh.field_data["TimeValue"][0] == pytest.approx(1000 * 1e-5)
