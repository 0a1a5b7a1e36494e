"""Deposit measures shared by every collapse engine (SPH, LAMMPS, LIGGGHTS), so they report the same
numbers by the same definitions: runout, final height and angle of repose of a deposit.

x is measured from the wall that stays (one-sided) or from the centre line (two-sided); heights are
above the floor. All lengths in m.
"""

import math
from dataclasses import dataclass

import numpy as np

RUNOUT_HEIGHT_FRACTION = 0.02
ANGLE_BAND = (0.2, 0.8)
AT_REST_ENERGY_RATIO = 1e-4


def free_surface_profile(x, top, bin_width, x_max=None):
    """Free-surface height h(x): the highest particle top in bins of ``bin_width`` along x >= 0.

    x: (N,) distance from the wall (or centre line); top: (N,) z of each particle's top
    (DEM: z + radius, SPH: z + spacing/2). Returns (bin centres (M,), h (M,)); empty bins have h = 0.
    """
    x = np.asarray(x, float)
    top = np.asarray(top, float)
    if bin_width <= 0:
        raise ValueError("bin_width must be > 0")
    x_max = float(np.max(x)) + bin_width if x_max is None else float(x_max)
    n_bins = max(1, int(math.ceil(x_max / bin_width)))
    index = np.floor(x / bin_width).astype(np.int64)
    keep = (index >= 0) & (index < n_bins)
    h = np.zeros(n_bins)
    np.maximum.at(h, index[keep], top[keep])
    return (np.arange(n_bins) + 0.5) * bin_width, h


def runout(x_centres, h, initial_height):
    """First x (bin's outer edge) where h falls below 2 % of H0, scanning outward: the contiguous front.

    Returns (runout_m, n_bins_beyond) where n_bins_beyond counts occupied bins past the front
    (scattered grains that do not count toward the runout).
    """
    h = np.asarray(h)
    width = x_centres[1] - x_centres[0] if len(x_centres) > 1 else 2 * x_centres[0]
    low = np.nonzero(h < RUNOUT_HEIGHT_FRACTION * initial_height)[0]
    front = int(low[0]) if len(low) else len(h)
    beyond = int(np.count_nonzero(h[front:] >= RUNOUT_HEIGHT_FRACTION * initial_height))
    return float(front * width), beyond


def angle_of_repose(x_centres, h, final_height, front_m=None):
    """Slope (deg) of a least-squares line through profile points with 20 % <= h <= 80 % of the
    final height, on the contiguous deposit (x < front_m when given). NaN if fewer than 2 points."""
    x_centres = np.asarray(x_centres)
    h = np.asarray(h)
    lo, hi = ANGLE_BAND
    sel = (h >= lo * final_height) & (h <= hi * final_height)
    if front_m is not None:
        sel &= x_centres < front_m
    if np.count_nonzero(sel) < 2:
        return float("nan")
    slope = np.polyfit(x_centres[sel], h[sel], 1)[0]
    return float(math.degrees(math.atan(abs(slope))))


def is_at_rest(kinetic_energy_J, released_potential_J):
    """At rest: kinetic energy below 1e-4 of the potential energy released so far."""
    if released_potential_J <= 0:
        return False
    return kinetic_energy_J < AT_REST_ENERGY_RATIO * released_potential_J


@dataclass(frozen=True)
class Deposit:
    runout_m: float
    final_height_m: float
    angle_of_repose_deg: float
    n_bins_beyond_front: int

    def as_dict(self):
        return dict(self.__dict__)


def measure_deposit(x, top, bin_width, initial_height):
    """All deposit measures from particle positions (x from the wall/centre, top above the floor)."""
    xc, h = free_surface_profile(x, top, bin_width)
    front, beyond = runout(xc, h, initial_height)
    final_height = float(h.max()) if len(h) else 0.0
    angle = angle_of_repose(xc, h, final_height, front_m=front)
    return Deposit(front, final_height, angle, beyond)
