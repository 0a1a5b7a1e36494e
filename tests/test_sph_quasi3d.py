"""Quasi-3-D SPH (``physics.dimension = 3``): mirror neighbours, the momentum equation against a
pair sum and momentum conservation, the corrected gradient, the law
update against its plane-strain form, a bed at rest (weight without wall friction, Janssen
screening with it: the front/back walls are boundaries here), two-sided symmetry."""

import dataclasses

import numpy as np
import pytest
from lawforms import forms_at_rest, law_for

from hybridgran.config.materials import load_materials
from hybridgran.config.scene import LAW_FORMS, load_scene
from hybridgran.constitutive.lawfile import Law
from hybridgran.errors import InputError
from hybridgran.sph.kernels import equations3d as eq3
from hybridgran.sph.kernels.constitutive import (
    QuasiStatic,
    elastic_moduli_table,
    quasi_static_update_2d,
    quasi_static_update_3d,
)
from hybridgran.sph.kernels.neighbours import IMAGE_SHIFT, INDEX_MASK, NeighbourList, approach_bound
from hybridgran.sph.kernels.smoothing import SUPPORT
from hybridgran.sph.run import Run

# an isotropic lattice (2 mm in plane, 6 mm / 3 layers across): the uncorrected SPH divergence of the
# momentum equation is exact for a linear stress only on such a lattice (the paper's 1.23 x 1.67 mm
# lattice carries its weight to 1.3 %, a 2 x 1.67 mm one to 6.5 %)
BED = {
    "column.width_m": 0.03,
    "column.height_m": 0.03,
    "column.depth_m": 0.006,
    "sph.spacing_m": 0.002,
    "walls.remove": [],
    "physics.dimension": 3,
    "physics.settle_time_s": 0.06,
    "sph.t_end_s": 0.02,
    "output.vtu": False,
    "output.figures": False,
}


def lattice(nx, ny, nz, s, sy):
    ix, iy, iz = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    return np.column_stack([(ix.ravel() + 0.5) * s, (iy.ravel() + 0.5) * sy, (iz.ravel() + 0.5) * s])


@pytest.mark.needs_jit
@pytest.mark.parametrize("r_list, n_moving, side", [(3e-3, 400, 0.02), (0.8e-3, 350, 0.006)])
def test_mirror_neighbours_match_brute_force(r_list, n_moving, side):
    """Every point and mirror image within the list radius; a wide radius (two slices of y across
    the 5 mm depth) and a narrow one (13 slices: rows search a few), with dummy rows (moving
    neighbours, no images)."""
    rng = np.random.default_rng(3)
    depth, n = 5e-3, 400
    pos = np.column_stack([rng.uniform(0, side, n), rng.uniform(0, depth, n), rng.uniform(0, side, n)])
    nl = NeighbourList(r_list * 5 / 6, r_list / 6, capacity=8, mirror_depth=depth).build(pos, n_moving)
    for i in range(0, n, 3):
        got = {(int(e & INDEX_MASK), int(e >> IMAGE_SHIFT)) for e in nl.nbr[i, : nl.nnb[i]]}
        want = set()
        for img, y in enumerate((pos[:, 1], -pos[:, 1], 2 * depth - pos[:, 1])):
            d = np.sqrt((pos[i, 0] - pos[:, 0]) ** 2 + (pos[i, 1] - y) ** 2 + (pos[i, 2] - pos[:, 2]) ** 2)
            if i >= n_moving:
                d[n_moving:] = np.inf
            if i < n_moving or img == 0:
                want |= {(int(j), img) for j in np.nonzero(d < r_list)[0] if not (img == 0 and j == i)}
        assert got == want
    entries = np.concatenate([nl.nbr[i, : nl.nnb[i]] for i in range(n)])
    assert len(entries) > 2 * n and np.count_nonzero(entries >> IMAGE_SHIFT) > 0.02 * n  # pairs and images


