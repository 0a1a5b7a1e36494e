"""Keyword-only entry points to the Numba kernels a step calls, so that a call site names what it
passes (the kernels take up to 21 positional arguments). Each wrapper passes its arguments on, in
the kernel's order, to the kernel of the same name in :mod:`hybridgran.sph.kernels.equations2d`,
:mod:`hybridgran.sph.kernels.equations3d`, :mod:`hybridgran.sph.kernels.sleep` or
:mod:`hybridgran.sph.kernels.constitutive`: the kernels, and
so the results, are those of a positional call. Arrays as in equations2d's docstring.
"""

from hybridgran.sph.kernels import constitutive, sleep
from hybridgran.sph.kernels import equations2d as eq2
from hybridgran.sph.kernels import equations3d as eq3


# ---- 2-D plane strain ----------------------------------------------------------------------------
def extrapolate_wall_velocity_2d(*, pos, vel, rho, dummies, nbr, nnb, wall_id, h, rho0):
    eq2.extrapolate_wall_velocity_2d(pos, vel, rho, dummies, nbr, nnb, wall_id, eq2.WALL_NORMALS, h, rho0)


def velocity_gradient_2d(*, pos, vel, vol, active, nbr, nnb, h, grad):
    eq2.velocity_gradient_2d(pos, vel, vol, active, nbr, nnb, h, grad)


def update_stress_2d(
    *, active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
):
    """Returns the number of particles in tension (artificial stress on)."""
    return eq2.update_stress_2d(
        active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
    )


def extrapolate_wall_stress_2d(*, pos, rho, sig_m, dummies, nbr, nnb, h, gx, gz):
    eq2.extrapolate_wall_stress_2d(pos, rho, sig_m, dummies, nbr, nnb, h, gx, gz)


def accelerations_2d(
    *,
    pos,
    vel,
    rho,
    mass,
    sig_m,
    art,
    c,
    active,
    nbr,
    nnb,
    wall_id,
    h,
    w_dp,
    alpha,
    beta,
    gx,
    gz,
    any_art,
    acc,
    wall_push,
):
    eq2.accelerations_2d(
        pos,
        vel,
        rho,
        mass,
        sig_m,
        art,
        c,
        active,
        nbr,
        nnb,
        wall_id,
        h,
        w_dp,
        alpha,
        beta,
        gx,
        gz,
        any_art,
        acc,
        wall_push,
    )


def kick_drift_2d(*, active, dt, acc, vel, pos, rho, sig_m, wall_push, mu_wall, depth, damping, guard):
    eq2.kick_drift_2d(active, dt, acc, vel, pos, rho, sig_m, wall_push, mu_wall, depth, damping, guard)


def max_kinetic_viscosity_2d(*, nf, rho, grad, kin):
    return eq2.max_kinetic_viscosity_2d(nf, rho, grad, kin)


def shepard_density_2d(*, pos, rho, mass, nf, nbr, nnb, h, depth, out, summed):
    """``depth`` is not used in 2-D (the same keywords as the 3-D call)."""
    eq2.shepard_density_2d(pos, rho, mass, nf, nbr, nnb, h, out, summed)


# ---- quasi-3-D ------------------------------------------------------------------------------------
def extrapolate_wall_velocity_3d(*, pos, vel, rho, dummies, nbr, nnb, wall_id, h, rho0):
    eq3.extrapolate_wall_velocity_3d(pos, vel, rho, dummies, nbr, nnb, wall_id, eq3.WALL_NORMALS, h, rho0)


def velocity_gradient_3d(*, pos, vel, vol, active, nbr, nnb, h, depth, grad):
    eq3.velocity_gradient_3d(pos, vel, vol, active, nbr, nnb, h, depth, grad)


def update_stress_3d(
    *, active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
):
    """Returns the number of particles in tension (artificial stress on)."""
    return eq3.update_stress_3d(
        active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
    )


def extrapolate_wall_stress_3d(*, pos, rho, sig_m, dummies, nbr, nnb, wall_id, h, gx, gz):
    eq3.extrapolate_wall_stress_3d(pos, rho, sig_m, dummies, nbr, nnb, wall_id, h, gx, gz)


def accelerations_3d(
    *,
    pos,
    vel,
    rho,
    mass,
    sig_m,
    art,
    c,
    active,
    nbr,
    nnb,
    wall_id,
    h,
    w_dp,
    depth,
    alpha,
    beta,
    gx,
    gz,
    any_art,
    acc,
    wall_push,
):
    eq3.accelerations_3d(
        pos,
        vel,
        rho,
        mass,
        sig_m,
        art,
        c,
        active,
        nbr,
        nnb,
        wall_id,
        h,
        w_dp,
        depth,
        alpha,
        beta,
        gx,
        gz,
        any_art,
        acc,
        wall_push,
    )


def kick_drift_3d(*, active, dt, acc, vel, pos, wall_push, mu_wall, damping, guard):
    eq3.kick_drift_3d(active, dt, acc, vel, pos, wall_push, mu_wall, damping, guard)


def max_kinetic_viscosity_3d(*, nf, rho, grad, kin):
    return eq3.max_kinetic_viscosity_3d(nf, rho, grad, kin)


def shepard_density_3d(*, pos, rho, mass, nf, nbr, nnb, h, depth, out, summed):
    eq3.shepard_density_3d(pos, rho, mass, nf, nbr, nnb, h, depth, out, summed)


# ---- sleep -----------------------------------------------------------------------------------------
def update_sleep(*, nf, vel, grad, acc, nbr, nnb, active, quiet, n_quiet, v_sleep, near):
    """Returns (how many fell asleep or woke, how many woken have no row), as sleep.update_sleep."""
    return sleep.update_sleep(nf, vel, grad, acc, nbr, nnb, active, quiet, n_quiet, v_sleep, near)


def dummies_read(*, nf, n, nbr, nnb, quiet, n_quiet):
    return sleep.dummies_read(nf, n, nbr, nnb, quiet, n_quiet)


# ---- constitutive --------------------------------------------------------------------------------
def shift_parted_tension(*, active, sig_int, rho_old, rho, table, qs):
    constitutive.shift_parted_tension(active, sig_int, rho_old, rho, table, qs)


def kernel_module(name):
    """The module of the kernel the wrapper ``name`` calls (a step breakdown books its time there)."""
    return next(m for m in (eq2, eq3, sleep, constitutive) if hasattr(m, name)).__name__


__all__ = [
    name
    for name, fn in list(globals().items())
    if callable(fn) and getattr(fn, "__module__", None) == __name__ and not name.startswith("kernel_")
]
