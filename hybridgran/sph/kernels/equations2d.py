"""SPH equations of the collapse, 2-D plane strain (x horizontal, z vertical). Module-level Numba
kernels over plain arrays; :mod:`hybridgran.sph.stepper` calls them through the keyword entry points
of :mod:`hybridgran.sph.kernel_calls`. One module (over 400 lines) because it holds one step's
kernels of one dimension, in the order a step calls them, each with the equation it implements;
:mod:`.equations3d` is its quasi-3-D twin, kernel for kernel.

Arrays hold the moving (granular) particles first, ``0 <= i < nf``, then the fixed wall (dummy)
particles. Per particle: ``pos`` (N, 2), ``vel`` (N, 2), ``rho`` (N,) bulk density, ``mass`` (N,)
per unit depth, ``sig_m`` (N, 4) the stress of the momentum equation (xx, yy, zz, zx; compressive
positive), ``art`` (N, 3) the artificial stress (xx, zz, zx), ``c`` (N,) sound speed. The
per-particle kernels of a step run over ``active``, the indices of the granular particles awake
(all of them unless settled ones sleep: :mod:`hybridgran.sph.kernels.sleep`).

Equations (Monaghan 2005, Rep. Prog. Phys. 68, 1703; Bui et al. 2008):

* momentum, eqs 10-12 with the paper's (1 - eps)/rho_b read as 1/rho_b: rho_b is the bulk density,
  so -(1/rho_b) div(sigma) is the force on the bulk per unit mass; the factor (1 - eps) would count
  the solid fraction twice:
      du_i/dt = -sum_j m_j (sigma_i/rho_i^2 + sigma_j/rho_j^2 + Pi_ij I + R_ij f_ij^4) . grad_i W_ij + g
* continuity, eq 13 in Lagrangian form  d rho_i/dt = -rho_i tr(L_i)  (particle mass fixed);
* velocity gradient with the kernel-gradient correction of Bonet & Lok (1999, CMAME 180, 97):
      L_i = G_i M_i^-1,  G_i = sum_j V_j (u_j - u_i) (x) grad W_ij,  M_i = sum_j V_j (x_j - x_i) (x) grad W_ij,
  exact for linear velocity fields; M_i falls back to I where its smallest eigenvalue is below
  M_EIG_MIN (isolated particles, filaments, corners: the inverse would amplify noise);
* artificial viscosity (Monaghan 1992, ARAA 30, 543): for u_ij . x_ij < 0,
      Pi_ij = (-alpha c_ij mu_ij + beta mu_ij^2) / rho_ij,  mu_ij = h u_ij . x_ij / (r_ij^2 + 0.01 h^2);
* artificial stress against the tensile instability (Monaghan 2000, JCP 159, 290; Gray, Monaghan &
  Swift 2001, CMAME 190, 6641): in the principal frame R^a = eps_as |sigma^a| / rho^2 for tensile
  (negative, compressive positive) principal stresses, 0 otherwise; f_ij = W(r_ij)/W(spacing);
* walls: dummy particles (Adami, Hu & Adams 2012, JCP 231, 7057), several layers of fixed particles
  whose stress is extrapolated from the granular neighbours with the hydrostatic correction
      sigma_w = (sum_f sigma_f W_wf + (g . sum_f rho_f (x_w - x_f) W_wf) I) / sum_f W_wf
  on the normal components; the wall-tangential shear stress and velocity are mirrored (free slip;
  Libersky et al. 1993), and the wall friction is a Coulomb impulse (:func:`kick_drift_2d`).
"""

import math

import numba
import numpy as np

from hybridgran.jit import JIT, PARALLEL, PARALLEL_STRICT
from hybridgran.sph.kernels.constitutive import collisional_pressure_viscosity, quasi_static_update_2d
from hybridgran.sph.kernels.smoothing import support_factor, w2, wendland2_gradient_factor, wendland_shape

FLOOR, LEFT, RIGHT = 0, 1, 2
M_EIG_MIN = 0.2  # full support: M = I; flat free surface: M = I/2; square corner: 0.28
WALL_NORMALS = np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]])  # into the granular domain


