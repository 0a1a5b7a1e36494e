"""The Wendland C2 smoothing kernel (Wendland 1995; Dehnen & Aly 2012, MNRAS 425, 1068), support 2h.

    W(r, h) = alpha_d (1 - q/2)^4 (2q + 1),  q = r/h <= 2,
    alpha_2 = 7 / (4 pi h^2),  alpha_3 = 21 / (16 pi h^3),
    dW/dr   = -5 alpha_d q (1 - q/2)^3 / h.

It is positive definite, so it does not suffer the pairing instability of the cubic spline at the
neighbour numbers used here (h = hfac * spacing, hfac ~ 1.3). The dimension is a specialisation:
``w2``/``dw2`` for 2-D plane strain, ``w3``/``dw3`` for quasi-3-D; the pair loops use the
branch-free form (dW/dr)/r = k t^3, t = max(1 - q/2, 0) (:func:`support_factor`).
"""

import math

import numba

from hybridgran.jit import JIT

SUPPORT = 2.0  # kernel radius in units of h


@numba.njit(**JIT)
def w2(r, h):
    """2-D Wendland C2, 1/m^2."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return 7.0 / (4.0 * math.pi * h * h) * t * t * t * t * (2.0 * q + 1.0)


@numba.njit(**JIT)
def dw2(r, h):
    """dW/dr of the 2-D Wendland C2, 1/m^3 (negative inside the support)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return -5.0 * 7.0 / (4.0 * math.pi * h * h * h) * q * t * t * t


@numba.njit(**JIT)
def w3(r, h):
    """3-D Wendland C2, 1/m^3."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return 21.0 / (16.0 * math.pi * h * h * h) * t * t * t * t * (2.0 * q + 1.0)


@numba.njit(**JIT)
def dw3(r, h):
    """dW/dr of the 3-D Wendland C2, 1/m^4."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return -5.0 * 21.0 / (16.0 * math.pi * h**4) * q * t * t * t


@numba.njit(**JIT)
def wendland_shape(q):
    """(1 - q/2)^4 (2q + 1), zero for q >= 2: W(r) = W(0) wendland_shape(r / h) in 2-D and 3-D.

    The loops that need W call this with W(0) and 1/h hoisted out: a ``w2(r, h)``/``w3(r, h)`` per
    entry compiled to code that differed by an ulp between a process that compiled the kernels and
    one that loaded them from Numba's cache (the normalisation reassociated differently), and the
    first run after an install then took another round-off path than the later ones."""
    t = max(1.0 - 0.5 * q, 0.0)
    return t * t * t * t * (2.0 * q + 1.0)


@numba.njit(**JIT)
def support_factor(rr2, inv_h):
    """t = max(1 - q/2, 0) at squared distance rr2, q = r/h: zero outside the support, so a pair
    loop needs no branch for the entries of a Verlet skin."""
    return max(1.0 - 0.5 * math.sqrt(rr2) * inv_h, 0.0)


@numba.njit(**JIT)
def wendland3_gradient_factor(h):
    """k with (dW/dr) / r = k t^3 for the 3-D Wendland C2, t = 1 - q/2 (1/m^5)."""
    return -5.0 * 21.0 / (16.0 * math.pi * h**5)


@numba.njit(**JIT)
def wendland2_gradient_factor(h):
    """k with (dW/dr) / r = k t^3 for the 2-D Wendland C2, t = 1 - q/2 (1/m^4)."""
    return -5.0 * 7.0 / (4.0 * math.pi * h**4)
