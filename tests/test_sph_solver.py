"""Physics of the SPH solver on small beds: rest, hydrostatic and Janssen stress, mass, blow-up
detection, the collapse itself, two-sided symmetry (checkpoint/resume: test_checkpoint.py)."""

import json

import numpy as np
import pytest
from lawforms import forms_at_rest, law_for

from hybridgran.column.output import STRAIN_NAMES, STRESS_NAMES
from hybridgran.config.scene import LAW_FORMS, load_scene
from hybridgran.errors import InstabilityError
from hybridgran.io.files import read_csv
from hybridgran.sph.kernels import equations2d as eq
from hybridgran.sph.run import Run, run_collapse

SMALL_BED = {
    "physics.dimension": 2,
    "column.width_m": 0.05,
    "column.height_m": 0.04,
    "sph.spacing_m": 0.0025,
    "walls.remove": [],
    "physics.settle_time_s": 0.06,
    "sph.t_end_s": 0.03,
    "output.vtu": False,
    "output.figures": False,
}


def settled(drag, form="elastoplastic"):
    scene = load_scene("one-sided", {**SMALL_BED, "physics.side_wall_friction": drag, "law.form": form})
    run = Run(scene, law=law_for(form), progress=False)
    run.settle()
    return run


def interior(run, margin=3):
    p, s = run.p, run.setup.spacing
    x, z = p.pos[: p.nf, 0], p.pos[: p.nf, 1]
    top = z.max() + 0.5 * s
    width = run.scene.lattice[0] * s
    sel = (x > margin * s) & (x < width - margin * s) & (z > margin * s) & (z < top - margin * s)
    return sel, z, top


@pytest.fixture(scope="module", params=forms_at_rest())
def bed(request):
    return settled(False, request.param)


def test_vertical_stress_is_the_weight_above(bed):
    """Without side-wall friction sigma_zz = rho g (H - z) within 15 % in the interior (3 spacings
    from every boundary), and the floor carries the bed's weight: the bottom row's sigma_zz plus the
    half row below its centres, summed over the width, is the weight to 2 %."""
    sel, z, top = interior(bed)
    p = bed.p
    ref = p.rho[: p.nf].mean() * bed.setup.gravity * (top - z)
    err = np.abs(p.sig_s[: p.nf, 2] - ref)[sel] / ref[sel]
    assert sel.sum() > 50 and err.max() < 0.15
    assert np.mean(err) < 0.05
    s = bed.setup.spacing
    base = z < s
    basal = (p.sig_s[: p.nf, 2][base] + p.rho[: p.nf][base] * bed.setup.gravity * 0.5 * s).sum() * s
    assert basal == pytest.approx(p.mass[: p.nf].sum() * bed.setup.gravity, rel=0.02)


def test_bed_stays_at_rest_and_conserves_mass(bed):
    p = bed.p
    mass0 = p.mass[: p.nf].sum()
    z_before = p.pos[: p.nf, 1].copy()
    ids_before = p.ids.copy()
    bed.collapse()  # walls.remove = []: nothing is removed, 0.03 s
    p = bed.p
    assert p.mass[: p.nf].sum() == mass0
    assert np.abs(p.vel[: p.nf]).max() < 1e-3  # m/s; free fall over 0.03 s would be 0.3 m/s
    dz = p.pos[: p.nf, 1][np.argsort(p.ids)] - z_before[np.argsort(ids_before)]
    assert np.abs(dz).max() < 0.01 * bed.setup.spacing
    # continuity density agrees with the summation density in the interior
    nl = bed.stepper.nl.build(p.pos, p.nf)  # every row (the stepper's table leaves sleepers out)
    summ = eq.summation_density_2d(p.pos, p.mass, p.nf, nl.nbr, nl.nnb, bed.setup.h)
    sel, _, _ = interior(bed)
    np.testing.assert_allclose(p.rho[: p.nf][sel], summ[sel], rtol=0.02)


