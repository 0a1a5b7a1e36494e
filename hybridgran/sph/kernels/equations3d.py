"""SPH equations of the collapse, quasi-3-D: the channel's depth is resolved (x along the channel, y
across its depth 0 <= y <= W, z vertical), the paper's 65 x 48 x 3 particles. The same equations
and remedies as :mod:`hybridgran.sph.kernels.equations2d` (read its docstring first; one module of
one step's kernels for the same reason); what differs:

* the 3-D Wendland C2 kernel, a 3 x 3 corrected velocity gradient (Bonet & Lok 1999), Voigt
  6-vector stresses (xx, yy, zz, xy, yz, zx; compressive positive) and the quasi-3-D law update
  (:func:`hybridgran.sph.kernels.constitutive.quasi_static_update_3d`);
* the front and back walls (y = 0 and y = W) are boundaries, not a drag term: each neighbour
  entry may be a mirror image of a particle (:mod:`hybridgran.sph.kernels.neighbours`; Libersky et al.
  1993, J. Comput. Phys. 109, 67), with its y velocity and its xy, yz stresses reversed. The
  images' y force on a particle is the wall's normal push, and the wall friction mu_w acts on it
  as a Coulomb impulse, like the floor's;
* the floor and side-wall dummies are the 2-D ones repeated over the depth layers;
* the artificial stress (Gray et al. 2001) acts in the x-z plane of the flow, from the in-plane
  principal stresses: across the 3 depth layers the walls hold the particles, and a 3 x 3 eigen
  decomposition per particle and step would cost more than the rest of the update.

The two pair loops of a step (velocity gradient, momentum) are branch-free: a table entry outside
the kernel support (the Verlet skin) gets a zero weight from :func:`support_factor` instead of a
``continue``, the image's reflection is arithmetic, the viscosity's approach test a ``min`` and the
wall bookkeeping a product with a comparison. An unpredictable branch per entry cost more than
the arithmetic it skipped (on the paper bed the two loops took 1.4-1.9x longer with branches).

Arrays: ``pos``/``vel`` (N, 3), ``sig_m`` (N, 6), ``art`` (N, 3) the in-plane artificial stress
(xx, zz, zx), ``grad`` (nf, 9) du_a/dx_b row by row, ``acc`` (nf, 3), ``wall_push`` (nf, 4) the
normal push per unit mass of the floor, the left and right walls, and the front/back walls.
"""

import math

import numba
import numpy as np

from hybridgran.jit import JIT, PARALLEL, PARALLEL_STRICT
from hybridgran.sph.kernels.constitutive import collisional_pressure_viscosity, quasi_static_update_3d
from hybridgran.sph.kernels.neighbours import IMAGE_SHIFT, INDEX_MASK
from hybridgran.sph.kernels.smoothing import support_factor, w3, wendland3_gradient_factor, wendland_shape

M_EIG_MIN = 0.2  # as in 2-D: full support M = I, a flat free surface M = diag(1, 1, 1/2)
WALL_NORMALS = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # into the granular domain
# stress components reversed by the reflection in each wall: floor (z), left/right (x); y-mirror: xy, yz
WALL_SHEAR_SIGN = np.array([[1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, 1.0, -1.0]])


@numba.njit(**JIT)
def image_y(y, img, depth):
    """y of a neighbour entry's image: 0 itself, 1 mirrored in y = 0, 2 mirrored in y = depth."""
    return mirror_sign(img) * y + mirror_offset(img, depth)


@numba.njit(**JIT)
def mirror_sign(img):
    """+1 for an entry that is the particle itself, -1 for a mirror image (its y is reflected)."""
    return 1.0 - 2.0 * min(img, 1)


@numba.njit(**JIT)
def mirror_offset(img, depth):
    """y of a neighbour entry's image = mirror_sign * y + mirror_offset (2W for the plane y = W)."""
    return 2.0 * depth * (img >> 1)