@numba.njit(**PARALLEL)
def extrapolate_wall_velocity_2d(pos, vel, rho, dummies, nbr, nnb, wall_id, normals, h, rho0):
    """Dummy velocity (Shepard average of the granular neighbours with the wall-normal component
    mirrored and the tangential kept: free slip). The dummy density stays at the bed's initial
    rho0: an average over loose neighbours would make sigma_w / rho_w^2 blow up. Only the dummies
    ``dummies`` (those an awake particle reads: :func:`hybridgran.sph.kernels.sleep.dummies_read`)."""
    w0 = w2(0.0, h)
    inv_h = 1.0 / h
    for k_d in numba.prange(dummies.shape[0]):
        d = dummies[k_d]
        s = 0.0
        ux = 0.0
        uz = 0.0
        for k in range(nnb[d]):
            f = nbr[d, k]
            r = math.sqrt((pos[d, 0] - pos[f, 0]) ** 2 + (pos[d, 1] - pos[f, 1]) ** 2)
            wv = w0 * wendland_shape(r * inv_h)
            s += wv
            ux += vel[f, 0] * wv
            uz += vel[f, 1] * wv
        if s > 0.0:
            ux /= s
            uz /= s
            nx = normals[wall_id[d], 0]
            nz = normals[wall_id[d], 1]
            un = ux * nx + uz * nz
            vel[d, 0] = ux - 2.0 * un * nx
            vel[d, 1] = uz - 2.0 * un * nz
        else:
            vel[d, 0] = 0.0
            vel[d, 1] = 0.0
        rho[d] = rho0


@numba.njit(**PARALLEL)
def extrapolate_wall_stress_2d(pos, rho, sig_m, dummies, nbr, nnb, h, gx, gz):
    """Dummy stress (Adami et al. 2012 with the hydrostatic term on the normal components; the
    shear component mirrored)."""
    w0 = w2(0.0, h)
    inv_h = 1.0 / h
    for k_d in numba.prange(dummies.shape[0]):
        d = dummies[k_d]
        s = 0.0
        sxx = 0.0
        syy = 0.0
        szz = 0.0
        szx = 0.0
        hyd = 0.0
        for k in range(nnb[d]):
            f = nbr[d, k]
            rx = pos[d, 0] - pos[f, 0]
            rz = pos[d, 1] - pos[f, 1]
            wv = w0 * wendland_shape(math.sqrt(rx * rx + rz * rz) * inv_h)
            s += wv
            sxx += sig_m[f, 0] * wv
            syy += sig_m[f, 1] * wv
            szz += sig_m[f, 2] * wv
            szx += sig_m[f, 3] * wv
            hyd += rho[f] * (gx * rx + gz * rz) * wv
        if s > 0.0:
            sig_m[d, 0] = (sxx + hyd) / s
            sig_m[d, 1] = (syy + hyd) / s
            sig_m[d, 2] = (szz + hyd) / s
            sig_m[d, 3] = -szx / s
        else:
            sig_m[d, 0] = 0.0
            sig_m[d, 1] = 0.0
            sig_m[d, 2] = 0.0
            sig_m[d, 3] = 0.0


@numba.njit(**PARALLEL)
def velocity_gradient_2d(pos, vel, vol, active, nbr, nnb, h, grad):
    """Corrected velocity gradient grad[i] = (dux/dx, dux/dz, duz/dx, duz/dz) of the particles in ``active``
    (branch-free over the table, as :mod:`hybridgran.sph.kernels.equations3d` explains)."""
    inv_h = 1.0 / h
    f_k = wendland2_gradient_factor(h)
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        gxx = 0.0
        gxz = 0.0
        gzx = 0.0
        gzz = 0.0
        mxx = 0.0
        mxz = 0.0
        mzx = 0.0
        mzz = 0.0
        for k in range(nnb[i]):
            j = nbr[i, k]
            rx = pos[i, 0] - pos[j, 0]
            rz = pos[i, 1] - pos[j, 1]
            t = support_factor(rx * rx + rz * rz, inv_h)
            fv = vol[j] * f_k * t * t * t
            wx = fv * rx
            wz = fv * rz
            dux = vel[j, 0] - vel[i, 0]
            duz = vel[j, 1] - vel[i, 1]
            gxx += dux * wx
            gxz += dux * wz
            gzx += duz * wx
            gzz += duz * wz
            mxx -= rx * wx
            mxz -= rx * wz
            mzx -= rz * wx
            mzz -= rz * wz
        det = mxx * mzz - mxz * mzx
        # smallest eigenvalue of sym(M): a free-surface particle has M ~ I/2 (corrected exactly);
        # a thin filament or a corner has a small one, whose inverse would amplify noise
        ms = 0.5 * (mxz + mzx)
        lam = 0.5 * (mxx + mzz) - math.sqrt(0.25 * (mxx - mzz) ** 2 + ms * ms)
        if lam > M_EIG_MIN and det > 0.0:
            ixx = mzz / det
            ixz = -mxz / det
            izx = -mzx / det
            izz = mxx / det
        else:
            ixx = 1.0
            ixz = 0.0
            izx = 0.0
            izz = 1.0
        grad[i, 0] = gxx * ixx + gxz * izx
        grad[i, 1] = gxx * ixz + gxz * izz
        grad[i, 2] = gzx * ixx + gzz * izx
        grad[i, 3] = gzx * ixz + gzz * izz