@pytest.mark.parametrize("form", LAW_FORMS)
def test_side_wall_friction_gives_janssen_screening(form):
    """With the front/back-wall drag the settled bed's vertical stress saturates as in a silo:
    sigma_zz = rho g lam (1 - exp(-(H - z)/lam)), lam = W / (2 mu_w K), K = sigma_yy/sigma_zz
    (the bed starts in that state; the test checks that the drag holds it)."""
    run = settled(True, form)
    sel, z, top = interior(run, margin=2)
    p = run.p
    szz = p.sig_s[: p.nf, 2]
    k = np.median(p.sig_s[: p.nf, 1][sel] / szz[sel])
    lam = run.scene.depth_m / (2 * run.setup.mu_wall * k)
    ref = p.rho[: p.nf].mean() * run.setup.gravity * lam * (1 - np.exp(-(top - z) / lam))
    deep = sel & (top - z > 2 * lam)
    assert deep.sum() > 20
    assert np.median(szz[deep] / ref[deep]) == pytest.approx(1.0, abs=0.25)
    assert szz[deep].max() < 0.5 * p.rho[: p.nf].mean() * run.setup.gravity * (top - z[deep]).max()


# The collapse tests check the in-plane mechanics, so the front/back-wall drag (whose effect
# depends on the law's small-strain friction) is off; test_side_wall_friction... covers the drag.
COARSE = {
    "physics.dimension": 2,
    "sph.spacing_m": 0.004,
    "sph.t_end_s": 0.6,
    "sph.checkpoint_every": 7,
    "physics.side_wall_friction": False,
}