def _pairs_within(pos, r, depth, n_moving):
    """Every (i, j, image) closer than r, by brute force (the table's definition, dummies included)."""
    out = set()
    for img, y in enumerate((pos[:, 1], -pos[:, 1], 2 * depth - pos[:, 1])):
        d = np.sqrt(
            (pos[:, None, 0] - pos[None, :, 0]) ** 2
            + (pos[:, None, 1] - y[None, :]) ** 2
            + (pos[:, None, 2] - pos[None, :, 2]) ** 2
        )
        for i, j in zip(*np.nonzero(d < r)):
            if (img == 0 and i == j) or (i >= n_moving and (j >= n_moving or img > 0)):
                continue
            out.add((int(i), int(j), img))
    return out


@pytest.mark.needs_jit
@pytest.mark.parametrize("stream", [True, False])
def test_exact_validity_check_keeps_a_table_only_while_it_covers_every_pair(stream):
    """Past the two-largest-displacement bound the table is kept only if no pair within the support
    is missing (NeighbourList.still_covers), checked against brute force over many moves."""
    rng = np.random.default_rng(11)
    depth, support, skin = 5e-3, 2.5e-3, 0.5e-3
    n, n_wall = 300, 40
    pos = np.column_stack(
        [rng.uniform(0, 0.02, n + n_wall), rng.uniform(0, depth, n + n_wall), rng.uniform(0, 0.02, n + n_wall)]
    )
    pos[n:, 2] = -0.5e-3  # a row of fixed points under the bed
    nl = NeighbourList(support, skin, mirror_depth=depth).build(pos, n)
    # a stream moves together (the bound trips, the table stays right); or particles scatter
    movers = np.nonzero(pos[:n, 2] > 0.014)[0]
    kept_past_bound = 0
    for _ in range(40):
        if stream:
            pos[movers, 0] += 0.06e-3
        else:
            pos[movers] += rng.normal(0, 0.05e-3, (len(movers), 3))
        pos[:n, 1] = np.clip(pos[:n, 1], 0, depth)
        if nl.needs_rebuild(pos, n):
            nl.build(pos, n)
            continue
        listed = {
            (i, int(e & INDEX_MASK), int(e >> IMAGE_SHIFT)) for i in range(len(pos)) for e in nl.nbr[i, : nl.nnb[i]]
        }
        assert _pairs_within(pos, support, depth, n) <= listed
        kept_past_bound += approach_bound(pos[:n], nl.anchor, True) > skin
    assert kept_past_bound > 0 if stream else True


def _momentum_setup(n=1500, seed=5):
    """Random particles between mirror planes (no wall dummies), random stresses and velocities."""
    rng = np.random.default_rng(seed)
    depth, h = 5e-3, 1.6e-3
    pos = np.column_stack([rng.uniform(0, 0.04, n), rng.uniform(0, depth, n), rng.uniform(0, 0.03, n)])
    nl = NeighbourList(SUPPORT * h, 0.3 * h, mirror_depth=depth).build(pos, n)
    sig = rng.normal(0.0, 200.0, (n, 6))
    sig[:, :3] += 500.0
    state = dict(
        pos=pos,
        vel=rng.normal(0.0, 0.05, (n, 3)),
        rho=rng.uniform(1400.0, 1600.0, n),
        mass=rng.uniform(2e-6, 3e-6, n),
        sig=sig,
        art=-rng.uniform(0.0, 0.05, (n, 3)),
        c=rng.uniform(5.0, 9.0, n),
    )
    return state, nl, h, depth


def _accelerations(state, nl, h, depth, alpha, any_art):
    n = len(state["pos"])
    acc, push = np.empty((n, 3)), np.empty((n, 4))
    eq3.accelerations_3d(
        state["pos"],
        state["vel"],
        state["rho"],
        state["mass"],
        state["sig"],
        state["art"],
        state["c"],
        np.arange(n),
        nl.nbr,
        nl.nnb,
        np.full(n, -1),
        h,
        1e4,
        depth,
        alpha,
        0.0,
        0.0,
        -9.81,
        any_art,
        acc,
        push,
    )
    return acc, push


