"""How much of a run the law was evaluated outside the data it was fitted to (:class:`LawRangeTally`).

The law is a fit over the DEM's bulk densities and strains (its ``valid_range``). The SPH clamps the
density to that range before it evaluates the law (:mod:`hybridgran.sph.kernels.constitutive`), so a
bed outside it runs on the law of the nearest edge without failing: the tally counts the
particle-steps where that happened, for summary.json and one warning. The law sees a particle's
accumulated shear strain (its friction F4) and fixed strains for the moduli, so the shear strain is
counted beyond the top of the valid shear-strain range (below the bottom the law is its
small-strain limit); the normal strain does not enter the update.
"""

import math
import warnings

from hybridgran.errors import LawRangeWarning
from hybridgran.sph.kernels.checks import law_range_scan


class LawRangeTally:
    """Particle-steps with the density outside the law's valid range, or the shear strain beyond it."""

    FIELDS = ("steps", "density_outside", "rho_min", "rho_max", "strain_beyond", "strain_max")

    def __init__(self, law_arrays):
        self.rho_lo, self.rho_hi = law_arrays.rho_lo, law_arrays.rho_hi
        self.e_lo, self.e_hi = law_arrays.e_min_shear, law_arrays.e_max_shear
        self.steps = 0  # particle-steps scanned (the awake particles of each step)
        self.density_outside = 0
        self.rho_min, self.rho_max = math.inf, -math.inf
        self.strain_beyond = 0
        self.strain_max = 0.0

    def add(self, active, rho, e_acc):
        """Count the particles ``active`` at the densities and strains the law is about to see."""
        n_rho, r_min, r_max, n_strain, e_max = law_range_scan(active, rho, e_acc, self.rho_lo, self.rho_hi, self.e_hi)
        self.steps += len(active)
        self.density_outside += int(n_rho)
        self.rho_min, self.rho_max = min(self.rho_min, r_min), max(self.rho_max, r_max)
        self.strain_beyond += int(n_strain)
        self.strain_max = max(self.strain_max, e_max)

    @property
    def clamped_fraction(self):
        return self.density_outside / self.steps if self.steps else 0.0

    def summary(self):
        """The summary.json keys (fractions of the particle-steps; ranges [lo, hi])."""
        seen = self.steps > 0
        return {
            "law_clamped_fraction": self.clamped_fraction,
            "law_density_range_kgm3": [self.rho_lo, self.rho_hi],
            "law_density_visited_kgm3": [self.rho_min, self.rho_max] if seen else None,
            "law_shear_strain_beyond_fraction": self.strain_beyond / self.steps if seen else 0.0,
            "law_shear_strain_range": [self.e_lo, self.e_hi],
            "law_shear_strain_visited_max": self.strain_max if seen else None,
        }

    def warn(self, law_path=""):
        """One LawRangeWarning when any particle-step was clamped."""
        if not self.density_outside:
            return
        warnings.warn(
            LawRangeWarning(
                f"law {law_path or '(given)'}: the bulk density was outside the law's valid range "
                f"[{self.rho_lo:.0f}, {self.rho_hi:.0f}] kg/m3 in {self.density_outside} of {self.steps} "
                f"particle-steps ({self.clamped_fraction:.1%}; densities seen {self.rho_min:.0f}-{self.rho_max:.0f} "
                f"kg/m3), where the law was evaluated at the range's edge: calibrate a law whose density range "
                f"covers the bed"
            ),
            stacklevel=2,
        )

    def state(self):
        return {name: getattr(self, name) for name in self.FIELDS}

    def restore(self, state):
        for name in self.FIELDS:
            setattr(self, name, state[name])
