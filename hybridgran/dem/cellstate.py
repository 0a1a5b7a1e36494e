"""Continuum state of a measurement cell from one DEM frame, and strains by time integration.

Conventions (project-wide): SI units; stress AND strain COMPRESSIVE POSITIVE (soil mechanics, so the
A's of eqs 1-6 come out positive); 6-vectors ordered (xx, yy, zz, xy, yz, zx).

- Contact stress, Kotake's virial (eq 7), per contact c between particles 1 and 2:
  ``sigma_ij = sum_c w_c d_i F_j / V``, d = x1 - x2 (minimum image), F = total force on 1 from 2,
  w_c = (in_cell(1) + in_cell(2)) / 2 by particle centre. This equals
  ``1/(2V) sum_m sum_n (x_i^m - x_i^n) F_j^mn`` (each pair seen from both sides); a repulsive
  contact gives d.F > 0, i.e. a positive (compressive) normal stress. The 6-vectors report its
  symmetric part (eqs 1-6 assume no micro-rotation); the antisymmetric part, sum of branch x force
  (the grains' torques), is not small in dynamic states, so the full tensor is kept as well.
- Kinetic (streaming) stress: ``sigma_kin_ij = (1/V) sum_{m in cell} m (v_i - vbar_i)(v_j - vbar_j)``,
  vbar the mass-weighted mean velocity of the particles in the cell.
- Velocity gradient, compressive positive: ``G_ij = (ubar_i(face j-) - ubar_i(face j+)) / dx_j``;
  ubar_i(face) is the mean velocity of the particles whose centres lie within face_width/2 of that
  face and inside the cell's extent in the other two directions. G_ij = 0 for a direction j in which
  the cell spans the whole periodic box (its two faces are one plane). For v = L x, G = -L.
- Strains (eqs 8-9): eps_ii = sum G_ii dt, engineering shear gamma_ij = sum (G_ij + G_ji) dt.
"""

from dataclasses import dataclass

import numpy as np

from hybridgran.errors import InputError

COMPONENTS = ("xx", "yy", "zz", "xy", "yz", "zx")
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))