def test_momentum_over_the_half_table_matches_the_pair_sum():
    """The stress term of eq 10 over every pair and mirror image, summed here in numpy, against the
    branch-free kernel (whose table also holds skin entries outside the support)."""
    import numba

    from hybridgran.sph.kernels.smoothing import dw3

    state, nl, h, depth = _momentum_setup()
    acc, push = _accelerations(state, nl, h, depth, alpha=0.0, any_art=False)
    pos, rho, mass, sig = state["pos"], state["rho"], state["mass"], state["sig"]
    flip = np.array([1, 1, 1, -1, -1, 1.0])  # xx yy zz xy yz zx under y -> -y
    want = np.zeros_like(acc)
    want[:, 2] = -9.81
    want_push = np.zeros(len(pos))
    for img, y in enumerate((pos[:, 1], -pos[:, 1], 2 * depth - pos[:, 1])):
        sj = sig * (flip if img else 1.0) / rho[:, None] ** 2
        other = np.column_stack([pos[:, 0], y, pos[:, 2]])
        for i in range(len(pos)):
            r = pos[i] - other
            d = np.sqrt((r * r).sum(1))
            near = (d > 0) & (d < SUPPORT * h)
            gw = np.array([dw3(x, h) for x in d[near]])[:, None] * r[near] / d[near, None]
            b = sig[i] / rho[i] ** 2 + sj[near]
            bx = b[:, [0, 3, 5]]
            by = b[:, [3, 1, 4]]
            bz = b[:, [5, 4, 2]]
            f = -mass[near, None] * np.column_stack([(bx * gw).sum(1), (by * gw).sum(1), (bz * gw).sum(1)])
            want[i] += f.sum(0)
            want_push[i] += (1 if img == 1 else -1 if img == 2 else 0) * f[:, 1].sum()
    scale = np.abs(want).max()
    np.testing.assert_allclose(acc, want, atol=1e-10 * scale)
    np.testing.assert_allclose(push[:, 3], want_push, atol=1e-10 * scale)
    # the same numbers with any thread count
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        again = _accelerations(state, nl, h, depth, alpha=0.1, any_art=True)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(again[0], _accelerations(state, nl, h, depth, alpha=0.1, any_art=True)[0])


def test_pair_forces_conserve_momentum_along_the_walls():
    """Without wall dummies the pair forces, viscosity and artificial stress included, cancel in x and
    z (the mirror planes y = 0, W push only in y): sum m a = m g."""
    state, nl, h, depth = _momentum_setup(seed=8)
    acc, _ = _accelerations(state, nl, h, depth, alpha=0.5, any_art=True)
    m = state["mass"]
    typical = np.abs(m[:, None] * acc).sum(0)
    assert abs((m * acc[:, 0]).sum()) < 1e-12 * typical[0]
    assert abs((m * (acc[:, 2] + 9.81)).sum()) < 1e-12 * typical[2]


def _gradient(field):
    s, depth, layers = 1.5e-3, 5e-3, 3
    sy = depth / layers
    pos = lattice(12, layers, 12, s, sy)
    n = len(pos)
    h = 1.3 * (s * s * sy) ** (1 / 3)
    nl = NeighbourList(SUPPORT * h, 0.1 * h, mirror_depth=depth).build(pos, n)
    grad = np.zeros((n, 9))
    eq3.velocity_gradient_3d(pos, field(pos), np.full(n, s * s * sy), np.arange(n), nl.nbr, nl.nnb, h, depth, grad)
    x, z = pos[:, 0], pos[:, 2]
    inner = (x > 3 * s) & (x < 9 * s) & (z > 3 * s) & (z < 9 * s)
    return grad, inner, pos


