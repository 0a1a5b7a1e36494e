"""Cell-list neighbour search (Numba) with a Verlet skin and a fixed-capacity neighbour table.

Points are binned into square cells of side ``r_list / CELL_SPLIT`` (``r_list = support + skin``)
by a counting sort; each particle's neighbours are then found in the (2 CELL_SPLIT + 1)^2 surrounding
cells: with half-size cells 5 x 5 of them, an area of 6.25 r_list^2 searched instead of the 9 of
3 x 3 full-size cells (30 % fewer candidate pairs). The table ``nbr[i, :nnb[i]]``
holds them; like jax-md's neighbour lists it reports overflow (a count larger than the capacity)
instead of failing, and the Python side enlarges the table and rebuilds. The list is valid while the
two largest displacements since the build add up to less than the skin (:func:`approach_bound`);
past that it is checked exactly before it is rebuilt: a pair missing from the table can have come
within the support only if one of the two moved more than half the skin, so the rows of those
particles are compared with their neighbours now (:func:`rows_cover`). A stream sliding over a bed
at rest keeps its table about twice as long that way: its particles move together.

Rows of wall (dummy) points, i >= n_moving, hold only moving neighbours: dummies only need the
fluid around them (for the extrapolation of Adami et al. 2012), never each other.

Quasi-3-D (``mirror_depth`` W > 0): points are (x, y, z) with y across a channel 0 <= y <= W whose
front and back walls are mirror planes (Libersky et al. 1993 ghost particles, generated on the fly,
never stored). Cells are columns in the x-z plane (the particle order the solver re-sorts by), each
cut into slices of y of the same width, so that a row searches only the slices within the list
radius of its particle, or of its mirror images, across the depth: with many layers across the
channel the support spans only a part of it, and whole columns would make a build's cost per
particle grow with the layer count. An entry of a row is
``j | image << IMAGE_SHIFT`` (bit fields: an integer division per pair would cost as much as the
kernel) with image 0 the point itself, 1 its mirror y -> -y, 2 its mirror y -> 2W - y, each kept
only if its 3-D distance is within the list radius (a particle's own mirrors included).
Dummy rows hold direct moving neighbours only.
"""

import math

import numba
import numpy as np

from hybridgran.jit import JIT, PARALLEL

# int32 entries (half the memory and bandwidth of int64 in the pair loops): 29 bits of particle index
# (5.4e8 particles; scenes are capped at 5e6) and 2 bits of image
IMAGE_SHIFT = 29
INDEX_MASK = (1 << IMAGE_SHIFT) - 1
CELL_SPLIT = 2  # cells per list radius


@numba.njit(**JIT)
def bin_points(pos, cell_size):
    """Counting sort of points (N, 2) or (N, 3) into square columns in the x-z plane (the first and
    last coordinates), (N, 3) points also into slices of y of the same width within each column:
    (column of each point, start offsets of each (column, slice) bin, sorted order, grid (ncx, ncz,
    ny, lo_y)); bin b = column * ny + slice. The grid spans the points' extent (found here: numpy's
    column-wise min/max of a 12,000-point table took 0.5 ms)."""
    n = pos.shape[0]
    zc = pos.shape[1] - 1
    lo_x = hi_x = pos[0, 0] if n else 0.0
    lo_z = hi_z = pos[0, zc] if n else 0.0
    lo_y = hi_y = pos[0, 1] if n and zc == 2 else 0.0
    for i in range(n):
        lo_x = min(lo_x, pos[i, 0])
        hi_x = max(hi_x, pos[i, 0])
        lo_z = min(lo_z, pos[i, zc])
        hi_z = max(hi_z, pos[i, zc])
        if zc == 2:
            lo_y = min(lo_y, pos[i, 1])
            hi_y = max(hi_y, pos[i, 1])
    lo_x -= 1e-12
    lo_z -= 1e-12
    lo_y -= 1e-12
    ncx = max(1, int(math.ceil((hi_x + 1e-12 - lo_x) / cell_size)))
    ncz = max(1, int(math.ceil((hi_z + 1e-12 - lo_z) / cell_size)))
    ny = max(1, int(math.ceil((hi_y + 1e-12 - lo_y) / cell_size)))
    grid = (ncx, ncz, ny, lo_y, cell_size)
    cell = np.empty(n, np.int64)
    start = np.zeros(ncx * ncz * ny + 1, np.int64)
    for i in range(n):
        cx = min(max(int((pos[i, 0] - lo_x) / cell_size), 0), ncx - 1)
        cz = min(max(int((pos[i, zc] - lo_z) / cell_size), 0), ncz - 1)
        cell[i] = cx + ncx * cz
        start[_bin(pos, i, cell, grid) + 1] += 1
    for b in range(ncx * ncz * ny):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        b = _bin(pos, i, cell, grid)  # recomputed, not stored: a build allocates no more than it returns
        order[fill[b]] = i
        fill[b] += 1
    return cell, start, order, grid


