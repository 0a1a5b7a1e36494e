"""Cell state: eq 7 by hand, kinetic stress by hand, strains of an affine field, sphere-slab density."""

import numpy as np
import pytest

from hybridgran.dem.cellstate import Cell, StrainIntegrator, cell_density, cell_state, velocity_gradient
from hybridgran.errors import InputError

BOX = np.array([[0.0, 10.0], [0.0, 10.0], [0.0, 10.0]])
PERIODIC_X = np.array([True, False, False])
CELL = Cell((0.0, 0.0, 0.0), (5.0, 5.0, 5.0))  # V = 125 m^3


def _atoms(xyz, v=None, radius=0.5, mass=1.0):
    xyz = np.asarray(xyz, float)
    v = np.zeros_like(xyz) if v is None else np.asarray(v, float)
    n = len(xyz)
    return {
        "id": np.arange(1.0, n + 1),
        "x": xyz[:, 0],
        "y": xyz[:, 1],
        "z": xyz[:, 2],
        "vx": v[:, 0],
        "vy": v[:, 1],
        "vz": v[:, 2],
        "radius": np.full(n, radius),
        "mass": np.broadcast_to(np.asarray(mass, float), (n,)).copy(),
    }


def _contacts(rows):
    """rows: (id1, id2, fn (3,), ft (3,)); returns the contacts dict without dx dy dz."""
    out = {"id1": [], "id2": [], "fx": [], "fy": [], "fz": [], "ftx": [], "fty": [], "ftz": []}
    for id1, id2, fn, ft in rows:
        for key, value in zip(out, (id1, id2, *fn, *ft)):
            out[key].append(float(value))
    return {k: np.array(v) for k, v in out.items()}


# p1, p2 inside the cell; p3 above it (z = 5.5); p4 at x = 9.7, outside, touching p1 across the
# periodic x boundary (minimum image x1 - x4 = 0.5 - 9.7 + 10 = 0.8).
HAND_ATOMS = _atoms(
    [(0.5, 2, 4.5), (1.5, 2, 4.5), (1.5, 2, 5.5), (9.7, 2, 4.5)],
    v=[(1, 0, 0), (-1, 2, 0), (50, -40, 30), (-70, 10, 20)],
    mass=[1.0, 3.0, 1.0, 1.0],
)
HAND_CONTACTS = _contacts(
    [
        (1, 2, (-3, 0, 0), (0, 0.5, 0)),  # d = (-1, 0, 0), w = 1
        (2, 3, (0, 0, -2), (0.2, 0, 0)),  # d = (0, 0, -1), w = 1/2 (3 is outside)
        (1, 4, (4, 0, 0), (0, 0, 0)),  # d = (0.8, 0, 0) by minimum image, w = 1/2
    ]
)