@dataclass(frozen=True, eq=False)
class Cell:
    """An axis-aligned measurement cell ``[lo, hi)`` in m; lo, hi: (3,) read-only float arrays."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        for name in ("lo", "hi"):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise InputError(f"cell: {name} must be 3 finite numbers, got {getattr(self, name)!r}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        for k, axis in enumerate("xyz"):
            if self.hi[k] <= self.lo[k]:
                raise InputError(f"cell: size in {axis} must be positive (lo={self.lo[k]}, hi={self.hi[k]})")

    @classmethod
    def from_bounds(cls, xlo, xhi, ylo, yhi, zlo, zhi):
        return cls((xlo, ylo, zlo), (xhi, yhi, zhi))

    @classmethod
    def from_box(cls, box):
        """The whole box, box: (3, 2) [[xlo, xhi], [ylo, yhi], [zlo, zhi]]."""
        box = np.asarray(box, dtype=float)
        return cls(box[:, 0], box[:, 1])

    @property
    def size(self):
        return self.hi - self.lo

    @property
    def volume(self):
        return float(np.prod(self.size))

    def check_inside(self, box):
        """Raise InputError unless the cell lies inside ``box`` (3, 2) (to 1e-9 of the box length)."""
        box = np.asarray(box, dtype=float)
        tol = 1e-9 * (box[:, 1] - box[:, 0])
        if np.any(self.lo < box[:, 0] - tol) or np.any(self.hi > box[:, 1] + tol):
            raise InputError(
                f"cell lo={self.lo.tolist()} hi={self.hi.tolist()} lies outside the box "
                f"lo={box[:, 0].tolist()} hi={box[:, 1].tolist()}"
            )

    def spans_periodic(self, box, periodic):
        """(3,) bool: the cell covers the whole periodic length in that direction."""
        box = np.asarray(box, dtype=float)
        length = box[:, 1] - box[:, 0]
        return np.asarray(periodic, dtype=bool) & (np.abs(self.size - length) <= 1e-9 * length)


def tensor6(t):
    """(3, 3) -> (6,) symmetric part in the order (xx, yy, zz, xy, yz, zx)."""
    return np.array([0.5 * (t[i, j] + t[j, i]) for i, j in _PAIRS])


def strain_rate6(grad):
    """(3, 3) velocity gradient G -> (6,) rates (G_xx, G_yy, G_zz, G_xy+G_yx, G_yz+G_zy, G_zx+G_xz)."""
    return np.array([grad[i, j] + grad[j, i] if i != j else grad[i, i] for i, j in _PAIRS])


def contact_stress(d, f, weight, volume):
    """Eq 7 per contact: sigma_ij = sum_c w_c d_ci f_cj / V, a (3, 3) tensor in Pa (not symmetrised).

    d: (n, 3) branch vectors x1 - x2 in m; f: (n, 3) total force on 1 from 2 in N;
    weight: (n,) w_c = (in_cell(1) + in_cell(2)) / 2; volume: cell volume in m^3.
    """
    return (np.asarray(d) * np.asarray(weight)[:, None]).T @ np.asarray(f) / volume


def kinetic_stress(mass, v, volume):
    """sigma_kin_ij = sum_p m_p (v_pi - vbar_i)(v_pj - vbar_j) / V, (3, 3) in Pa.

    mass: (n,) kg and v: (n, 3) m/s of the particles in the cell; vbar their mass-weighted mean.
    """
    mass, v = np.asarray(mass), np.asarray(v)
    if mass.size == 0:
        return np.zeros((3, 3))
    dv = v - (mass @ v) / mass.sum()
    return (dv * mass[:, None]).T @ dv / volume


def velocity_gradient(x, v, cell, box, periodic, face_width):
    """G_ij = (ubar_i(face j-) - ubar_i(face j+)) / dx_j, (3, 3) in 1/s, compressive positive.

    x: (n, 3) positions wrapped into the box; v: (n, 3); face_width: slab thickness in m.
    Column j is 0 where the cell spans the whole periodic box in j. An empty face slab raises InputError.
    """
    box = np.asarray(box, dtype=float)
    length = box[:, 1] - box[:, 0]
    inside = (x >= cell.lo) & (x < cell.hi)
    full = cell.spans_periodic(box, periodic)
    grad = np.zeros((3, 3))
    for j in np.flatnonzero(~full):
        in_extent = np.delete(inside, j, axis=1).all(axis=1)
        ubar = []
        for side, face in (("-", cell.lo[j]), ("+", cell.hi[j])):
            dist = x[:, j] - face
            if periodic[j]:
                dist -= length[j] * np.round(dist / length[j])
            sel = in_extent & (np.abs(dist) < 0.5 * face_width)
            if not sel.any():
                raise InputError(
                    f"cell face {'xyz'[j]}{side} at {face} m holds no particle centre within "
                    f"face_width/2 = {0.5 * face_width:g} m; widen the face width"
                )
            ubar.append(v[sel].mean(axis=0))
        grad[:, j] = (ubar[0] - ubar[1]) / cell.size[j]
    return grad


def cell_density(x, radius, mass, cell, box, periodic):
    """(bulk density in kg/m^3, packing fraction) of the cell.

    bulk = sum_p phi_p m_p / V, packing = sum_p phi_p (4/3 pi r_p^3) / V (i.e. per particle
    rho_p = m_p / (4/3 pi r_p^3)), phi_p = fraction of sphere p inside the cell: exact sphere-slab
    overlap across the z faces, by centre in x and y (exact when the cell spans the periodic x and y,
    like the shear cell's measurement slab). x: (n, 3) wrapped; radius, mass: (n,).
    """
    inside = (x >= cell.lo) & (x < cell.hi)
    in_xy = inside[:, 0] & inside[:, 1]
    if cell.spans_periodic(box, periodic)[2]:
        frac = in_xy.astype(float)
    else:
        dz = x[:, 2] - 0.5 * (cell.lo[2] + cell.hi[2])
        if periodic[2]:
            length = box[2][1] - box[2][0]
            dz -= length * np.round(dz / length)
        h = 0.5 * cell.size[2]
        cut = in_xy & (np.abs(dz) < h + radius)
        r, dz = radius[cut], dz[cut]
        a = np.clip(-h - dz, -r, r)  # the slab's limits in the sphere's frame
        b = np.clip(h - dz, -r, r)
        frac = np.zeros(len(x))
        frac[cut] = 0.75 * ((b - a) / r - (b * b * b - a * a * a) / (3.0 * r * r * r))
    sphere_volume = 4.0 / 3.0 * np.pi * radius**3
    return float(frac @ mass) / cell.volume, float(frac @ sphere_volume) / cell.volume


def _wrap(x, box, periodic):
    lo, hi = box[:, 0], box[:, 1]
    w = np.where(periodic, lo + np.mod(x - lo, hi - lo), x)
    return np.where(periodic & (w >= hi), w - (hi - lo), w)  # np.mod can round up to the length


def _lookup(atom_ids, ids):
    """Row of each of ``ids`` in ``atom_ids`` (int64 arrays); InputError for unknown or duplicate ids."""
    order = np.argsort(atom_ids, kind="stable")
    sorted_ids = atom_ids[order]
    repeated = sorted_ids[1:][sorted_ids[1:] == sorted_ids[:-1]]
    if repeated.size:
        raise InputError(f"atoms frame has duplicate ids: {np.unique(repeated)[:10].tolist()}")
    pos = np.searchsorted(sorted_ids, ids).clip(0, max(sorted_ids.size - 1, 0))
    known = sorted_ids[pos] == ids if sorted_ids.size else np.zeros(ids.size, bool)
    if not known.all():
        raise InputError(f"contacts reference atom ids not in the atoms frame: {np.unique(ids[~known])[:10].tolist()}")
    return order[pos]


def cell_state(atoms, contacts, box, cell, periodic, face_width=None):
    """State of ``cell`` in one frame.

    atoms: {id, x, y, z, vx, vy, vz, radius, mass: (n,) arrays}; contacts: {id1, id2, fx, fy, fz: (c,)
    arrays, optional ftx fty ftz (added to f), optional dx dy dz (else d from positions, minimum
    image on periodic dims)}; box: (3, 2) m; periodic: (3,) bool; face_width: m (default: one mean
    particle diameter). Returns {stress_tensor (3, 3) eq 7 as written, stress6 (6,) its symmetric
    part, stress6_kin (6,), grad (3, 3), bulk_density, packing_fraction, n_particles, n_contacts
    (contacts with weight > 0)}; stresses in Pa.
    """
    box, periodic = np.asarray(box, dtype=float), np.asarray(periodic, dtype=bool)
    cell.check_inside(box)
    x = _wrap(np.column_stack([atoms["x"], atoms["y"], atoms["z"]]), box, periodic)
    v = np.column_stack([atoms["vx"], atoms["vy"], atoms["vz"]])
    radius, mass = np.asarray(atoms["radius"], float), np.asarray(atoms["mass"], float)
    if face_width is None:
        face_width = 2.0 * radius.mean()
    in_cell = np.all((x >= cell.lo) & (x < cell.hi), axis=1)

    atom_ids = np.asarray(atoms["id"]).astype(np.int64)
    i1, i2 = _lookup(atom_ids, np.concatenate([contacts["id1"], contacts["id2"]]).astype(np.int64)).reshape(2, -1)
    if "dx" in contacts:
        d = np.column_stack([contacts["dx"], contacts["dy"], contacts["dz"]])
    else:
        length = box[:, 1] - box[:, 0]
        d = x[i1] - x[i2]
        d -= np.where(periodic, length * np.round(d / length), 0.0)
    f = np.column_stack([contacts["fx"], contacts["fy"], contacts["fz"]])
    if "ftx" in contacts:
        f = f + np.column_stack([contacts["ftx"], contacts["fty"], contacts["ftz"]])
    weight = 0.5 * (in_cell[i1].astype(float) + in_cell[i2])

    stress = contact_stress(d, f, weight, cell.volume)
    bulk, packing = cell_density(x, radius, mass, cell, box, periodic)
    return {
        "stress_tensor": stress,
        "stress6": tensor6(stress),
        "stress6_kin": tensor6(kinetic_stress(mass[in_cell], v[in_cell], cell.volume)),
        "grad": velocity_gradient(x, v, cell, box, periodic, face_width),
        "bulk_density": bulk,
        "packing_fraction": packing,
        "n_particles": int(in_cell.sum()),
        "n_contacts": int(np.count_nonzero(weight)),
    }


class StrainIntegrator:
    """Strains (eqs 8-9) by the trapezoid rule over frames, compressive positive, order COMPONENTS:

    eps6_k = eps6_{k-1} + (rate6(G_k) + rate6(G_{k-1})) / 2 (t_k - t_{k-1}), eps6_0 = 0, with
    rate6 = :func:`strain_rate6` (engineering shears). Times must increase strictly.
    """

    def __init__(self):
        self.time = None
        self.rate6 = None
        self.eps6 = np.zeros(6)

    def add(self, time_s, grad):
        """Add the frame at ``time_s`` with velocity gradient ``grad`` (3, 3); return eps6 (a copy)."""
        rate = strain_rate6(np.asarray(grad, dtype=float))
        if self.time is not None:
            if not time_s > self.time:
                raise InputError(f"frame times must increase: {time_s} s after {self.time} s")
            self.eps6 = self.eps6 + 0.5 * (rate + self.rate6) * (time_s - self.time)
        self.time, self.rate6 = time_s, rate
        return self.eps6.copy()
