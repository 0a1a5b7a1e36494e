"""The law's Numba-callable form: A1..A6 and the stress of eqs 1-6 from a :class:`LawArrays`.

The functional form and sign convention are described in :mod:`hybridgran.constitutive.lawfile`.
Compiled with :data:`hybridgran.jit.STRICT` (no fast-math): the secant's small-strain limit and
``expm1`` must keep IEEE semantics.
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from hybridgran.jit import STRICT as JIT


class LawArrays(NamedTuple):
    """Plain-array form of a law, passed to Numba kernels.

    coef: (2 branches, 6, N_STRAIN_SCALES, 2); scales: (2, N_STRAIN_SCALES) strain scales of the
    normal (row 0) and shear (row 1) terms; density clamped to [rho_lo, rho_hi] (the data's range).
    """

    coef: np.ndarray
    scales: np.ndarray
    rho_lo: float
    rho_hi: float
    e_min_normal: float  # the data's strain ranges (the law is smooth beyond them, but unfitted)
    e_max_normal: float
    e_min_shear: float
    e_max_shear: float


@numba.njit(**JIT)
def secant_basis(scale, e):
    """(1 - exp(-e/scale))/e, the secant of one saturating exponential; 1/scale (its limit) at e = 0."""
    x = e / scale
    return -math.expm1(-x) / e if x > 1e-12 else 1.0 / scale


@numba.njit(**JIT)
def density_weight(law, rho_b):
    """t of the linear density interpolation: 0 at rho_lo, 1 at rho_hi, rho_b clamped to the range."""
    rho = min(max(rho_b, law.rho_lo), law.rho_hi)
    return (rho - law.rho_lo) / (law.rho_hi - law.rho_lo) if law.rho_hi > law.rho_lo else 0.5


@numba.njit(**JIT)
def _secant(c, scales, e, t):
    """F(e)/e for F = sum_i (1 - exp(-e/e_i)) (c_i0 (1 - t) + c_i1 t); finite (the modulus) at e = 0."""
    total = 0.0
    for i in range(c.shape[0]):
        total += secant_basis(scales[i], e) * (c[i, 0] * (1.0 - t) + c[i, 1] * t)
    return total


@numba.njit(**JIT)
def scalar_strains(strain):
    """(e_n, e_s): norms of the normal and engineering-shear parts of a strain 6-vector."""
    e_n = math.sqrt(strain[0] ** 2 + strain[1] ** 2 + strain[2] ** 2)
    e_s = math.sqrt(strain[3] ** 2 + strain[4] ** 2 + strain[5] ** 2)
    return e_n, e_s


@numba.njit(**JIT)
def law_secant(law, k, e, rho_b, branch):
    """A_k = F_k(e, rho_b) / e: coefficient k (SI) at scalar strain e and bulk density rho_b (kg/m3).

    The density is clamped to the law's valid range: the fit says nothing outside it.
    """
    return _secant(law.coef[branch, k], law.scales[0 if k < 2 else 1], e, density_weight(law, rho_b))


@numba.njit(**JIT)
def law_coefficients(law, e_n, e_s, rho_b, branch, out):
    """Fill out[0..5] with A1..A6 (SI) at scalar strains (e_n, e_s) and bulk density rho_b (kg/m3)."""
    for k in range(6):
        out[k] = law_secant(law, k, e_n if k < 2 else e_s, rho_b, branch)


@numba.njit(**JIT)
def law_stress(law, strain, rho_b, branch, out):
    """Eqs 1-6: fill out (6,) with the stress (Pa, compressive positive) at a strain 6-vector."""
    a = np.empty(6)
    e_n, e_s = scalar_strains(strain)
    law_coefficients(law, e_n, e_s, rho_b, branch, a)
    exx, eyy, ezz, gxy, gyz, gzx = strain[0], strain[1], strain[2], strain[3], strain[4], strain[5]
    out[0] = a[0] * exx + a[1] * (eyy + ezz) + a[2] * (gxy + gzx)
    out[1] = a[0] * eyy + a[1] * (exx + ezz) + a[2] * (gxy + gyz)
    out[2] = a[0] * ezz + a[1] * (eyy + exx) + a[2] * (gzx + gyz)
    p = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    out[3] = (a[3] * gxy + a[4] * gzx + a[5] * gyz) * p
    out[4] = (a[3] * gyz + a[4] * gxy + a[5] * gzx) * p
    out[5] = (a[3] * gzx + a[4] * gyz + a[5] * gxy) * p


@numba.njit(**JIT)
def law_elastic_moduli(law, rho_b):
    """Small-strain loading moduli at rho_b: A1, A2 in Pa and A4 (shear modulus over P, -).

    Secant moduli at a strain inside the data for every density (the geometric middle of the valid
    strain range), not the e -> 0 limit: the smallest strains are resolved only in the densest
    packings, so the limit is an extrapolation the fit does not constrain.
    """
    e_n = math.sqrt(law.e_min_normal * law.e_max_normal)
    e_s = math.sqrt(law.e_min_shear * law.e_max_shear)
    return law_secant(law, 0, e_n, rho_b, 0), law_secant(law, 1, e_n, rho_b, 0), law_secant(law, 3, e_s, rho_b, 0)


@numba.njit(**JIT)
def law_mobilised_friction(law, e_s, rho_b):
    """tau/P the law mobilises in loading at accumulated shear strain e_s (F4 of the loading branch)."""
    return law_secant(law, 3, e_s, rho_b, 0) * e_s
