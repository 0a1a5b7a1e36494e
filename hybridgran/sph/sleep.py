"""Settled particles put to sleep: a skip for the late collapse, where most of the deposit is still.

A granular particle that has moved slower than v_s for ``n_quiet`` consecutive steps, with no
neighbour faster than v_s, falls asleep: its velocity, velocity gradient and acceleration are set
to zero and the step leaves it out (velocity gradient, law update, momentum equation, drift), while
its frozen position, bulk density and stress keep acting on its awake neighbours. It wakes as soon
as a neighbour moves faster than v_s. This is the deactivation of rigid-body and DEM engines
(bodies below a velocity threshold for a time are taken out of the integration until touched).

The state is one counter per particle, ``quiet`` (steps in a row below v_s): asleep when it has
reached ``n_quiet``. v_s defaults to 1 mm/s: a deposit in which every particle moved that fast would
hold a kinetic energy of v_s^2 / (2 g dz) ~ 5e-6 of the potential energy released by a mean drop dz
of 10 mm, 20 times below the at-rest criterion (1e-4).
"""
import numba
import numpy as np

from hybridgran.sph.jit import PARALLEL
from hybridgran.sph.neighbours import INDEX_MASK


@numba.njit(**PARALLEL)
def update_sleep(nf, vel, grad, acc, nbr, nnb, quiet, n_quiet, v_sleep):
    """One step of the bookkeeping over granular particles i < nf (wall dummies never sleep);
    returns how many fell asleep or woke. Rows may hold quasi-3-D image bits (masked off)."""
    v2 = v_sleep * v_sleep
    dim = vel.shape[1]
    changes = 0
    for i in numba.prange(nf):
        fast = False
        for k in range(nnb[i]):
            j = nbr[i, k] & INDEX_MASK
            if j < nf:
                s2 = 0.0
                for a in range(dim):
                    s2 += vel[j, a] * vel[j, a]
                if s2 > v2:
                    fast = True
                    break
        if quiet[i] >= n_quiet:
            if fast:
                quiet[i] = 0
                changes += 1
            continue
        own = 0.0
        for a in range(dim):
            own += vel[i, a] * vel[i, a]
        if own >= v2 or fast:
            quiet[i] = 0
            continue
        quiet[i] += 1
        if quiet[i] >= n_quiet:
            changes += 1
            vel[i, :] = 0.0
            grad[i, :] = 0.0
            acc[i, :] = 0.0
    return changes


def awake_indices(quiet, n_quiet):
    """Indices of the granular particles awake (int64, ascending: the cell-sorted order)."""
    return np.flatnonzero(quiet < n_quiet).astype(np.int64)