@numba.njit(**PARALLEL)
def extrapolate_wall_velocity_3d(pos, vel, rho, dummies, nbr, nnb, wall_id, normals, h, rho0):
    """Dummy velocity: Shepard average of the granular neighbours, wall-normal component mirrored
    (free slip); the dummy density stays at rho0; only the dummies ``dummies`` (see the 2-D kernel)."""
    w0 = w3(0.0, h)
    inv_h = 1.0 / h
    for k_d in numba.prange(dummies.shape[0]):
        d = dummies[k_d]
        s = 0.0
        ux = 0.0
        uy = 0.0
        uz = 0.0
        for k in range(nnb[d]):
            f = nbr[d, k]
            r = math.sqrt((pos[d, 0] - pos[f, 0]) ** 2 + (pos[d, 1] - pos[f, 1]) ** 2 + (pos[d, 2] - pos[f, 2]) ** 2)
            wv = w0 * wendland_shape(r * inv_h)
            s += wv
            ux += vel[f, 0] * wv
            uy += vel[f, 1] * wv
            uz += vel[f, 2] * wv
        if s > 0.0:
            ux /= s
            uy /= s
            uz /= s
            w = wall_id[d]
            un = ux * normals[w, 0] + uy * normals[w, 1] + uz * normals[w, 2]
            vel[d, 0] = ux - 2.0 * un * normals[w, 0]
            vel[d, 1] = uy - 2.0 * un * normals[w, 1]
            vel[d, 2] = uz - 2.0 * un * normals[w, 2]
        else:
            vel[d, 0] = 0.0
            vel[d, 1] = 0.0
            vel[d, 2] = 0.0
        rho[d] = rho0


@numba.njit(**PARALLEL)
def extrapolate_wall_stress_3d(pos, rho, sig_m, dummies, nbr, nnb, wall_id, h, gx, gz):
    """Dummy stress (Adami et al. 2012, hydrostatic term rho_f g.(x_d - x_f) on the normal
    components; the shear components that the wall's reflection reverses are mirrored)."""
    w0 = w3(0.0, h)
    inv_h = 1.0 / h
    for k_d in numba.prange(dummies.shape[0]):
        d = dummies[k_d]
        s = 0.0
        s0 = s1 = s2 = s3 = s4 = s5 = 0.0
        hyd = 0.0
        for k in range(nnb[d]):
            f = nbr[d, k]
            rx = pos[d, 0] - pos[f, 0]
            rz = pos[d, 2] - pos[f, 2]
            r = math.sqrt(rx * rx + (pos[d, 1] - pos[f, 1]) ** 2 + rz * rz)
            wv = w0 * wendland_shape(r * inv_h)
            s += wv
            s0 += sig_m[f, 0] * wv
            s1 += sig_m[f, 1] * wv
            s2 += sig_m[f, 2] * wv
            s3 += sig_m[f, 3] * wv
            s4 += sig_m[f, 4] * wv
            s5 += sig_m[f, 5] * wv
            hyd += rho[f] * (gx * rx + gz * rz) * wv
        if s > 0.0:
            w = wall_id[d]
            sig_m[d, 0] = (s0 + hyd) / s
            sig_m[d, 1] = (s1 + hyd) / s
            sig_m[d, 2] = (s2 + hyd) / s
            sig_m[d, 3] = WALL_SHEAR_SIGN[w, 0] * s3 / s
            sig_m[d, 4] = WALL_SHEAR_SIGN[w, 1] * s4 / s
            sig_m[d, 5] = WALL_SHEAR_SIGN[w, 2] * s5 / s
        else:
            for c in range(6):
                sig_m[d, c] = 0.0


@numba.njit(**JIT)
def min_eig_sym3(a00, a11, a22, a01, a12, a20):
    """Smallest eigenvalue of a symmetric 3 x 3 matrix (trigonometric form, Smith 1961)."""
    p1 = a01 * a01 + a12 * a12 + a20 * a20
    q = (a00 + a11 + a22) / 3.0
    if p1 == 0.0:
        return min(a00, a11, a22)
    b00 = a00 - q
    b11 = a11 - q
    b22 = a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a20) + a20 * (a01 * a12 - b11 * a20)
    r = min(max(det / (2.0 * p * p * p), -1.0), 1.0)
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