@numba.njit(**JIT)
def _bin(pos, i, cell, grid):
    """Bin of point i: its column's slice of y ((N, 3) points; the column itself for (N, 2))."""
    if pos.shape[1] == 2:
        return cell[i]
    ny, lo_y, size = grid[2], grid[3], grid[4]
    return cell[i] * ny + min(max(int((pos[i, 1] - lo_y) / size), 0), ny - 1)


@numba.njit(**JIT)
def _slices(lo, hi, grid):
    """The y-slices (first, last + 1) of ``grid`` that can hold points with lo < y < hi."""
    ny, lo_y, size = grid[2], grid[3], grid[4]
    first = int(math.floor((lo - lo_y) / size))
    last = int(math.floor((hi - lo_y) / size))
    if last < 0 or first >= ny:
        return 0, 0
    return max(first, 0), min(last, ny - 1) + 1


@numba.njit(**JIT)
def _row(i, pos, n_moving, cell, start, order, grid, r2, depth, row):
    """Fill ``row`` (1-D, the capacity long) with point i's neighbours closer than sqrt(r2), found in
    the columns within CELL_SPLIT of its own, in the y-slices that it or its mirror images reach;
    returns their count (may exceed the capacity). ``depth`` > 0: (N, 3) points between the mirror
    planes, a moving point's entries encoding the image; else (N, 2) points, entries plain indices."""
    cap = row.shape[0]
    zc = pos.shape[1] - 1
    ncx, ncz, ny = grid[0], grid[1], grid[2]
    c = cell[i]
    cx = c % ncx
    cz = c // ncx
    k = 0
    moving = i < n_moving
    n_img = 3 if depth > 0.0 and moving else 1
    first, last = _row_slices(pos[i, 1] if depth > 0.0 else 0.0, math.sqrt(r2), depth, n_img, grid)
    for dz in range(-CELL_SPLIT, CELL_SPLIT + 1):
        z = cz + dz
        if z < 0 or z >= ncz:
            continue
        for dx in range(-CELL_SPLIT, CELL_SPLIT + 1):
            x = cx + dx
            if x < 0 or x >= ncx:
                continue
            cc = (x + ncx * z) * ny
            for s in range(start[cc + first], start[cc + last]):
                j = order[s]
                if not moving and j >= n_moving:
                    continue
                ddx = pos[i, 0] - pos[j, 0]
                ddz = pos[i, zc] - pos[j, zc]
                d2 = ddx * ddx + ddz * ddz
                if d2 >= r2:
                    continue
                for img in range(n_img):
                    if img == 0:
                        if j == i:
                            continue
                        dy = pos[i, 1] - pos[j, 1] if depth > 0.0 else 0.0
                    elif img == 1:
                        dy = pos[i, 1] + pos[j, 1]
                    else:
                        dy = pos[i, 1] + pos[j, 1] - 2.0 * depth
                    if d2 + dy * dy < r2:
                        if k < cap:
                            row[k] = j | (img << IMAGE_SHIFT)
                        k += 1
    return k


@numba.njit(**JIT)
def _row_slices(yi, r, depth, n_img, grid):
    """The y-slices (first, last + 1) holding every point whose image (n_img of them: y_j, -y_j,
    2W - y_j) can lie within r of y_i: one run, as the direct window reaches the wall whose mirror
    is within r (all slices without mirrors)."""
    if depth <= 0.0:
        return 0, grid[2]
    first, last = _slices(yi - r, yi + r, grid)
    for img in range(1, n_img):
        lo = -yi - r if img == 1 else 2.0 * depth - yi - r
        f, e = _slices(lo, lo + 2.0 * r, grid)
        if e > f:
            first, last = min(first, f), max(last, e)
    return first, last


@numba.njit(**PARALLEL)
def fill_neighbours(pos, n_moving, cell, start, order, grid, r_list, depth, asleep, nbr, nnb):
    """Fill nbr (N, capacity) and nnb (N,); returns the largest neighbour count (> capacity: overflow).
    ``depth`` > 0: (N, 3) points between mirror planes, else (N, 2).

    ``asleep`` (n_moving,) or empty: a sleeping particle gets an empty row (nothing reads it while it
    sleeps); one woken before the next build gets its row then, as this build would have filled it
    (:meth:`NeighbourList.fill_rows`)."""
    n = pos.shape[0]
    r2 = r_list * r_list
    sleeping = asleep.shape[0] > 0
    for i in numba.prange(n):
        if sleeping and i < n_moving and asleep[i]:
            nnb[i] = 0
        else:
            nnb[i] = _row(i, pos, n_moving, cell, start, order, grid, r2, depth, nbr[i])
    return nnb.max() if n > 0 else 0


