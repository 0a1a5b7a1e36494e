"""Settled particles put to sleep: a skip for the late collapse, where most of the deposit is still.

A granular particle that has moved slower than v_s for ``n_quiet`` consecutive steps, with no
neighbour faster than v_s, falls asleep: its velocity, velocity gradient and acceleration are set
to zero and the step leaves it out (velocity gradient, law update, momentum equation, drift), while
its frozen position, bulk density and stress keep acting on its awake neighbours. It wakes as soon
as a neighbour moves faster than v_s. This is the deactivation of rigid-body and DEM engines
(bodies below a velocity threshold for a time are taken out of the integration until touched).

The state is one counter per particle, ``quiet`` (steps in a row below v_s): asleep when it has
reached ``n_quiet``. The neighbour table gives a sleeper no row (nothing reads it; the awake rows
list it, so it is found and woken); one woken gets its row filled as of the last build
(:meth:`NeighbourList.fill_rows`), so the table stays valid as a whole. The wall dummies with no
awake neighbour are not extrapolated (:func:`dummies_read`). v_s defaults to 1 mm/s: a deposit in
which every particle moved that fast would hold a kinetic energy of v_s^2 / (2 g dz) ~ 5e-6 of the
potential energy released by a mean drop dz of 10 mm, 20 times below the at-rest criterion (1e-4).
"""

import numba
import numpy as np

from hybridgran.jit import JIT, PARALLEL
from hybridgran.sph.kernels.neighbours import INDEX_MASK


@numba.njit(**PARALLEL)
def mark_near_moving(nf, vel, nbr, nnb, active, v2, near):
    """near[j] = 1 for every granular j in the row of an awake particle faster than v_s (rows are
    symmetric, so j then has a fast neighbour); the writes of the same value may race harmlessly."""
    dim = vel.shape[1]
    near[:] = 0
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        own = 0.0
        for a in range(dim):
            own += vel[i, a] * vel[i, a]
        if own >= v2:
            for k in range(nnb[i]):
                j = nbr[i, k] & INDEX_MASK
                if j < nf:
                    near[j] = 1


@numba.njit(**PARALLEL)
def update_sleep(nf, vel, grad, acc, nbr, nnb, active, quiet, n_quiet, v_sleep, near):
    """One step of the bookkeeping over the granular particles i < nf (wall dummies never sleep):
    only the rows of the awake movers are read. Returns (how many fell asleep or woke, how many of
    those woke without a neighbour row, which must be filled before the next step)."""
    v2 = v_sleep * v_sleep
    dim = vel.shape[1]
    mark_near_moving(nf, vel, nbr, nnb, active, v2, near)
    changes = 0
    rowless = 0
    for i in numba.prange(nf):
        if quiet[i] >= n_quiet:
            if near[i]:
                quiet[i] = 0
                changes += 1
                if nnb[i] == 0:
                    rowless += 1
            continue
        own = 0.0
        for a in range(dim):
            own += vel[i, a] * vel[i, a]
        if own >= v2 or near[i]:
            quiet[i] = 0
            continue
        quiet[i] += 1
        if quiet[i] >= n_quiet:
            changes += 1
            for a in range(dim):
                vel[i, a] = 0.0
                acc[i, a] = 0.0
            grad[i, :] = 0.0
    return changes, rowless


def asleep_mask(quiet, n_quiet):
    """True for the granular particles asleep."""
    return quiet >= n_quiet


@numba.njit(**JIT)
def awake_set(quiet, n_quiet, art):
    """(indices of the granular particles awake, int64 ascending: the cell-sorted order; whether a
    sleeper carries artificial stress, which its awake neighbours must then still feel)."""
    n = quiet.shape[0]
    out = np.empty(n, np.int64)
    m = 0
    tension = False
    for i in range(n):
        if quiet[i] < n_quiet:
            out[m] = i
            m += 1
        elif not tension:
            for a in range(art.shape[1]):
                if art[i, a] != 0.0:
                    tension = True
    return out[:m].copy(), tension


@numba.njit(**JIT)
def dummies_read(nf, n, nbr, nnb, quiet, n_quiet):
    """Indices of the wall dummies d >= nf with an awake granular particle in their row: the only
    dummies whose extrapolated velocity and stress an awake particle reads (rows are symmetric; a
    dummy row holds plain indices of granular particles). The others keep stale values until one of
    their neighbours wakes, and nothing reads them meanwhile."""
    out = np.empty(n - nf, np.int64)
    m = 0
    for d in range(nf, n):
        for k in range(nnb[d]):
            if quiet[nbr[d, k]] < n_quiet:
                out[m] = d
                m += 1
                break
    return out[:m].copy()
