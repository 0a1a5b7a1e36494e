"""Dimension-free per-step scans of the SPH state (2-D and quasi-3-D arrays alike: the last column
of ``pos`` is the vertical): the time-step limits, the first sign of a blow-up and the particles outside
the law's data (:mod:`hybridgran.sph.lawrange`)."""

import math

import numba

from hybridgran.jit import JIT


@numba.njit(**JIT)
def step_limits(nf, c, vel, acc, grad):
    """(max c, max |u|, max |a|, max |div u|) over the granular particles i < nf; div u is the trace
    of the last step's velocity gradient (2-D rows dux/dx, dux/dz, duz/dx, duz/dz; 3-D 3 x 3)."""
    c_max = 0.0
    u2 = 0.0
    a2 = 0.0
    div = 0.0
    planar = grad.shape[1] == 4
    for i in range(nf):
        c_max = max(c_max, c[i])
        su = 0.0
        sa = 0.0
        for k in range(vel.shape[1]):
            su += vel[i, k] ** 2
            sa += acc[i, k] ** 2
        u2 = max(u2, su)
        a2 = max(a2, sa)
        trace = grad[i, 0] + grad[i, 3] if planar else grad[i, 0] + grad[i, 4] + grad[i, 8]
        div = max(div, abs(trace))
    return c_max, math.sqrt(u2), math.sqrt(a2), div


@numba.njit(**JIT)
def all_sound(nf, pos, vel, sig_s, acc, lo_x, hi_x, lo_z, hi_z, u_max):
    """True when :func:`first_bad` would find nothing, in one pass without early exits (it
    vectorises; the per-step price of the check is then ~0.05 ms on the paper bed rather than
    0.4 ms): a non-finite value anywhere makes the running sum non-finite."""
    dim = pos.shape[1]
    total = 0.0
    u2 = 0.0
    x_lo = math.inf
    x_hi = -math.inf
    z_lo = math.inf
    z_hi = -math.inf
    for i in range(nf):
        s = 0.0
        for k in range(sig_s.shape[1]):
            s += sig_s[i, k]
        su = 0.0
        for k in range(dim):
            s += acc[i, k] + pos[i, k]
            su += vel[i, k] * vel[i, k]
        total += s + su
        u2 = max(u2, su)
        x_lo = min(x_lo, pos[i, 0])
        x_hi = max(x_hi, pos[i, 0])
        z_lo = min(z_lo, pos[i, dim - 1])
        z_hi = max(z_hi, pos[i, dim - 1])
    inside = nf == 0 or (x_lo >= lo_x and x_hi <= hi_x and z_lo >= lo_z and z_hi <= hi_z)
    return math.isfinite(total) and u2 <= u_max * u_max and inside


@numba.njit(**JIT)
def first_bad(nf, pos, vel, sig_s, acc, lo_x, hi_x, lo_z, hi_z, u_max):
    """First problem in the state: (code, particle) with code 0 ok, 1 non-finite stress, 2 non-finite
    acceleration, 3 non-finite velocity or position, 4 speed above u_max, 5 outside the domain."""
    dim = pos.shape[1]
    for i in range(nf):
        for k in range(sig_s.shape[1]):
            if not math.isfinite(sig_s[i, k]):
                return 1, i
    for i in range(nf):
        for k in range(dim):
            if not math.isfinite(acc[i, k]):
                return 2, i
    for i in range(nf):
        for k in range(dim):
            if not (math.isfinite(vel[i, k]) and math.isfinite(pos[i, k])):
                return 3, i
    u2 = u_max * u_max
    for i in range(nf):
        s = 0.0
        for k in range(dim):
            s += vel[i, k] ** 2
        if s > u2:
            return 4, i
    for i in range(nf):
        x = pos[i, 0]
        z = pos[i, dim - 1]
        if x < lo_x or x > hi_x or z < lo_z or z > hi_z:
            return 5, i
    return 0, -1


@numba.njit(**JIT)
def law_range_scan(active, rho, e_acc, rho_lo, rho_hi, e_hi):
    """Over the particles in ``active``: (how many have a bulk density outside [rho_lo, rho_hi], min
    and max of that density, how many have an accumulated shear strain above e_hi, max of that strain)."""
    n_rho = 0
    n_strain = 0
    r_min = math.inf
    r_max = -math.inf
    e_max = 0.0
    for k in range(active.shape[0]):
        i = active[k]
        r = rho[i]
        n_rho += (r < rho_lo) | (r > rho_hi)
        r_min = min(r_min, r)
        r_max = max(r_max, r)
        n_strain += e_acc[i] > e_hi
        e_max = max(e_max, e_acc[i])
    return n_rho, r_min, r_max, n_strain, e_max