def test_corrected_gradient_is_exact_for_a_linear_in_plane_field_at_the_mirrors():
    """u = (a x + b z, 0, c x + d z) is symmetric under the front/back reflections, so the mirrors
    must make the gradient exact in every depth layer, the wall layers included."""
    a, b, c, d = 0.3, -1.2, 0.7, -0.4
    grad, inner, _ = _gradient(
        lambda p: np.column_stack([a * p[:, 0] + b * p[:, 2], 0 * p[:, 0], c * p[:, 0] + d * p[:, 2]])
    )
    want = np.array([a, 0, b, 0, 0, 0, c, 0, d])
    np.testing.assert_allclose(grad[inner], np.broadcast_to(want, grad[inner].shape), atol=1e-9)


def test_wall_layers_see_no_wall_in_a_uniform_lattice():
    """Summation density with the mirrors: the layers touching the front/back walls get the same
    density as the middle layer (the walls are invisible to a uniform state)."""
    s, depth, layers = 1.5e-3, 5e-3, 3
    sy = depth / layers
    pos = lattice(12, layers, 12, s, sy)
    n = len(pos)
    h = 1.3 * (s * s * sy) ** (1 / 3)
    nl = NeighbourList(SUPPORT * h, 0.1 * h, mirror_depth=depth).build(pos, n)
    mass = np.full(n, 1500.0 * s * s * sy)
    rho = eq3.summation_density_3d(pos, mass, n, nl.nbr, nl.nnb, h, depth)
    x, z = pos[:, 0], pos[:, 2]
    inner = (x > 3 * s) & (x < 9 * s) & (z > 3 * s) & (z < 9 * s)
    front = inner & (pos[:, 1] < sy)
    middle = inner & (np.abs(pos[:, 1] - depth / 2) < 0.1 * sy)
    np.testing.assert_allclose(rho[front], rho[middle].mean(), rtol=1e-9)
    assert rho[middle].mean() == pytest.approx(1500.0, rel=0.03)


