"""Kernel normalisation and gradient consistency of the SPH discretisation; the neighbour table."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from hybridgran.sph.kernels import equations2d as eq
from hybridgran.sph.kernels.neighbours import NeighbourList
from hybridgran.sph.kernels.smoothing import (
    SUPPORT,
    dw2,
    dw3,
    support_factor,
    w2,
    w3,
    wendland2_gradient_factor,
    wendland3_gradient_factor,
)


@pytest.mark.parametrize("h", [1e-3, 0.37])
def test_wendland_integrates_to_one(h):
    two_d = quad(lambda r: 2 * math.pi * r * w2(r, h), 0, SUPPORT * h, epsabs=0, epsrel=1e-13)[0]
    three_d = quad(lambda r: 4 * math.pi * r * r * w3(r, h), 0, SUPPORT * h, epsabs=0, epsrel=1e-13)[0]
    assert two_d == pytest.approx(1.0, abs=1e-10)
    assert three_d == pytest.approx(1.0, abs=1e-10)


def test_derivative_matches_finite_difference():
    h = 1.3e-3
    for r in np.linspace(0.05, 1.95, 20) * h:
        eps = 1e-9 * h
        assert dw2(r, h) == pytest.approx((w2(r + eps, h) - w2(r - eps, h)) / (2 * eps), rel=1e-5)
        assert dw3(r, h) == pytest.approx((w3(r + eps, h) - w3(r - eps, h)) / (2 * eps), rel=1e-5)
        t = support_factor(r * r, 1.0 / h)  # the branch-free pair loops' form
        assert wendland2_gradient_factor(h) * t**3 * r == pytest.approx(dw2(r, h), rel=1e-12)
        assert wendland3_gradient_factor(h) * t**3 * r == pytest.approx(dw3(r, h), rel=1e-12)
    assert w2(2.0 * h, h) == 0.0 and dw2(2.0 * h, h) == 0.0
    assert support_factor((2.0 * h) ** 2, 1.0 / h) == 0.0 and support_factor((2.5 * h) ** 2, 1.0 / h) == 0.0


def lattice(n, spacing):
    ix, iz = np.meshgrid(np.arange(n), np.arange(n))
    return np.column_stack([(ix.ravel() + 0.5) * spacing, (iz.ravel() + 0.5) * spacing])


# Wendland C2 is not an exact partition of unity on a lattice; the discrete zeroth moment is
# 1 + O(1 %) at hfac 1.3 and converges as the support widens (Dehnen & Aly 2012, fig. 3).
@pytest.mark.parametrize("hfac, tol", [(1.3, 0.012), (1.5, 0.006), (2.0, 0.0015)])
def test_zeroth_moment_on_a_lattice(hfac, tol):
    """sum_j V_j W_ij = 1 within tol in the interior of a square lattice (discrete normalisation)."""
    s = 1e-3
    pos = lattice(21, s)
    h = hfac * s
    r = np.linalg.norm(pos - np.array([10.5 * s, 10.5 * s]), axis=1)
    total = sum(s * s * w2(ri, h) for ri in r)
    assert abs(total - 1.0) < tol


def brute_force(pos, n_moving, r_cut):
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    out = []
    for i in range(len(pos)):
        js = np.nonzero((d[i] < r_cut) & (np.arange(len(pos)) != i))[0]
        if i >= n_moving:
            js = js[js < n_moving]
        out.append(set(js.tolist()))
    return out


def test_neighbour_table_matches_brute_force_and_grows():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 0.02, (400, 2))
    nl = NeighbourList(2.6e-3, 0.4e-3, capacity=4).build(pos, 300)
    assert nl.capacity > 4  # it overflowed and was enlarged, not truncated
    expect = brute_force(pos, 300, nl.r_list)
    for i in range(len(pos)):
        assert set(nl.nbr[i, : nl.nnb[i]].tolist()) == expect[i]
    assert not nl.needs_rebuild(pos, 300)
    # particle 7 past the displacement bound (0.42 mm > the skin): kept exactly while no pair within
    # the support is missing from its row, rebuilt once one is
    row_7 = set(nl.nbr[7, : nl.nnb[7]].tolist())
    moved = pos.copy()
    for step in range(1, 40):
        moved[7] = pos[7] - step * 0.3e-3  # towards the middle of the box
        missing = bool(brute_force(moved, 300, nl.r_support)[7] - row_7)
        assert nl.needs_rebuild(moved, 300) == missing
        if missing:
            break
    assert missing and step > 1


def test_corrected_velocity_gradient_is_exact_for_linear_fields():
    """Bonet-Lok correction: a linear velocity field's gradient is exact everywhere, free surface
    and corners included."""
    s = 1e-3
    pos = lattice(12, s)
    h = 1.3 * s
    n = len(pos)
    a = np.array([[0.7, -1.3], [2.1, 0.4]])
    vel = pos @ a.T + np.array([0.2, -0.1])
    rho = np.full(n, 1500.0)
    mass = rho * s * s
    nl = NeighbourList(SUPPORT * h, 0.2 * h).build(pos, n)
    grad = np.zeros((n, 4))
    eq.velocity_gradient_2d(pos, vel, mass / rho, np.arange(n), nl.nbr, nl.nnb, h, grad)
    np.testing.assert_allclose(grad, np.tile(a.ravel(), (n, 1)), atol=1e-9)


def test_uncorrected_gradient_would_fail_at_the_corner():
    """Control for the test above: without the correction the gradient at a corner particle is far
    off, so that test can fail."""
    s = 1e-3
    pos = lattice(12, s)
    h = 1.3 * s
    ux = pos[:, 0]  # u = (x, 0): du_x/dx = 1
    c = 0
    g = 0.0
    for j in range(1, len(pos)):
        r = np.linalg.norm(pos[c] - pos[j])
        if r < 2 * h:
            g += s * s * (ux[j] - ux[c]) * dw2(r, h) * (pos[c, 0] - pos[j, 0]) / r
    assert abs(g - 1.0) > 0.2


def test_gradient_of_a_filament_falls_back_to_the_uncorrected_sum():
    """A single row of particles has a singular M: the correction is not applied (no blow-up)."""
    s = 1e-3
    h = 1.3 * s
    pos = np.column_stack([(np.arange(10) + 0.5) * s, np.full(10, 0.5 * s)])
    vel = np.column_stack([np.zeros(10), np.linspace(0, 1e-3, 10)])
    rho = np.full(10, 1500.0)
    nl = NeighbourList(SUPPORT * h, 0.2 * h).build(pos, 10)
    grad = np.zeros((10, 4))
    eq.velocity_gradient_2d(pos, vel, np.full(len(rho), s * s), np.arange(10), nl.nbr, nl.nnb, h, grad)
    assert np.all(np.isfinite(grad)) and np.abs(grad).max() < 1.0


def test_stale_kernel_cache_is_dropped_when_a_source_changes(tmp_path, monkeypatch):
    from hybridgran import jit

    cache = tmp_path / "__pycache__"
    assert jit.drop_stale_cache([cache])  # no stamp yet: emptied, stamped
    (cache / "equations2d.kernel-1.py311.nbi").write_text("x")
    assert not jit.drop_stale_cache([cache])  # sources unchanged: kept
    assert (cache / "equations2d.kernel-1.py311.nbi").exists()
    changed = tmp_path / "law.py"
    changed.write_text("# a changed callee\n")
    monkeypatch.setattr(jit, "_SOURCES", jit._SOURCES + [changed])
    assert jit.drop_stale_cache([cache])  # a callee changed: cache emptied
    assert not (cache / "equations2d.kernel-1.py311.nbi").exists()


def test_a_stress_free_particle_cannot_pass_through_the_floor():
    """Kinematic guard: a particle that the dummies do not repel (zero stress) stops at the floor."""
    n = 1
    pos = np.array([[0.01, 0.0004]])
    vel = np.array([[2.0, -1.0]])
    acc = np.array([[0.0, -9.81]])
    guard = np.array([0.0, 0.1, 0.25e-3, -np.inf, np.inf, 0.07])
    eq.kick_drift_2d(
        np.arange(n), 1e-3, acc, vel, pos, np.full(1, 1500.0), np.zeros((1, 4)), np.zeros((1, 3)), 0.5, 0.0, 0.0, guard
    )
    assert pos[0, 1] == pytest.approx(0.25e-3) and vel[0, 1] == 0.0
    assert vel[0, 0] == pytest.approx(2.0 - 0.5 * (1.0 + 9.81e-3))  # Coulomb on the normal impulse
    pos = np.array([[0.2, 0.0004]])  # beyond the floor's end: falls
    vel = np.array([[0.0, -1.0]])
    eq.kick_drift_2d(
        np.arange(n), 1e-3, acc, vel, pos, np.full(1, 1500.0), np.zeros((1, 4)), np.zeros((1, 3)), 0.5, 0.0, 0.0, guard
    )
    assert pos[0, 1] < 0.0


def test_shepard_density_filter():
    """A uniform bed is left as it is (free surface included); a particle with a spuriously low
    continuity density inside it is pulled to its neighbours'; an isolated particle keeps its own."""
    s = 1e-3
    pos = np.vstack([lattice(12, s), [[0.05, 0.05]]])
    n = len(pos)
    h = 1.3 * s
    nl = NeighbourList(SUPPORT * h, 0.2 * h).build(pos, n)
    rho = np.full(n, 1500.0)
    mass = rho * s * s
    out, summed = np.empty(n), np.empty(n)
    eq.shepard_density_2d(pos, rho, mass, n, nl.nbr, nl.nnb, h, out, summed)
    np.testing.assert_allclose(out, 1500.0, rtol=1e-12)
    inner = 6 * 12 + 6
    rho[inner] = 600.0
    rho[-1] = 700.0
    eq.shepard_density_2d(pos, rho, mass, n, nl.nbr, nl.nnb, h, out, summed)
    wv = np.array([w2(r, h) for r in np.linalg.norm(pos - pos[inner], axis=1)])
    assert out[inner] == pytest.approx((mass * wv).sum() / (mass / rho * wv).sum(), rel=1e-12)
    assert 1000.0 < out[inner] < 1500.0 and out[-1] == pytest.approx(700.0, rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_one_pass_state_check_agrees_with_the_detailed_scan(dim):
    """all_sound (the per-step fast path) is True exactly when first_bad finds nothing, for each
    kind of blow-up first_bad names: NaN or inf in stress, acceleration, velocity or position, a
    runaway speed, a particle outside the domain."""
    from hybridgran.sph.kernels.checks import all_sound, first_bad

    rng = np.random.default_rng(3)
    n = 200
    bounds = (-0.1, 0.3, -0.01, 0.2)
    base = {
        "pos": rng.uniform(0.0, 0.1, (n, dim)),
        "vel": rng.normal(0.0, 0.1, (n, dim)),
        "sig_s": rng.normal(0.0, 50.0, (n, 4 if dim == 2 else 6)),
        "acc": rng.normal(0.0, 5.0, (n, dim)),
    }
    cases = [(name, -1, value) for name in base for value in (np.nan, np.inf, -np.inf)]
    cases += [("vel", 0, 20.0), ("pos", 0, 0.5), ("pos", -1, -0.05)]
    for case in [None, *cases]:
        state = {k: v.copy() for k, v in base.items()}
        if case is not None:
            name, column, value = case
            state[name][rng.integers(n), column] = value
        args = (n, state["pos"], state["vel"], state["sig_s"], state["acc"], *bounds, 5.0)
        code, _ = first_bad(*args)
        assert (code == 0) == (case is None), case
        assert all_sound(*args) == (code == 0), case


@pytest.mark.parametrize("dim", [2, 3])
def test_the_density_filter_re_estimates_parted_and_loose_particles_only(dim):
    """Every ``density_filter_every`` steps a parted particle takes the larger of Shepard's density
    and the summed density (at most rho0: inside the settled lattice, mirrors included in 3-D, it
    reads rho0), its tension shifted as that volumetric strain would; a compressive particle looser
    than phi_c takes Shepard's; any other keeps its own."""
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.kernels.constitutive import moduli_at, parted_mean_stress
    from hybridgran.sph.kernels.smoothing import w2
    from hybridgran.sph.run import Run
    from hybridgran.sph.state import initial_particles

    scene = load_scene(
        "one-sided",
        {"physics.dimension": dim, "column.width_m": 0.03, "column.height_m": 0.03, "sph.spacing_m": 0.002},
    )
    run = Run(scene, progress=False)
    setup = run.setup
    p = run.stepper.neighbours(initial_particles(setup), force=True)  # the lattice, all walls
    rho0 = setup.rho0
    x, z = p.pos[: p.nf, 0], p.pos[: p.nf, -1]
    inner = np.flatnonzero((np.abs(x - 0.015) < 0.007) & (np.abs(z - 0.015) < 0.007))
    parted, loose, dense = inner[0], inner[len(inner) // 2], inner[-1]
    p.sig_int[parted, :3] = -50.0  # parted: isotropic tension
    p.rho[parted] = 0.9 * rho0
    p.rho[loose] = 0.5 * setup.qs.rho_particle  # phi 0.5 < phi_c, compressive
    p.rho[dense] = 1.02 * rho0
    before = p.rho.copy()
    if dim == 2:  # Shepard's density of the loose particle, summed over all particles in reach
        w = np.array([w2(r, setup.h) for r in np.linalg.norm(p.pos - p.pos[loose], axis=1)])
        shepard_loose = (p.mass * w).sum() / (p.mass / p.rho * w).sum()
    run.stepper.filter_density(p)
    assert p.rho[parted] == pytest.approx(rho0, rel=1e-9)
    a1, a2, _ = moduli_at(setup.table, setup.qs, min(max(0.9 * rho0, setup.qs.rho_lo), setup.qs.rho_hi))
    assert p.sig_int[parted, 0] == pytest.approx(parted_mean_stress(-150.0, a1, a2, 0.9 * rho0, rho0), rel=1e-12)
    if dim == 2:
        assert p.rho[loose] == pytest.approx(shepard_loose, rel=1e-12)
    else:
        assert 0.5 * setup.qs.rho_particle < p.rho[loose] < rho0
    assert p.rho[dense] == before[dense]
    others = np.setdiff1d(np.arange(p.nf), [parted, loose])
    np.testing.assert_array_equal(p.rho[others], before[others])