@numba.njit(**PARALLEL)
def update_stress_2d(
    active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
):
    """Per particle: sigma_s (= (phi/phi_c)^n times the intact sig_int), strain, e_acc and rho by one
    step in the law form qs.form (see :mod:`constitutive`; sig0 the settled stress), then the momentum
    stress sigma_m = sigma_s [+ sigma_d when ``kin`` is not None], the artificial stress and the
    sound speed. ``kin=None`` compiles a kernel without kinetic theory.
    Returns the number of particles with a tensile principal stress (artificial stress on)."""
    n_art = 0
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        lxx = grad[i, 0]
        lxz = grad[i, 1]
        lzx = grad[i, 2]
        lzz = grad[i, 3]
        c2 = quasi_static_update_2d(i, lxx, lxz, lzx, lzz, dt, sig_s, sig_int, sig0, strain, e_acc, rho, law, qs, table)
        c[i] = math.sqrt(c2)
        phi = rho[i] / qs.rho_particle
        mxx = sig_s[i, 0]
        myy = sig_s[i, 1]
        mzz = sig_s[i, 2]
        mzx = sig_s[i, 3]
        if kin is not None:
            tr = (lxx + lzz) / 3.0
            dpx = lxx - tr
            dpz = lzz - tr
            dxz = 0.5 * (lxz + lzx)
            dd = dpx * dpx + tr * tr + dpz * dpz + 2.0 * dxz * dxz
            pc, mu = collisional_pressure_viscosity(phi, dd, kin)
            mxx += pc - 2.0 * mu * dpx
            myy += pc + 2.0 * mu * tr
            mzz += pc - 2.0 * mu * dpz
            mzx += -2.0 * mu * dxz
        sig_m[i, 0] = mxx
        sig_m[i, 1] = myy
        sig_m[i, 2] = mzz
        sig_m[i, 3] = mzx
        r2 = rho[i] * rho[i]
        if eps_art > 0.0 and (mxx < 0.0 or mzz < 0.0 or mxx * mzz < mzx * mzx):
            th = 0.5 * math.atan2(2.0 * mzx, mxx - mzz)
            cs = math.cos(th)
            sn = math.sin(th)
            s1 = cs * cs * mxx + sn * sn * mzz + 2.0 * sn * cs * mzx
            s2 = sn * sn * mxx + cs * cs * mzz - 2.0 * sn * cs * mzx
            r1 = -eps_art * s1 / r2 if s1 < 0.0 else 0.0
            rr = -eps_art * s2 / r2 if s2 < 0.0 else 0.0
            art[i, 0] = cs * cs * r1 + sn * sn * rr
            art[i, 1] = sn * sn * r1 + cs * cs * rr
            art[i, 2] = sn * cs * (r1 - rr)
            n_art += 1
        else:
            art[i, 0] = 0.0
            art[i, 1] = 0.0
            art[i, 2] = 0.0
    return n_art