def test_3d_update_equals_plane_strain_update_for_in_plane_motion():
    """With only the x-z components of L the quasi-3-D law update must be the 2-D one."""
    law = Law.load()
    lo, hi = law.valid_density_range
    table, _ = elastic_moduli_table(law, lo, hi)
    qs = QuasiStatic(lo, hi, 10.0, 0.523, 6.0, 2500.0, lo, (hi - lo) / (len(table) - 1))
    rng = np.random.default_rng(5)
    s2, e2, r2, a2 = np.zeros((1, 4)), np.zeros((1, 4)), np.zeros(1), np.full(1, 1450.0)
    s3, e3, r3, a3 = np.zeros((1, 6)), np.zeros((1, 6)), np.zeros(1), np.full(1, 1450.0)
    s2[0, :3] = s3[0, :3] = [300.0, 250.0, 400.0]
    for _ in range(200):
        lxx, lxz, lzx, lzz = rng.normal(0, 2.0, 4)
        c2 = quasi_static_update_2d(
            0, lxx, lxz, lzx, lzz, 1e-4, s2, s2, np.zeros((1, 4)), e2, r2, a2, law.arrays, qs, table
        )
        L = np.array([[lxx, 0, lxz, 0, 0, 0, lzx, 0, lzz]])
        c3 = quasi_static_update_3d(0, L, 1e-4, s3, s3, np.zeros((1, 6)), e3, r3, a3, law.arrays, qs, table)
        assert c3 == pytest.approx(c2, rel=1e-12)
    np.testing.assert_allclose(s3[0, [0, 1, 2, 5]], s2[0], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(s3[0, 3:5], 0.0, atol=1e-12)
    np.testing.assert_allclose(e3[0, [0, 1, 2, 5]], e2[0], rtol=1e-10, atol=1e-15)
    assert r3[0] == pytest.approx(r2[0], rel=1e-12) and a3[0] == pytest.approx(a2[0], rel=1e-12)


def settled(mu_wall, form="elastoplastic", **overrides):
    run = Run(
        load_scene("one-sided", {**BED, "law.form": form, **overrides}),
        law=law_for(form),
        materials=dataclasses.replace(load_materials(), wall_friction=mu_wall),
        progress=False,
    )
    run.settle()
    return run


def interior(run, margin=3):
    p, s = run.p, run.setup.spacing
    x, z = p.pos[: p.nf, 0], p.pos[: p.nf, 2]
    top = z.max() + 0.5 * s
    width = run.scene.lattice[0] * s
    return (x > margin * s) & (x < width - margin * s) & (z > margin * s) & (z < top - margin * s), z, top


@pytest.mark.needs_jit
@pytest.mark.parametrize("form", forms_at_rest())
def test_bed_without_wall_friction_carries_its_weight_and_stays_at_rest(form):
    run = settled(0.0, form)
    sel, z, top = interior(run)
    p = run.p
    ref = p.rho[: p.nf].mean() * run.setup.gravity * (top - z)
    err = np.abs(p.sig_s[: p.nf, 2] - ref)[sel] / ref[sel]
    assert sel.sum() > 30 and err.max() < 0.15 and err.mean() < 0.05
    mass0 = p.mass[: p.nf].sum()
    run.collapse()
    assert run.p.mass[: run.p.nf].sum() == mass0
    assert np.abs(run.p.vel[: run.p.nf]).max() < 1e-3  # m/s; free fall over 0.02 s: 0.2 m/s


@pytest.mark.needs_jit
@pytest.mark.parametrize("form", LAW_FORMS)
def test_front_and_back_walls_give_janssen_screening(form):
    """The wall friction acting on the mirrors' push screens the weight as in a silo:
    sigma_zz = rho g lam (1 - exp(-(H - z)/lam)), lam = W / (2 mu_w K), K = sigma_yy/sigma_zz
    (Janssen 1895; the bed starts in that state, the test checks that the mirrors' friction holds it).
    The bed is 45 mm deep: the paper form settles at K ~ 0.34, lam ~ 18 mm, and 1.5 lam must lie inside."""
    run = settled(0.5, form, **{"column.height_m": 0.045})
    sel, z, top = interior(run, margin=2)
    p = run.p
    szz = p.sig_s[: p.nf, 2]
    k = np.median(p.sig_s[: p.nf, 1][sel] / szz[sel])
    lam = run.scene.depth_m / (2 * 0.5 * k)
    ref = p.rho[: p.nf].mean() * run.setup.gravity * lam * (1 - np.exp(-(top - z) / lam))
    deep = sel & (top - z > 1.5 * lam)
    assert deep.sum() > 10
    assert np.median(szz[deep] / ref[deep]) == pytest.approx(1.0, abs=0.15)
    assert np.median(szz[deep] / (p.rho[: p.nf].mean() * 9.81 * (top - z[deep]))) < 0.6  # screened


@pytest.mark.needs_jit
def test_two_sided_collapse_stays_symmetric():
    sc = load_scene(
        "two-sided",
        {
            **BED,
            "walls.remove": ["left", "right"],
            "domain.length_m": 0.09,
            "sph.t_end_s": 0.08,
            "physics.settle_time_s": 0.03,
        },
    )
    run = Run(sc, progress=False)
    run.settle()
    run.collapse()
    p = run.p
    assert p.nf == sc.lattice[0] * sc.lattice[1] * 3
    x = p.pos[: p.nf, 0] - 0.5 * sc.lattice[0] * sc.spacing_m
    z = p.pos[: p.nf, 2]
    assert (x < 0).sum() == (x > 0).sum()
    assert np.abs(np.sort(-x[x < 0]) - np.sort(x[x > 0])).max() < 0.05 * sc.spacing_m
    assert np.abs(np.sort(z[x < 0]) - np.sort(z[x > 0])).max() < 0.05 * sc.spacing_m
    assert np.abs(x).max() > 0.5 * sc.lattice[0] * sc.spacing_m + sc.spacing_m  # it did spread


@pytest.mark.needs_jit
def test_support_wider_than_the_channel_is_refused():
    with pytest.raises(InputError, match="sph.depth_layers"):
        load_scene("one-sided", {"physics.dimension": 3, "sph.spacing_m": 0.004})