@numba.njit(**PARALLEL)
def fill_rows(rows, pos, n_moving, cell, start, order, grid, r_list, depth, nbr, nnb):
    """Fill the rows ``rows`` as the last build would have (``pos`` the positions of that build);
    returns the largest count (> capacity: overflow)."""
    r2 = r_list * r_list
    most = 0
    for k in numba.prange(rows.shape[0]):
        i = rows[k]
        nnb[i] = _row(i, pos, n_moving, cell, start, order, grid, r2, depth, nbr[i])
        most = max(most, nnb[i])
    return most


@numba.njit(**JIT)
def moved_more_than(pos, anchor, distance):
    """Indices of the points that moved more than ``distance`` since their anchor."""
    out = np.empty(pos.shape[0], np.int64)
    m = 0
    d2 = distance * distance
    for i in range(pos.shape[0]):
        s = 0.0
        for k in range(pos.shape[1]):
            s += (pos[i, k] - anchor[i, k]) ** 2
        if s > d2:
            out[m] = i
            m += 1
    return out[:m].copy()


@numba.njit(**PARALLEL)
def rows_cover(rows, pos, n_moving, cell, start, order, grid, r2, depth, nbr, nnb, stamp, scratch):
    """True if each row in ``rows`` lists every point (and mirror image) now closer than sqrt(r2) to
    its particle; the cells (``cell, start, order``) are of the current positions. The rows are dealt
    in turn to ``len(stamp)`` chunks run in parallel, each with its own ``stamp[c]`` (3 N + 1 int64,
    zero at first; marks the entries of the row being checked) and ``scratch[c]`` (the capacity)."""
    n_chunks = stamp.shape[0]
    covered = np.ones(n_chunks, np.bool_)
    for c in numba.prange(n_chunks):
        marks = stamp[c]
        for t in range(c, rows.shape[0], n_chunks):
            # marks[0] keeps the last mark used: never cleared
            if not _row_covers(
                rows[t],
                marks[0] + t + 1,
                marks,
                pos,
                n_moving,
                cell,
                start,
                order,
                grid,
                r2,
                depth,
                nbr,
                nnb,
                scratch[c],
            ):
                covered[c] = False
                break
        marks[0] += rows.shape[0]
    return covered.all()


@numba.njit(**JIT)
def _row_covers(i, mark, marks, pos, n_moving, cell, start, order, grid, r2, depth, nbr, nnb, row):
    """One row of :func:`rows_cover`: stamp row i's entries with ``mark``, then check that every point
    now within sqrt(r2) (found into ``row``) carries it."""
    for e in range(nnb[i]):
        v = nbr[i, e]
        marks[1 + 3 * (v & INDEX_MASK) + (v >> IMAGE_SHIFT)] = mark
    k = _row(i, pos, n_moving, cell, start, order, grid, r2, depth, row)
    if k > row.shape[0]:
        return False
    for e in range(k):
        v = row[e]
        if marks[1 + 3 * (v & INDEX_MASK) + (v >> IMAGE_SHIFT)] != mark:
            return False
    return True


NO_SLEEPERS = np.zeros(0, np.uint8)
FAST_FRACTION = 0.25  # past this share of particles moved more than half the skin, rebuild outright