@numba.njit(**PARALLEL)
def accelerations_2d(
    pos, vel, rho, mass, sig_m, art, c, active, nbr, nnb, wall_id, h, w_dp, alpha, beta, gx, gz, any_art, acc, wall_push
):
    """acc[i]: the momentum equation for the particles in ``active``; wall_push[i, w]: the wall-normal force per unit
    mass the dummies of wall w exert on i (positive = pushing into the granular domain).
    ``any_art`` False skips the artificial-stress term (no particle is in tension). Branch-free
    over the table, as :mod:`hybridgran.sph.kernels.equations3d` explains."""
    eta2 = 0.01 * h * h
    inv_h = 1.0 / h
    f_k = wendland2_gradient_factor(h)
    w_k = w2(0.0, h) / w_dp  # W / W(dp) = w_k t^4 (2q + 1)
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        ax = gx
        az = gz
        pf = 0.0
        pl = 0.0
        pr = 0.0
        ri2 = 1.0 / (rho[i] * rho[i])
        sxi = sig_m[i, 0] * ri2
        szi = sig_m[i, 2] * ri2
        sti = sig_m[i, 3] * ri2
        for k in range(nnb[i]):
            j = nbr[i, k]
            rx = pos[i, 0] - pos[j, 0]
            rz = pos[i, 1] - pos[j, 1]
            r2 = rx * rx + rz * rz
            q = math.sqrt(r2) * inv_h
            t = max(1.0 - 0.5 * q, 0.0)
            t3 = t * t * t
            fv = f_k * t3
            wx = fv * rx
            wz = fv * rz
            rj2 = 1.0 / (rho[j] * rho[j])
            axx = sxi + sig_m[j, 0] * rj2
            azz = szi + sig_m[j, 2] * rj2
            axz = sti + sig_m[j, 3] * rj2
            vr = (vel[i, 0] - vel[j, 0]) * rx + (vel[i, 1] - vel[j, 1]) * rz
            mu = h * min(vr, 0.0) / (r2 + eta2)
            pi = (-alpha * 0.5 * (c[i] + c[j]) * mu + beta * mu * mu) / (0.5 * (rho[i] + rho[j]))
            axx += pi
            azz += pi
            if any_art:
                fa = w_k * t3 * t * (2.0 * q + 1.0)
                fa = fa * fa
                fa = fa * fa
                axx += (art[i, 0] + art[j, 0]) * fa
                azz += (art[i, 1] + art[j, 1]) * fa
                axz += (art[i, 2] + art[j, 2]) * fa
            fx = -mass[j] * (axx * wx + axz * wz)
            fz = -mass[j] * (axz * wx + azz * wz)
            ax += fx
            az += fz
            wid = wall_id[j]  # -1 for a granular particle
            pf += fz * (wid == 0)
            pl += fx * (wid == 1)
            pr -= fx * (wid == 2)
        acc[i, 0] = ax
        acc[i, 1] = az
        wall_push[i, 0] = pf
        wall_push[i, 1] = pl
        wall_push[i, 2] = pr


@numba.njit(**JIT)
def _coulomb(u, impulse):
    """Velocity after a Coulomb friction impulse of magnitude ``impulse`` opposing u (1-D)."""
    if abs(u) <= impulse:
        return 0.0
    return u - impulse if u > 0.0 else u + impulse


