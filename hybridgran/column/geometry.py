"""The collapse's geometry, the same for every engine: where the floor lies and where x is measured from."""

from dataclasses import dataclass

import numpy as np


def floor_span(width, floor_length, removed):
    """(x_lo, x_hi) of the floor face for the walls that will be removed (m; the column on [0, width]).

    From the wall that stays over ``floor_length`` (at least the column's width), or centred on the
    column when both walls go; the column's own span when none goes. SPH and DEM lay the floor so.
    """
    removed = set(removed)
    if removed == {"right"}:
        return 0.0, max(floor_length, width)
    if removed == {"left"}:
        return min(width - floor_length, 0.0), width
    if removed == {"left", "right"}:
        half = 0.5 * max(floor_length, width)
        return 0.5 * width - half, 0.5 * width + half
    return 0.0, width


@dataclass(frozen=True)
class CollapseGeometry:
    """Where x is measured from and the scales of the deposit measures.

    kind: 'one-sided', 'two-sided' or 'static'; origin_x_m: the wall that stays or the centre line,
    in the engine's x; direction: +1 when the material spreads toward +x, -1 toward -x (ignored for
    two-sided, which folds |x - origin|); initial_width_m: L0 (column width, or half-width for
    two-sided); initial_height_m: H0; bin_width_m: the profile bin (SPH spacing, DEM diameter)."""

    kind: str
    origin_x_m: float
    direction: int
    initial_width_m: float
    initial_height_m: float
    bin_width_m: float

    @classmethod
    def for_box(cls, removed, column_width_m, column_height_m, bin_width_m, left_wall_x_m=0.0):
        """Geometry of a column standing on [left_wall_x, left_wall_x + width] with ``removed`` walls."""
        removed = set(removed)
        if removed == {"left", "right"}:
            return cls(
                "two-sided", left_wall_x_m + 0.5 * column_width_m, 1, 0.5 * column_width_m, column_height_m, bin_width_m
            )
        if removed == {"left"}:
            return cls("one-sided", left_wall_x_m + column_width_m, -1, column_width_m, column_height_m, bin_width_m)
        kind = "one-sided" if removed == {"right"} else "static"
        return cls(kind, left_wall_x_m, 1, column_width_m, column_height_m, bin_width_m)

    @property
    def aspect_ratio(self):
        return self.initial_height_m / self.initial_width_m

    def distance(self, x):
        """Distance from the wall that stays (or the centre line) of engine x coordinates."""
        x = np.asarray(x, float)
        if self.kind == "two-sided":
            return np.abs(x - self.origin_x_m)
        return self.direction * (x - self.origin_x_m)