@numba.njit(**PARALLEL)
def velocity_gradient_3d(pos, vel, vol, active, nbr, nnb, h, depth, grad):
    """Corrected velocity gradient grad[i] = du_a/dx_b (row by row) of the particles in ``active``, mirror
    images included. Branch-free over the table (module docstring); M = -sum V r x grad W is
    symmetric (grad W is along r)."""
    inv_h = 1.0 / h
    f_k = wendland3_gradient_factor(h)
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
        m00 = m11 = m22 = m01 = m12 = m20 = 0.0
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        ui, vi, wi = vel[i, 0], vel[i, 1], vel[i, 2]
        for k in range(nnb[i]):
            e = nbr[i, k]
            j = e & INDEX_MASK
            img = e >> IMAGE_SHIFT
            sgn = mirror_sign(img)
            r0 = xi - pos[j, 0]
            r1 = yi - (sgn * pos[j, 1] + mirror_offset(img, depth))
            r2 = zi - pos[j, 2]
            t = support_factor(r0 * r0 + r1 * r1 + r2 * r2, inv_h)
            fv = vol[j] * f_k * t * t * t
            w0 = fv * r0
            w1 = fv * r1
            w2 = fv * r2
            du0 = vel[j, 0] - ui
            du1 = sgn * vel[j, 1] - vi
            du2 = vel[j, 2] - wi
            g00 += du0 * w0
            g01 += du0 * w1
            g02 += du0 * w2
            g10 += du1 * w0
            g11 += du1 * w1
            g12 += du1 * w2
            g20 += du2 * w0
            g21 += du2 * w1
            g22 += du2 * w2
            m00 -= r0 * w0
            m11 -= r1 * w1
            m22 -= r2 * w2
            m01 -= r0 * w1
            m12 -= r1 * w2
            m20 -= r2 * w0
        grad[i, 0] = g00
        grad[i, 1] = g01
        grad[i, 2] = g02
        grad[i, 3] = g10
        grad[i, 4] = g11
        grad[i, 5] = g12
        grad[i, 6] = g20
        grad[i, 7] = g21
        grad[i, 8] = g22
        _correct_gradient(i, grad, m00, m11, m22, m01, m12, m20)


@numba.njit(**JIT)
def _correct_gradient(i, grad, m00, m11, m22, m01, m12, m20):
    """grad[i] <- G M^-1 (M symmetric) by the adjugate, where M is safely positive definite (else G)."""
    m10, m21, m02 = m01, m12, m20
    g00, g01, g02 = grad[i, 0], grad[i, 1], grad[i, 2]
    g10, g11, g12 = grad[i, 3], grad[i, 4], grad[i, 5]
    g20, g21, g22 = grad[i, 6], grad[i, 7], grad[i, 8]
    c00 = m11 * m22 - m12 * m21
    c01 = m02 * m21 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m10 * c01 + m20 * c02
    lam = min_eig_sym3(m00, m11, m22, m01, m12, m20)
    if lam > M_EIG_MIN and det > 0.0:
        d = 1.0 / det
        i00, i01, i02 = c00 * d, c01 * d, c02 * d
        i10, i11, i12 = (m12 * m20 - m10 * m22) * d, (m00 * m22 - m02 * m20) * d, (m02 * m10 - m00 * m12) * d
        i20, i21, i22 = (m10 * m21 - m11 * m20) * d, (m01 * m20 - m00 * m21) * d, (m00 * m11 - m01 * m10) * d
    else:
        i00, i01, i02, i10, i11, i12, i20, i21, i22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    grad[i, 0] = g00 * i00 + g01 * i10 + g02 * i20
    grad[i, 1] = g00 * i01 + g01 * i11 + g02 * i21
    grad[i, 2] = g00 * i02 + g01 * i12 + g02 * i22
    grad[i, 3] = g10 * i00 + g11 * i10 + g12 * i20
    grad[i, 4] = g10 * i01 + g11 * i11 + g12 * i21
    grad[i, 5] = g10 * i02 + g11 * i12 + g12 * i22
    grad[i, 6] = g20 * i00 + g21 * i10 + g22 * i20
    grad[i, 7] = g20 * i01 + g21 * i11 + g22 * i21
    grad[i, 8] = g20 * i02 + g21 * i12 + g22 * i22


