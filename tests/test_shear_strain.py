"""The shear cell's strain from the deck (strain.txt, exact to the DEM step) against the imposed plate
motion, the dumps' own displacement profile, and a halved dump interval."""

from dataclasses import replace

import numpy as np
import pytest

from hybridgran import engines
from hybridgran.dem.shearcell import PRESETS, ShearCase, deck_strains, run_case, settle_bed
from hybridgran.errors import InputError
from hybridgran.io.dumps import iter_frames

STRAIN_TXT = "# step exx eyy ezz gxy gyz gzx\n4000 0 0 0 0 0 0\n4100 0 0 1e-3 0 0 -2e-3\n"


def test_deck_strains_are_taken_at_the_dumped_steps_from_the_first(tmp_path):
    path = tmp_path / "strain.txt"
    # a run boundary writes a step twice; a later stage appends its own title line
    later = "4100 0 0 1e-3 0 0 -2e-3\n# step exx eyy ezz gxy gyz gzx\n4300 0 0 4e-3 0 1e-4 -8e-3\n"
    path.write_text(STRAIN_TXT + later)
    strain = deck_strains(path, np.array([4100, 4300]))
    np.testing.assert_allclose(strain, [[0, 0, 0, 0, 0, 0], [0, 0, 3e-3, 0, 1e-4, -6e-3]], atol=1e-15)
    with pytest.raises(InputError, match=r"no strain at the dumped timesteps \[4200\]"):
        deck_strains(path, np.array([4100, 4200]))


# A few hundred grains, a short shear: 500 grains in a 6 x 6 d box give a gap of ~8.5 d.
SMALL = replace(PRESETS["quick"], natoms=500, nx=6, ny=6, gamma=0.1, nstates=20, tcomp_s=0.005)
SHEAR = ShearCase("settled", 500.0, "shear", 0.01, 1e-3, SMALL.gamma, True)


def _frames(run):
    return {
        f.timestep: {k: np.asarray(v) for k, v in f.columns.items()}
        for f in iter_frames(run / "atoms.dump", "atoms", {})
    }


def _displacement(frames, step0, step, axis, ids, box_length=None):
    """Mean displacement of atoms ``ids`` between two frames (minimum image when box_length is given)."""

    def at(cols):
        order = np.argsort(cols["id"])
        return cols[axis][order][np.searchsorted(cols["id"][order], ids)]

    d = at(frames[step]) - at(frames[step0])
    if box_length is not None:
        d -= box_length * np.round(d / box_length)
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same packing sheared three times: a cell spanning the gap at two dump intervals, and the
    preset's 4 d cell."""
    from hybridgran.config.materials import load_materials

    materials = load_materials()
    base = tmp_path_factory.mktemp("strain")
    settle_bed(SMALL, materials, "settled", 12345, base / "settle")
    settled = base / "settle" / "settled.data"
    # the bed's top after settling fixes the gap (the deck cuts 2 d plates): the spanning cell is 0.05 d shorter
    with open(settled) as f:
        text = f.read().split("Atoms")[1].split("Velocities")[0]
    ztop = np.loadtxt(text.strip().splitlines())[:, 6].max()
    span_d = (ztop - 4 * materials.diameter_m) / materials.diameter_m - 0.05
    out = {}
    for name, cfg in (
        ("span", replace(SMALL, cell_height_d=span_d)),
        ("span_fine", replace(SMALL, cell_height_d=span_d, nstates=2 * SMALL.nstates)),
        ("cell", SMALL),
    ):
        run_case(cfg, SHEAR, materials, 12346, settled, base / name)
        out[name] = base / name
    return out


def _states(run):
    geometry = engines.read_status(run / "geometry.txt")
    frames = _frames(run)
    steps = np.array(sorted(frames))
    return geometry, frames, steps, deck_strains(run / "strain.txt", steps)