def test_eq7_by_hand_with_half_weight_and_minimum_image():
    # sum_c w d (x) F:  xx = 1*(-1)(-3) + 0.5*0.8*4 = 4.6;  xy = 1*(-1)*0.5 = -0.5;
    #                   zz = 0.5*(-1)(-2) = 1;           zx = 0.5*(-1)*0.2 = -0.1;  / V = 125
    expected = np.zeros((3, 3))
    expected[0, 0], expected[0, 1], expected[2, 2], expected[2, 0] = 4.6, -0.5, 1.0, -0.1
    expected /= 125.0
    state = cell_state(HAND_ATOMS, HAND_CONTACTS, BOX, CELL, PERIODIC_X, face_width=20.0)
    np.testing.assert_allclose(state["stress_tensor"], expected, rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(state["stress6"], [0.0368, 0, 0.008, -0.002, 0, -0.0004], rtol=1e-14, atol=1e-17)
    assert state["n_particles"] == 2 and state["n_contacts"] == 3

    with_d = dict(HAND_CONTACTS, dx=np.array([-1.0, 0, 0.8]), dy=np.zeros(3), dz=np.array([0.0, -1, 0]))
    given = cell_state(HAND_ATOMS, with_d, BOX, CELL, PERIODIC_X, face_width=20.0)
    np.testing.assert_allclose(given["stress_tensor"], expected, rtol=1e-14, atol=1e-17)


def test_eq7_equals_the_double_sum():
    """Per-contact weights (in1 + in2)/2 == 1/(2V) sum_{m in cell} sum_n (x^m - x^n) F^mn."""
    rng = np.random.default_rng(3)
    n = 30
    atoms = _atoms(rng.uniform(0, 10, (n, 3)), mass=np.ones(n))
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.2])
    fn, ft = rng.normal(size=(len(pairs), 3)), rng.normal(size=(len(pairs), 3))
    contacts = _contacts([(i + 1, j + 1, a, b) for (i, j), a, b in zip(pairs, fn, ft)])
    cell = Cell((2.0, 1.0, 3.0), (7.0, 8.0, 6.0))
    state = cell_state(atoms, contacts, BOX, cell, [False] * 3, face_width=20.0)

    x = np.column_stack([atoms["x"], atoms["y"], atoms["z"]])
    inside = np.all((x >= cell.lo) & (x < cell.hi), axis=1)
    double = np.zeros((3, 3))
    for (i, j), force in zip(pairs, fn + ft):  # force on i from j; on j from i is -force
        for m, k, f_mk in ((i, j, force), (j, i, -force)):
            if inside[m]:
                double += np.outer(x[m] - x[k], f_mk)
    np.testing.assert_allclose(state["stress_tensor"], double / (2 * cell.volume), rtol=1e-12, atol=1e-15)


def test_kinetic_stress_by_hand_uses_cell_particles_and_their_mean_velocity():
    # p1 (m=1, v=(1,0,0)), p2 (m=3, v=(-1,2,0)): vbar = (-0.5, 1.5, 0);
    # sum m dv dv: xx = 1*1.5^2 + 3*0.5^2 = 3, yy = 3, xy = -3; p3, p4 are outside.
    state = cell_state(HAND_ATOMS, HAND_CONTACTS, BOX, CELL, PERIODIC_X, face_width=20.0)
    np.testing.assert_allclose(state["stress6_kin"], np.array([3, 3, 0, -3, 0, 0]) / 125.0, rtol=1e-14, atol=1e-17)


@pytest.mark.parametrize("offset", [0, 10**9])  # dense ids (direct table) and sparse ids (sorted search)
def test_atom_ids_are_looked_up(offset):
    atoms = dict(HAND_ATOMS, id=HAND_ATOMS["id"] + offset)
    contacts = dict(HAND_CONTACTS, id1=HAND_CONTACTS["id1"] + offset, id2=HAND_CONTACTS["id2"] + offset)
    reference = cell_state(HAND_ATOMS, HAND_CONTACTS, BOX, CELL, PERIODIC_X, face_width=20.0)
    shifted = cell_state(atoms, contacts, BOX, CELL, PERIODIC_X, face_width=20.0)
    np.testing.assert_array_equal(shifted["stress_tensor"], reference["stress_tensor"])
    bad = dict(contacts, id2=np.array([2.0, 3.0, 9.0]) + offset)
    with pytest.raises(InputError, match=rf"not in the atoms frame: \[{9 + offset}\]"):
        cell_state(atoms, bad, BOX, CELL, PERIODIC_X, face_width=20.0)
    twice = dict(atoms, id=np.array([1.0, 2.0, 2.0, 4.0]) + offset)
    with pytest.raises(InputError, match="duplicate ids"):
        cell_state(twice, contacts, BOX, CELL, PERIODIC_X, face_width=20.0)


A = 1e-3
L_GRAD = np.array([[0.3, 0.5, -0.2], [0.1, -0.4, 0.7], [0.6, -0.3, 0.2]])  # 1/s, not symmetric