@numba.njit(**PARALLEL)
def kick_drift_2d(active, dt, acc, vel, pos, rho, sig_m, wall_push, mu_wall, depth, damping, guard):
    """Symplectic Euler: u += dt a, then the Coulomb friction impulses, then x += dt u.

    Friction is applied as an impulse (Moreau 1988 style) that can bring a particle to rest but not
    reverse it, which is the exact Coulomb law with sticking and is stable at any dt:
    * floor (tangential u_x) and side walls (tangential u_z): |J| = mu_w max(push, 0) dt;
    * front/back walls of a 2-D channel of depth W (``depth`` > 0; 0 switches it off): the
      out-of-plane stress sigma_yy pressing the grains on both walls gives the drag
      a = -2 mu_w sigma_yy / (rho_b W) u/|u| (Jop, Forterre & Pouliquen 2005, J. Fluid Mech. 541,
      167, their side-wall term), applied to the whole velocity.
    ``damping`` (1/s) is a velocity relaxation used only while the bed settles.

    ``guard`` = (floor x_lo, floor x_hi, z_min, x_min, x_max, wall top): a kinematic
    non-penetration guard. The dummies repel a particle through the stresses; a stress-free one
    (tension cut-off, a loose spray) feels nothing and would pass through a wall. One that would end
    closer than z_min to the floor face (x_min / x_max to a side wall still present; +-inf when
    removed) is put back on that distance with its normal velocity removed, and the same Coulomb
    friction acts on the normal impulse."""
    decay = math.exp(-damping * dt)
    fx_lo, fx_hi, z_min, x_min, x_max, top = guard[0], guard[1], guard[2], guard[3], guard[4], guard[5]
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        ux = (vel[i, 0] + dt * acc[i, 0]) * decay
        uz = (vel[i, 1] + dt * acc[i, 1]) * decay
        if depth > 0.0:
            jd = dt * 2.0 * mu_wall * max(sig_m[i, 1], 0.0) / (rho[i] * depth)
            sp = math.sqrt(ux * ux + uz * uz)
            if sp <= jd:
                ux = 0.0
                uz = 0.0
            else:
                fac = 1.0 - jd / sp
                ux *= fac
                uz *= fac
        ux = _coulomb(ux, mu_wall * max(wall_push[i, 0], 0.0) * dt)
        uz = _coulomb(uz, mu_wall * (max(wall_push[i, 1], 0.0) + max(wall_push[i, 2], 0.0)) * dt)
        x = pos[i, 0] + dt * ux
        z = pos[i, 1] + dt * uz
        if z < z_min and fx_lo <= x <= fx_hi and uz < 0.0:
            ux = _coulomb(ux, -mu_wall * uz)
            uz = 0.0
            z = z_min
        if z < top:
            if x < x_min and ux < 0.0:
                uz = _coulomb(uz, -mu_wall * ux)
                ux = 0.0
                x = x_min
            elif x > x_max and ux > 0.0:
                uz = _coulomb(uz, mu_wall * ux)
                ux = 0.0
                x = x_max
        vel[i, 0] = ux
        vel[i, 1] = uz
        pos[i, 0] = x
        pos[i, 1] = z


@numba.njit(**JIT)
def max_kinetic_viscosity_2d(nf, rho, grad, kin):
    """max mu_c/rho_b (m^2/s) over the granular particles, for the viscous time-step limit."""
    nu = 0.0
    for i in range(nf):
        tr = (grad[i, 0] + grad[i, 3]) / 3.0
        dpx = grad[i, 0] - tr
        dpz = grad[i, 3] - tr
        dxz = 0.5 * (grad[i, 1] + grad[i, 2])
        dd = dpx * dpx + tr * tr + dpz * dpz + 2.0 * dxz * dxz
        _, mu = collisional_pressure_viscosity(rho[i] / kin.rho_particle, dd, kin)
        nu = max(nu, mu / rho[i])
    return nu


@numba.njit(**PARALLEL)
def summation_density_2d(pos, mass, nf, nbr, nnb, h):
    """rho_i = sum_j m_j W_ij (+ self) over all neighbours (walls included): a diagnostic."""
    out = np.empty(nf)
    w0 = w2(0.0, h)
    inv_h = 1.0 / h
    for i in numba.prange(nf):
        s = mass[i] * w0
        for k in range(nnb[i]):
            j = nbr[i, k]
            r = math.sqrt((pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2)
            s += mass[j] * w0 * wendland_shape(r * inv_h)
        out[i] = s
    return out


@numba.njit(**PARALLEL_STRICT)
def shepard_density_2d(pos, rho, mass, nf, nbr, nnb, h, out, summed):
    """Shepard-filtered bulk density (Colagrossi & Landrini 2003, J. Comput. Phys. 191, 448):
    out_i = sum_j m_j W_ij / sum_j (m_j / rho_j) W_ij over i itself and its neighbours (dummies
    included). Exact for a uniform state and at a free surface; an isolated particle keeps its own.
    summed_i = sum_j m_j W_ij, the numerator: the density the particles' arrangement gives (low where
    the support is cut, high where particles crowd; the ratio does not see crowding)."""
    w0 = w2(0.0, h)
    inv_h = 1.0 / h
    for i in numba.prange(nf):
        num = mass[i] * w0
        den = mass[i] / rho[i] * w0
        for k in range(nnb[i]):
            j = nbr[i, k]
            wv = w0 * wendland_shape(math.sqrt((pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2) * inv_h)
            num += mass[j] * wv
            den += mass[j] / rho[j] * wv
        out[i] = num / den
        summed[i] = num