@pytest.fixture(scope="module")
def one_sided(tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    return run_collapse(load_scene("one-sided", COARSE), out_dir=out, progress=False), out


def test_coarse_collapse_ends_lower_and_wider(one_sided):
    s, out = one_sided
    h0, l0 = s["initial_height_m"], s["initial_width_m"]
    assert s["engine"] == "sph" and s["n_particles"] == 20 * 15
    assert s["runout_m"] > 1.15 * l0
    assert s["final_height_m"] <= h0 + 0.5 * 0.004
    prof = read_csv(out / "profiles.csv")
    last = prof["time_s"] == prof["time_s"].max()
    first = prof["time_s"] == 0.0
    assert prof["height_m"][last][-5:].max() < h0  # the final heap is lower far out ...
    x_last = prof["x_m"][last][prof["height_m"][last] > 0.02 * h0].max()
    x_first = prof["x_m"][first][prof["height_m"][first] > 0.02 * h0].max()
    assert x_last > x_first + 0.01  # ... and wider
    assert 10 < s["angle_of_repose_deg"] < 60


def test_collapse_outputs(one_sided):
    import meshio

    s, out = one_sided
    for key in (
        "engine",
        "scene",
        "n_particles",
        "n_steps",
        "t_end_s",
        "wall_time_s",
        "initial_width_m",
        "initial_height_m",
        "runout_m",
        "final_height_m",
        "angle_of_repose_deg",
        "at_rest",
        "particle_steps_per_s",
        "dt_factor",
        "law",
        "materials",
        "resolution",
    ):
        assert key in s
    text = (out / "summary.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    frames = sorted((out / "frames").glob("*.vtu"))
    assert len(frames) >= 3 and (out / "collapse.pvd").is_file()
    mesh = meshio.read(frames[-1])
    assert mesh.points.shape == (300, 3)
    assert mesh.point_data["velocity_mps"].shape == (300, 3)
    for name in (*STRESS_NAMES, *STRAIN_NAMES):
        assert mesh.point_data[name].shape == (300,) and np.all(np.isfinite(mesh.point_data[name]))
    # compressive positive: the settled bed's vertical stress is positive in the bulk
    assert np.median(mesh.point_data["stress_zz_Pa"]) > 0
    assert 0.45 < np.median(mesh.point_data["packing_fraction"]) < 0.65
    # ids follow the particles: between frames no particle moves farther than the free-fall speed
    # from the column's height allows (energy conservation bounds every speed by sqrt(2 g H0))
    meshes = [meshio.read(f) for f in frames]
    u_max = np.sqrt(2 * 9.81 * s["initial_height_m"])
    for a, b in zip(meshes, meshes[1:]):
        assert np.array_equal(np.sort(a.point_data["id"]), np.arange(300))
        pa, pb = (m.points[np.argsort(m.point_data["id"])] for m in (a, b))
        dt = b.field_data["TimeValue"][0] - a.field_data["TimeValue"][0]
        assert np.max(np.linalg.norm(pb - pa, axis=1)) <= u_max * dt + 1e-9
    assert (out / "packing_maps.png").stat().st_size > 1000 and (out / "profiles.png").is_file()
    energy = read_csv(out / "energy.csv")
    assert len(energy["time_s"]) == s["n_frames"] and energy["released_potential_energy_J"][0] == 0.0
    later = energy["time_s"] >= 0.05
    released = energy["released_potential_energy_J"][later]
    assert released.min() > 0.0
    # a dissipative collapse: its kinetic energy never exceeds the potential energy it has released
    assert np.all(energy["kinetic_energy_J"][later] <= released)


def test_two_sided_collapse_is_symmetric(tmp_path):
    from hybridgran.column.output import half_profiles
    from hybridgran.io.files import read_json

    sc = load_scene(
        "two-sided",
        {
            "physics.dimension": 2,
            "sph.spacing_m": 0.005,
            "sph.t_end_s": 0.3,
            "output.figures": False,
            "physics.side_wall_friction": False,
        },
    )
    s = run_collapse(sc, out_dir=tmp_path, progress=False)
    assert s["kind"] == "two-sided" and s["initial_width_m"] == pytest.approx(0.04)
    assert s["runout_m"] > 1.2 * s["initial_width_m"]  # it did spread
    assert abs(s["runout_minus_m"] - s["runout_plus_m"]) <= 0.005 + 1e-12
    assert s["symmetry_max_height_difference_m"] <= 0.2 * s["initial_height_m"]
    import meshio

    g = s["geometry"]
    from hybridgran.column.geometry import CollapseGeometry

    geom = CollapseGeometry(**g)
    for frame in sorted((tmp_path / "frames").glob("*.vtu"))[::5]:
        pts = meshio.read(frame).points
        _, hm, hp = half_profiles(geom, pts, 0.0025, 0.2)
        assert np.mean(np.abs(hm - hp)) < 0.05 * s["initial_height_m"]
    assert read_json(tmp_path / "summary.json")["status"] == "ok"


def test_blow_up_is_detected_and_diagnosed(tmp_path):
    sc = load_scene(
        "one-sided", {"physics.dimension": 2, "sph.spacing_m": 0.005, "sph.dt_factor": 40.0, "output.figures": False}
    )
    with pytest.raises(InstabilityError, match=r"step \d+, t = .* particle"):
        run_collapse(sc, out_dir=tmp_path, progress=False)
    text = (tmp_path / "summary.json").read_text()
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert data["status"] == "unstable" and "dt_factor" in data["diagnosis"]


def test_particles_clumping_onto_each_other_is_diagnosed():
    """A clump (here three quarters of the bed moved into a tenth of a spacing) fills rows far past any
    granular packing: the next check names it, the particle and the step, rather than letting
    every step cost the square of the clump."""
    run = Run(load_scene("one-sided", SMALL_BED), progress=False)
    run.settle()
    p, st = run.p, run.stepper
    st.check(p, 1, 0.0, 1e-5)  # the settled bed passes
    k = 3 * p.nf // 4
    p.pos[:k] = p.pos[0] + 0.1 * run.setup.spacing * np.random.default_rng(0).random((k, 2))
    st.neighbours(p, force=True)
    with pytest.raises(
        InstabilityError, match=r"step 2, t = 0\.001 s.*particles clumping: particle \d+ .* has \d+ neighbours"
    ):
        st.check(p, 2, 1e-3, 1e-5)


def test_initial_disorder_is_seeded_and_bounded():
    from hybridgran.sph.state import initial_particles, make_setup

    def bed(seed):
        sc = load_scene("one-sided", {**SMALL_BED, "sph.initial_disorder": 0.3, "sph.seed": seed})
        setup = make_setup(sc)
        return initial_particles(setup), setup

    (a, setup), (b, _), (c, _) = bed(5), bed(5), bed(6)
    lattice = initial_particles(make_setup(load_scene("one-sided", SMALL_BED)))
    np.testing.assert_array_equal(a.pos, b.pos)
    assert not np.array_equal(a.pos[: a.nf], c.pos[: c.nf])
    shift = np.abs(a.pos[: a.nf] - lattice.pos[: a.nf])
    assert 0.1 * setup.spacing < shift.max() <= 0.15 * setup.spacing + 1e-12
    np.testing.assert_array_equal(a.pos[a.nf :], lattice.pos[a.nf :])  # walls untouched


SLOPE_BED = {**SMALL_BED, "column.height_m": 0.02, "physics.side_wall_friction": False}


def _tilted_bed(theta_deg, t_s=0.25):
    """A settled bed in its closed box with gravity then tilted by theta in the x-z plane (an
    inclined box): (largest down-slope displacement in spacings, kinetic energy at the end over its
    peak, the run)."""
    run = Run(load_scene("one-sided", SLOPE_BED), progress=False)
    run.settle()
    p, st, g = run.p, run.stepper, run.setup.gravity
    x0 = p.pos[: p.nf, 0][np.argsort(p.ids)]
    gravity = (g * np.sin(np.radians(theta_deg)), -g * np.cos(np.radians(theta_deg)))
    t, ke = 0.0, []
    while t < t_s:
        dt = st.time_step(p)
        p = st.step(p, dt, gravity=gravity)
        t += dt
        ke.append(0.5 * float((p.mass[: p.nf] * (p.vel[: p.nf] ** 2).sum(1)).sum()))
    run.p = p
    dx = (p.pos[: p.nf, 0][np.argsort(p.ids)] - x0) / run.setup.spacing
    return dx.max(), ke[-1] / max(ke), run


def test_a_slope_below_the_laws_friction_angle_stands_and_one_above_it_flows():
    """Infinite-slope stability of a cohesionless material: a free surface inclined at theta to the
    horizontal stands while tan(theta) is below the friction it can mobilise. The strongest the law
    gets in simple shear is mu_max = max_e F4(e, rho) (the Drucker-Prager cone sqrt(J2) <= sqrt(3)
    mu P_eq, equal normal stresses), i.e. theta_max = atan(sqrt(3) mu_max) (about 35 deg for the
    embedded law). Tilting gravity tilts the bed's surface: at 20 deg the bed only strains
    elastically and comes to rest (no particle moves a quarter of a spacing); at 50 deg, past
    theta_max, its surface flows down to the lower wall (more than a spacing)."""
    from hybridgran.constitutive.kernels import law_mobilised_friction

    low_dx, low_ke, run = _tilted_bed(20.0)
    la = run.setup.law.arrays
    rho = float(np.median(run.p.rho[: run.p.nf]))
    mu_max = max(law_mobilised_friction(la, e, rho) for e in np.geomspace(la.e_min_shear, la.e_max_shear, 200))
    theta_max = np.degrees(np.arctan(np.sqrt(3.0) * mu_max))
    assert 20.0 < theta_max < 50.0
    assert low_dx < 0.25 and low_ke < 1e-2
    high_dx, _, _ = _tilted_bed(50.0)
    assert high_dx > 1.0


@pytest.mark.slow
def test_a_run_that_compiles_the_kernels_equals_one_that_loads_them(tmp_path):
    """The same scene run in a process that compiles the kernels (an empty Numba cache) and in one
    that loads them from that cache gives bit-identical profiles (a per-entry ``w3(r, h)`` once
    made the two differ by an ulp, and the deposits by round-off chaos)."""
    import os
    import subprocess
    import sys

    script = (
        "from hybridgran.config.scene import load_scene\nfrom hybridgran.sph.run import run_collapse\n"
        "import sys\nrun_collapse(load_scene('one-sided', {'column.width_m': 0.02, 'column.height_m': 0.015, "
        "'domain.length_m': 0.08, 'physics.settle_time_s': 0.03, 'sph.t_end_s': 0.1, 'output.vtu': False, "
        "'output.figures': False}), out_dir=sys.argv[1], progress=False)\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    for run in ("compiled", "cached"):
        subprocess.run([sys.executable, "-c", script, str(tmp_path / run)], env=env, check=True, timeout=600)
    compiled, cached = ((tmp_path / run / "profiles.csv").read_bytes() for run in ("compiled", "cached"))
    assert compiled == cached