def _lattice(periodic):
    """9^3 lattice at 0..8a, a face on lattice planes 2a and 6a, v = L x (+ a uniform drift)."""
    g = np.arange(9) * A
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    atoms = _atoms(x, v=x @ L_GRAD.T + [0.01, -0.02, 0.03], radius=0.5 * A, mass=1e-6)
    box = np.array([[-0.5 * A, 8.5 * A]] * 3)
    lo, hi = np.full(3, 2 * A), np.full(3, 6 * A)
    lo[periodic], hi[periodic] = box[periodic, 0], box[periodic, 1]
    empty = {k: np.empty(0) for k in ("id1", "id2", "fx", "fy", "fz")}
    return atoms, empty, box, Cell(lo, hi)


def test_affine_field_integrates_to_minus_sym_L_times_t():
    atoms, contacts, box, cell = _lattice(np.zeros(3, bool))
    integrator = StrainIntegrator()
    for t in (0.0, 0.1, 0.25, 0.7):
        state = cell_state(atoms, contacts, box, cell, [False] * 3, face_width=A)
        np.testing.assert_allclose(state["grad"], -L_GRAD, rtol=1e-11, atol=1e-13)
        eps6 = integrator.add(t, state["grad"])
    L = L_GRAD
    expected = -0.7 * np.array([L[0, 0], L[1, 1], L[2, 2], L[0, 1] + L[1, 0], L[1, 2] + L[2, 1], L[2, 0] + L[0, 2]])
    np.testing.assert_allclose(eps6, expected, rtol=1e-11, atol=1e-14)


def test_strains_integrate_by_the_trapezoid_rule():
    integrator = StrainIntegrator()
    g0, g1 = np.diag([1.0, 0, 0]), np.diag([3.0, 0, 0])
    g1[0, 2], g1[2, 0] = 0.4, 0.2
    integrator.add(0.0, g0)
    np.testing.assert_allclose(integrator.add(0.5, g1), [(1 + 3) / 2 * 0.5, 0, 0, 0, 0, (0.4 + 0.2) / 2 * 0.5])


def test_gradient_is_zero_across_a_full_periodic_span():
    periodic = np.array([True, False, False])
    atoms, _, box, cell = _lattice(periodic)
    x = np.column_stack([atoms["x"], atoms["y"], atoms["z"]])
    v = np.column_stack([atoms["vx"], atoms["vy"], atoms["vz"]])
    grad = velocity_gradient(x, v, cell, box, periodic, A)
    np.testing.assert_array_equal(grad[:, 0], 0.0)
    np.testing.assert_allclose(grad[:, 1:], -L_GRAD[:, 1:], rtol=1e-11, atol=1e-13)


def test_empty_face_slab_is_reported():
    atoms, contacts, box, cell = _lattice(np.zeros(3, bool))
    with pytest.raises(InputError, match="holds no particle"):
        cell_state(atoms, contacts, box, Cell(cell.lo + 0.5 * A, cell.hi), [False] * 3, face_width=0.5 * A)


def test_density_counts_the_sphere_inside_the_z_faces_exactly():
    r, m = 0.5, 2.0
    cell = Cell((0.0, 0.0, 1.0), (4.0, 4.0, 3.0))  # V = 32
    # whole sphere inside; cut in half by z = 3; cap of height r/2 below z = 1 (fraction 5/32);
    # centre outside in x (not counted, although it overlaps the cell).
    x = np.array([(2, 2, 2), (1, 1, 3), (3, 3, 1 - 0.5 * r), (4.2, 2, 2)])
    rho, phi = cell_density(x, np.full(4, r), np.full(4, m), cell, BOX, np.zeros(3, bool))
    fraction = 1 + 0.5 + 5 / 32
    np.testing.assert_allclose(phi, fraction * 4 / 3 * np.pi * r**3 / 32, rtol=1e-14)
    np.testing.assert_allclose(rho, fraction * m / 32, rtol=1e-14)


def test_cell_validation():
    with pytest.raises(InputError, match="size in y must be positive"):
        Cell((0, 1, 0), (1, 1, 1))
    with pytest.raises(InputError, match="outside the box"):
        Cell((0, 0, 0), (11, 1, 1)).check_inside(BOX)
    with pytest.raises(InputError, match="frame times must increase"):
        integrator = StrainIntegrator()
        integrator.add(1.0, np.zeros((3, 3)))
        integrator.add(1.0, np.zeros((3, 3)))