class NeighbourList:
    """A rebuildable neighbour table over moving points followed by fixed wall points: 2-D, or
    quasi-3-D between mirror planes when ``mirror_depth`` > 0."""

    def __init__(self, r_support, skin, capacity=48, mirror_depth=0.0):
        self.r_support = float(r_support)
        self.skin = float(skin)
        self.mirror_depth = float(mirror_depth)
        self.capacity = int(capacity)
        self.nbr = None
        self.nnb = None
        self.anchor = None
        self.built = None
        self.n_builds = 0
        self.cell = None
        self._stamp = None  # per-chunk marks of the rows rows_cover checks (kept between calls, never cleared)

    @property
    def r_list(self):
        return self.r_support + self.skin

    def build(self, pos, n_moving, asleep=NO_SLEEPERS):
        """(Re)build the table for points pos (N, 2) or (N, 3), the first n_moving of which move;
        ``asleep`` (n_moving,) uint8 marks sleeping particles (:func:`fill_neighbours`)."""
        n = len(pos)
        cell, start, order, grid = self._bin(pos)
        while True:
            if self.nbr is None or self.nbr.shape != (n, self.capacity):
                self.nbr = np.empty((n, self.capacity), np.int32)
                self.nnb = np.empty(n, np.int64)
            most = fill_neighbours(
                pos, n_moving, cell, start, order, grid, self.r_list, self.mirror_depth, asleep, self.nbr, self.nnb
            )
            if most <= self.capacity:
                break
            self.capacity = int(most * 1.25) + 4
        # the positions of this build (rows filled later use them), in place: no second copy at a build
        if self.built is None or self.built.shape != pos.shape:
            self.built = np.empty_like(pos)
        self.built[:] = pos
        self.anchor = self.built[:n_moving]
        self.cell = cell
        self._bins = (cell, start, order, grid)
        self.n_builds += 1
        return self

    def fill_rows(self, rows, n_moving):
        """Give the rows ``rows`` (left empty for sleepers) their entries as of the last build, so the
        table stays valid as a whole; False if one overflows the capacity (then rebuild)."""
        cell, start, order, grid = self._bins
        most = fill_rows(
            rows, self.built, n_moving, cell, start, order, grid, self.r_list, self.mirror_depth, self.nbr, self.nnb
        )
        return most <= self.capacity

    def state(self):
        """The table as built (a checkpoint): a resumed run continues on the same rows in the same
        order, as a rebuild would change the pair sums' order and so the last bits of every sum."""
        if self.anchor is None:
            return None
        return {
            "capacity": self.capacity,
            "n_builds": self.n_builds,
            "n_moving": len(self.anchor),
            "nbr": self.nbr,
            "nnb": self.nnb,
            "built": self.built,
        }

    def restore(self, state):
        """Inverse of :meth:`state`; the cell binning is recomputed from the build's positions."""
        if state is None:
            return
        self.capacity, self.n_builds = int(state["capacity"]), int(state["n_builds"])
        self.nbr, self.nnb, self.built = state["nbr"], state["nnb"], state["built"]
        self.anchor = self.built[: int(state["n_moving"])]
        self._bins = self._bin(self.built)
        self.cell = self._bins[0]

    def needs_rebuild(self, pos, n_moving):
        if self.anchor is None or len(self.anchor) != n_moving or len(self.nnb) != len(pos):
            return True
        if n_moving == 0:
            return False
        if approach_bound(pos[:n_moving], self.anchor, self.mirror_depth > 0.0) <= self.skin:
            return False
        return not self.still_covers(pos, n_moving)

    def still_covers(self, pos, n_moving):
        """Whether every pair now within the support is in the table (the exact test behind
        :meth:`needs_rebuild`): only pairs with a particle that moved more than half the skin can be
        missing, so only those particles' rows are checked, against a binning of the positions now."""
        fast = moved_more_than(pos[:n_moving], self.anchor, 0.5 * self.skin)
        if len(fast) > FAST_FRACTION * n_moving:
            return False
        if len(fast) == 0:
            return True
        chunks = numba.get_num_threads()
        if self._stamp is None or self._stamp.shape != (chunks, 3 * len(pos) + 1) or self._stamp[:, 0].max() > 2**60:
            self._stamp = np.zeros((chunks, 3 * len(pos) + 1), np.int64)
        return rows_cover(
            fast,
            pos,
            n_moving,
            *self._bin(pos),
            self.r_support**2,
            self.mirror_depth,
            self.nbr,
            self.nnb,
            self._stamp,
            np.empty((chunks, self.capacity), np.int32),
        )

    def _bin(self, pos):
        """(cell, start, order, grid): the points binned into columns of the x-z plane (and slices of y)
        of side r_list / CELL_SPLIT (:func:`bin_points`)."""
        return bin_points(pos, self.r_list / CELL_SPLIT)


@numba.njit(**JIT)
def approach_bound(pos, anchor, mirrored):
    """The most any listed distance can have shrunk since the build: the two largest displacements
    summed (a pair closes by at most d_i + d_j; the fixed dummies by d_i alone), or, between mirror
    planes, twice the largest move across the depth if larger (a particle and its own image). One
    fast particle thus costs a rebuild only when it has used up nearly the whole skin, not half."""
    d1 = 0.0
    d2 = 0.0
    dy = 0.0
    for i in range(pos.shape[0]):
        d = 0.0
        for k in range(pos.shape[1]):
            d += (pos[i, k] - anchor[i, k]) ** 2
        if d > d1:
            d2 = d1
            d1 = d
        elif d > d2:
            d2 = d
        if mirrored:
            dy = max(dy, abs(pos[i, 1] - anchor[i, 1]))
    return max(math.sqrt(d1) + math.sqrt(d2), 2.0 * dy)