@numba.njit(**JIT)
def strain_rate_sq_3d(grad, i):
    """(tr(D)/3, D':D') of particle i's velocity gradient (1/s, 1/s^2)."""
    tr = (grad[i, 0] + grad[i, 4] + grad[i, 8]) / 3.0
    d01 = 0.5 * (grad[i, 1] + grad[i, 3])
    d12 = 0.5 * (grad[i, 5] + grad[i, 7])
    d20 = 0.5 * (grad[i, 6] + grad[i, 2])
    dd = (
        (grad[i, 0] - tr) ** 2
        + (grad[i, 4] - tr) ** 2
        + (grad[i, 8] - tr) ** 2
        + 2.0 * (d01 * d01 + d12 * d12 + d20 * d20)
    )
    return tr, dd


@numba.njit(**PARALLEL)
def update_stress_3d(
    active, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, sig_m, art, c, law, qs, table, kin, eps_art
):
    """As :func:`hybridgran.sph.kernels.equations2d.update_stress_2d` for the quasi-3-D arrays; the
    artificial stress from the in-plane (x-z) principal stresses. Returns the number of particles
    with the artificial stress on."""
    n_art = 0
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        c2 = quasi_static_update_3d(i, grad, dt, sig_s, sig_int, sig0, strain, e_acc, rho, law, qs, table)
        c[i] = math.sqrt(c2)
        for k in range(6):
            sig_m[i, k] = sig_s[i, k]
        if kin is not None:
            tr, dd = strain_rate_sq_3d(grad, i)
            pc, mu = collisional_pressure_viscosity(rho[i] / qs.rho_particle, dd, kin)
            sig_m[i, 0] += pc - 2.0 * mu * (grad[i, 0] - tr)
            sig_m[i, 1] += pc - 2.0 * mu * (grad[i, 4] - tr)
            sig_m[i, 2] += pc - 2.0 * mu * (grad[i, 8] - tr)
            sig_m[i, 3] -= mu * (grad[i, 1] + grad[i, 3])
            sig_m[i, 4] -= mu * (grad[i, 5] + grad[i, 7])
            sig_m[i, 5] -= mu * (grad[i, 6] + grad[i, 2])
        mxx = sig_m[i, 0]
        mzz = sig_m[i, 2]
        mzx = sig_m[i, 5]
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
def accelerations_3d(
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
    """acc[i]: the momentum equation for the particles in ``active``, mirror images included; wall_push[i]: the normal
    push per unit mass of the floor, left, right and front/back walls on i. Branch-free over the
    table (module docstring): the viscosity's approach test and the wall bookkeeping are products."""
    eta2 = 0.01 * h * h
    inv_h = 1.0 / h
    f_k = wendland3_gradient_factor(h)
    w_k = w3(0.0, h) / w_dp  # W / W(dp) = w_k t^4 (2q + 1)
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        a0 = gx
        a1 = 0.0
        a2 = gz
        pf = 0.0
        pl = 0.0
        pr = 0.0
        pd = 0.0
        ri2 = 1.0 / (rho[i] * rho[i])
        s00 = sig_m[i, 0] * ri2
        s11 = sig_m[i, 1] * ri2
        s22 = sig_m[i, 2] * ri2
        s01 = sig_m[i, 3] * ri2
        s12 = sig_m[i, 4] * ri2
        s20 = sig_m[i, 5] * ri2
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        ui, vi, wi = vel[i, 0], vel[i, 1], vel[i, 2]
        ci, rhoi = c[i], rho[i]
        ar0, ar1, ar2 = art[i, 0], art[i, 1], art[i, 2]
        for k in range(nnb[i]):
            e = nbr[i, k]
            j = e & INDEX_MASK
            img = e >> IMAGE_SHIFT
            sgn = mirror_sign(img)
            r0 = xi - pos[j, 0]
            r1 = yi - (sgn * pos[j, 1] + mirror_offset(img, depth))
            r2 = zi - pos[j, 2]
            rr2 = r0 * r0 + r1 * r1 + r2 * r2
            q = math.sqrt(rr2) * inv_h
            t = max(1.0 - 0.5 * q, 0.0)
            t3 = t * t * t
            fv = f_k * t3
            w0 = fv * r0
            w1 = fv * r1
            w2 = fv * r2
            rj2 = 1.0 / (rho[j] * rho[j])
            b00 = s00 + sig_m[j, 0] * rj2
            b11 = s11 + sig_m[j, 1] * rj2
            b22 = s22 + sig_m[j, 2] * rj2
            b01 = s01 + sgn * sig_m[j, 3] * rj2
            b12 = s12 + sgn * sig_m[j, 4] * rj2
            b20 = s20 + sig_m[j, 5] * rj2
            vr = (ui - vel[j, 0]) * r0 + (vi - sgn * vel[j, 1]) * r1 + (wi - vel[j, 2]) * r2
            mu = h * min(vr, 0.0) / (rr2 + eta2)
            pi = (-alpha * 0.5 * (ci + c[j]) * mu + beta * mu * mu) / (0.5 * (rhoi + rho[j]))
            b00 += pi
            b11 += pi
            b22 += pi
            if any_art:
                fa = w_k * t3 * t * (2.0 * q + 1.0)
                fa = fa * fa
                fa = fa * fa
                b00 += (ar0 + art[j, 0]) * fa
                b22 += (ar1 + art[j, 1]) * fa
                b20 += (ar2 + art[j, 2]) * fa
            mj = mass[j]
            f0 = -mj * (b00 * w0 + b01 * w1 + b20 * w2)
            f1 = -mj * (b01 * w0 + b11 * w1 + b12 * w2)
            f2 = -mj * (b20 * w0 + b12 * w1 + b22 * w2)
            a0 += f0
            a1 += f1
            a2 += f2
            wid = wall_id[j]  # -1 for a granular particle
            pf += f2 * (wid == 0)
            pl += f0 * (wid == 1)
            pr -= f0 * (wid == 2)
            pd += f1 * (int(img == 1) - int(img == 2))  # int(): plain Python cannot subtract bools
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
        wall_push[i, 0] = pf
        wall_push[i, 1] = pl
        wall_push[i, 2] = pr
        wall_push[i, 3] = pd


@numba.njit(**JIT)
def _coulomb2(u, v, impulse):
    """(u, v) after a Coulomb friction impulse of magnitude ``impulse`` opposing the 2-vector."""
    sp = math.sqrt(u * u + v * v)
    if sp <= impulse:
        return 0.0, 0.0
    f = 1.0 - impulse / sp
    return u * f, v * f


@numba.njit(**PARALLEL)
def kick_drift_3d(active, dt, acc, vel, pos, wall_push, mu_wall, damping, guard):
    """Symplectic Euler with Coulomb wall impulses (see :func:`equations2d.kick_drift_2d`): the
    floor's on (u_x, u_y), the side walls' on (u_y, u_z), the front/back walls' on (u_x, u_z).

    ``guard`` = (floor x_lo, floor x_hi, z_min, x_min, x_max, wall top, y_min, y_max): the same
    non-penetration guard, with the front/back wall faces at y_min and y_max."""
    decay = math.exp(-damping * dt)
    fx_lo, fx_hi, z_min, x_min, x_max, top = guard[0], guard[1], guard[2], guard[3], guard[4], guard[5]
    y_min, y_max = guard[6], guard[7]
    for k_act in numba.prange(active.shape[0]):
        i = active[k_act]
        ux = (vel[i, 0] + dt * acc[i, 0]) * decay
        uy = (vel[i, 1] + dt * acc[i, 1]) * decay
        uz = (vel[i, 2] + dt * acc[i, 2]) * decay
        ux, uy = _coulomb2(ux, uy, mu_wall * max(wall_push[i, 0], 0.0) * dt)
        uy, uz = _coulomb2(uy, uz, mu_wall * (max(wall_push[i, 1], 0.0) + max(wall_push[i, 2], 0.0)) * dt)
        ux, uz = _coulomb2(ux, uz, mu_wall * max(wall_push[i, 3], 0.0) * dt)
        x = pos[i, 0] + dt * ux
        y = pos[i, 1] + dt * uy
        z = pos[i, 2] + dt * uz
        if z < z_min and fx_lo <= x <= fx_hi and uz < 0.0:
            ux, uy = _coulomb2(ux, uy, -mu_wall * uz)
            uz = 0.0
            z = z_min
        if z < top:
            if x < x_min and ux < 0.0:
                uy, uz = _coulomb2(uy, uz, -mu_wall * ux)
                ux = 0.0
                x = x_min
            elif x > x_max and ux > 0.0:
                uy, uz = _coulomb2(uy, uz, mu_wall * ux)
                ux = 0.0
                x = x_max
        if y < y_min and uy < 0.0:
            ux, uz = _coulomb2(ux, uz, -mu_wall * uy)
            uy = 0.0
            y = y_min
        elif y > y_max and uy > 0.0:
            ux, uz = _coulomb2(ux, uz, mu_wall * uy)
            uy = 0.0
            y = y_max
        vel[i, 0] = ux
        vel[i, 1] = uy
        vel[i, 2] = uz
        pos[i, 0] = x
        pos[i, 1] = y
        pos[i, 2] = z


@numba.njit(**JIT)
def max_kinetic_viscosity_3d(nf, rho, grad, kin):
    """max mu_c/rho_b (m^2/s) over the granular particles, for the viscous time-step limit."""
    nu = 0.0
    for i in range(nf):
        _, dd = strain_rate_sq_3d(grad, i)
        _, mu = collisional_pressure_viscosity(rho[i] / kin.rho_particle, dd, kin)
        nu = max(nu, mu / rho[i])
    return nu


@numba.njit(**PARALLEL)
def summation_density_3d(pos, mass, nf, nbr, nnb, h, depth):
    """rho_i = sum_j m_j W_ij (+ self) over all neighbour entries (walls and images included)."""
    out = np.empty(nf)
    w0 = w3(0.0, h)
    inv_h = 1.0 / h
    for i in numba.prange(nf):
        s = mass[i] * w0
        for k in range(nnb[i]):
            e = nbr[i, k]
            j = e & INDEX_MASK
            dy = pos[i, 1] - image_y(pos[j, 1], e >> IMAGE_SHIFT, depth)
            r = math.sqrt((pos[i, 0] - pos[j, 0]) ** 2 + dy * dy + (pos[i, 2] - pos[j, 2]) ** 2)
            s += mass[j] * w0 * wendland_shape(r * inv_h)
        out[i] = s
    return out


@numba.njit(**PARALLEL_STRICT)
def shepard_density_3d(pos, rho, mass, nf, nbr, nnb, h, depth, out, summed):
    """The Shepard-filtered bulk density and the summed density of
    :func:`equations2d.shepard_density_2d`, images included."""
    w0 = w3(0.0, h)
    inv_h = 1.0 / h
    for i in numba.prange(nf):
        num = mass[i] * w0
        den = mass[i] / rho[i] * w0
        for k in range(nnb[i]):
            e = nbr[i, k]
            j = e & INDEX_MASK
            dy = pos[i, 1] - image_y(pos[j, 1], e >> IMAGE_SHIFT, depth)
            wv = w0 * wendland_shape(
                math.sqrt((pos[i, 0] - pos[j, 0]) ** 2 + dy * dy + (pos[i, 2] - pos[j, 2]) ** 2) * inv_h
            )
            num += mass[j] * wv
            den += mass[j] / rho[j] * wv
        out[i] = num / den
        summed[i] = num