@pytest.mark.lammps
@pytest.mark.slow
def test_a_cell_spanning_the_gap_shears_with_the_plate(runs):
    """gzx = -(plate x displacement) / gap over the loading stage, compressive positive.

    The rough walls hold their adjacent grains, so only a cell whose faces sit at the plates sees the
    imposed shear; 5 %: the slabs' mobile halves (centres within d/2 of a plate) lag the plate by ~2 %
    of its displacement (the measured profile). (Its ezz is ~6 % below the plate's z displacement over
    the gap: the looser wall layers compress more; the 4 d cell's ezz is checked against the profile.)"""
    geometry, frames, steps, strain = _states(runs["span"])
    compressed = steps[steps < geometry["loading"]][-1]
    sheared = steps[steps < geometry["unloading"]][-1]
    k0, k = (np.flatnonzero(steps == s)[0] for s in (compressed, sheared))
    plate_x = SHEAR.velocity_mps * (sheared - geometry["loading"]) * geometry["dt"]
    np.testing.assert_allclose(strain[k, 5] - strain[k0, 5], -plate_x / geometry["gap"], rtol=0.05)
    np.testing.assert_allclose(strain[:, [0, 1, 3]], 0.0, atol=1e-12)  # the cell spans the periodic x and y


@pytest.mark.lammps
@pytest.mark.slow
def test_the_strain_does_not_depend_on_the_dump_interval(runs):
    """Halving the dump interval leaves the deck's strain (from the start of compression) unchanged at
    the steps both runs write: it is a function of the DEM step alone, the runs differing only by
    round-off (~1e-11 here). 0.1 % of the state's ezz, below the 1 % a sampling error would give.
    (A state's strain from state 0 still moves with state 0, which the dump interval places.)"""
    coarse, fine = (np.loadtxt(runs[name] / "strain.txt", ndmin=2) for name in ("span", "span_fine"))
    assert len(fine) > 1.5 * len(coarse)
    by_step = {int(row[0]): row[1:] for row in fine}
    common = [row for row in coarse if int(row[0]) in by_step]
    assert common
    for row in common:
        np.testing.assert_allclose(by_step[int(row[0])], row[1:], rtol=0, atol=1e-3 * abs(row[3]))


def _profile_slope(frames, step0, step, axis, geometry):
    """Slope and max line-fit residual of the mean ``axis`` displacement (by id, step0 -> step) of the
    grains in four slices across the cell (positions at step0)."""
    c = frames[step0]
    edges = np.linspace(geometry["czlo"], geometry["czhi"], 5)
    centres = 0.5 * (edges[:-1] + edges[1:])
    box = geometry["Lx"] if axis == "x" else None
    means = [
        _displacement(frames, step0, step, axis, np.sort(c["id"][(c["z"] >= lo) & (c["z"] < hi)]), box).mean()
        for lo, hi in zip(edges[:-1], edges[1:])
    ]
    slope, intercept = np.polyfit(centres, means, 1)
    return slope, np.max(np.abs(np.array(means) - slope * centres - intercept))


@pytest.mark.lammps
@pytest.mark.slow
def test_the_4d_cell_strain_is_the_slope_of_the_displacement_profile(runs):
    """The preset's cell (4 d, centred) against the dumps. Shear: gzx over loading is minus the slope of
    the mean x displacement of the grains in 1 d slices across the cell; the line's residual (< 5 % of
    the change across the cell) checks that the cell lies in the linear part of the shear profile; 5 %:
    the slices are samples of ~40 grains each. Compression is not linear across the cell (the plates'
    neighbour layers compress more), so ezz is checked against its definition instead: the mean z
    displacements of the face grains (by id, from the dumps), lower minus upper, over the cell height."""
    geometry, frames, steps, strain = _states(runs["cell"])
    height = geometry["czhi"] - geometry["czlo"]
    compressed = steps[steps < geometry["loading"]][-1]
    sheared = steps[steps < geometry["unloading"]][-1]
    k0, k1, k = (np.flatnonzero(steps == s)[0] for s in (steps[0], compressed, sheared))
    slope, residual = _profile_slope(frames, compressed, sheared, "x", geometry)
    assert residual < 0.05 * abs(slope) * height
    np.testing.assert_allclose(strain[k, 5] - strain[k1, 5], -slope, rtol=0.05)
    first, half = frames[steps[0]], 0.5 * geometry["facew"]
    faces = [np.sort(first["id"][np.abs(first["z"] - z) <= half]) for z in (geometry["czlo"], geometry["czhi"])]
    lower, upper = (_displacement(frames, steps[0], compressed, "z", ids).mean() for ids in faces)
    np.testing.assert_allclose(strain[k1, 2] - strain[k0, 2], (lower - upper) / height, rtol=1e-3)
