"""Wall (dummy) particles of the collapse box: a floor and left/right side walls, each several
layers of fixed particles on the bed's lattice (Adami, Hu & Adams 2012, JCP 231, 7057).

Geometry (x horizontal, z vertical, m): the column occupies 0 <= x <= width, 0 <= z <= height; the
left wall face is x = 0, the right x = width, the floor z = 0. ``floor_span`` says how far the floor
runs: from the wall that stays (one-sided), centred on the column (two-sided), or under the column
only (nothing removed).
"""

import math

import numpy as np

from hybridgran.sph.kernels.equations2d import FLOOR, LEFT, RIGHT

WALL_NAMES = {"floor": FLOOR, "left": LEFT, "right": RIGHT}


def n_layers(support, spacing):
    """Layers of dummies needed for a full kernel support behind a wall face."""
    return int(math.ceil(support / spacing - 1e-9))


def wall_particles(spacing, n_columns, wall_height, span, layers):
    """(positions (M, 2), wall ids (M,)) of the floor and both side walls.

    Floor dummies sit on the bed's lattice x = (i + 1/2) spacing, extended ``layers`` beyond both
    ends of the span and chosen symmetric about the column centre when the span is; side walls run
    from the floor face up to ``wall_height``."""
    x_lo, x_hi = span
    i_lo = int(math.floor(x_lo / spacing + 1e-9)) - layers
    i_hi = int(math.ceil(x_hi / spacing - 1e-9)) - 1 + layers
    centre = 0.5 * (n_columns - 1)
    if abs((x_lo + x_hi) / 2 - n_columns * spacing / 2) < 1e-9 * max(1.0, abs(x_hi)):
        half = max(centre - i_lo, i_hi - centre)
        i_lo, i_hi = int(round(centre - half)), int(round(centre + half))
    ix = np.arange(i_lo, i_hi + 1)
    fl = [np.column_stack([(ix + 0.5) * spacing, np.full(len(ix), -(k + 0.5) * spacing)]) for k in range(layers)]
    nz = int(math.ceil(wall_height / spacing))
    iz = np.arange(nz)
    left = [np.column_stack([np.full(nz, -(k + 0.5) * spacing), (iz + 0.5) * spacing]) for k in range(layers)]
    right = [
        np.column_stack([np.full(nz, (n_columns + k + 0.5) * spacing), (iz + 0.5) * spacing]) for k in range(layers)
    ]
    pos = np.vstack(fl + left + right)
    ids = np.concatenate([np.full(len(ix) * layers, FLOOR), np.full(nz * layers, LEFT), np.full(nz * layers, RIGHT)])
    return pos, ids.astype(np.int64)


def extrude_over_depth(pos, ids, layers, spacing_y):
    """Quasi-3-D: x-z points (M, 2) repeated over ``layers`` depth layers y = (k + 1/2) spacing_y,
    as (M layers, 3) points (x, y, z) and their ids."""
    out = [np.column_stack([pos[:, 0], np.full(len(pos), (k + 0.5) * spacing_y), pos[:, 1]]) for k in range(layers)]
    return np.vstack(out), np.tile(ids, layers)
