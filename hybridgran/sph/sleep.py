"""Settled particles put to sleep: a skip for the late collapse, where most of the deposit is still.

A granular particle that has moved slower than v_s for ``n_quiet`` consecutive steps, with no
neighbour faster than v_s, falls asleep: its velocity, velocity gradient and acceleration are set
to zero and the step leaves it out (velocity gradient, law update, momentum equation, drift), while
its frozen position, bulk density and stress keep acting on its awake neighbours. It wakes as soon
as a neighbour moves faster than v_s. This is the deactivation of rigid-body and DEM engines
(bodies below a velocity threshold for a time are taken out of the integration until touched).

The state is one counter per particle, ``quiet`` (steps in a row below v_s): asleep when it has
reached ``n_quiet``. The neighbour table gives a sleeper a row only where an awake particle lists it
(:func:`hybridgran.sph.neighbours.fill_neighbours`); one woken without a row gets it filled as of
the last build (:meth:`NeighbourList.fill_rows`). v_s defaults to 1 mm/s: a deposit in which every particle moved that fast would
hold a kinetic energy of v_s^2 / (2 g dz) ~ 5e-6 of the potential energy released by a mean drop dz
of 10 mm, 20 times below the at-rest criterion (1e-4).
"""
import numba
import numpy as np

from hybridgran.sph.jit import PARALLEL
from hybridgran.sph.neighbours import INDEX_MASK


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


def awake_indices(quiet, n_quiet):
    """Indices of the granular particles awake (int64, ascending: the cell-sorted order)."""
    return np.flatnonzero(~asleep_mask(quiet, n_quiet)).astype(np.int64)
