"""The stresses of eqs 10-12: the quasi-static stress from the fitted law and the collisional stress
from kinetic theory, per particle (x horizontal, z vertical, y across the channel). Written out below
for 2-D plane strain (:func:`quasi_static_update_2d`); :func:`quasi_static_update_3d` is the same
update on all six components for the quasi-3-D solver.

Convention (as in :mod:`hybridgran.constitutive.lawfile`): stress and strain compressive positive, engineering shear,
components stored as (xx, yy, zz, zx) in 2-D, where xy = yz = 0 and eps_yy = 0, and as Voigt
6-vectors (xx, yy, zz, xy, yz, zx) in 3-D.

Quasi-static stress sigma_s: a hypoelastic-plastic reading of the law (eqs 1-6)
-------------------------------------------------------------------------------------------
Per step, with D the symmetric velocity gradient and w its spin (tension-positive rates):

* strain increment (compressive positive)  d_eps = -D dt,  d_gamma_zx = -2 D_xz dt;
* elastic trial with the law's small-strain moduli at the particle's bulk density
  (A1, A2 in Pa; A4 the shear modulus over P), the normal-shear couplings A3, A5, A6 left out:
      d_sxx = A1 d_exx + A2 (d_eyy + d_ezz)   (and cyclic),   d_tzx = A4 P d_gamma_zx,
  P = sqrt(sxx^2 + syy^2 + szz^2) floored at ``p_floor`` so that a stress-free particle can start
  to carry shear;
* the Jaumann co-rotational terms (Bui et al. 2008, eq 6):  sigma += (w.sigma - sigma.w) dt;
* the law's frictional envelope: the law in simple shear gives tau / P = F4(gamma, rho) (the
  loading branch's A4 times strain, :func:`hybridgran.constitutive.lawfile.law_mobilised_friction`). It is applied
  as a Drucker-Prager cone on the rotation invariants
      sqrt(J2) <= mu_m * P_eq,   P_eq = sqrt(3) p = (sxx + syy + szz) / sqrt(3),
      mu_m = F4(e_acc, rho),
  where sqrt(J2) is |tau| in pure shear and P_eq is P when the three normal stresses are equal,
  so in monotonic simple shear (e_acc = gamma) the stress follows the law exactly; elsewhere P_eq
  <= P (Cauchy-Schwarz), i.e. the cone is the law's strength with P measured isotropically. The
  deviator of a trial outside the cone is scaled back onto it (radial return, no plastic volume
  change); inside it the response is elastic, so unloading is Masing-like.
  e_acc = sum sqrt(2 d_e':d_e') is the accumulated equivalent shear strain (monotone; equal to
  sum |d_gamma| in simple shear);
* cohesionless tension cut-off: if the mean stress p is negative the stress is reset to zero
  (Bui, Fukagawa, Sako & Ohno 2008, Int. J. Numer. Anal. Meth. Geomech. 32, 1537, section 3.3).

The law is evaluated with the bulk density clamped to its valid range. A law whose small-strain
moduli are not usable (non-positive A1 or A4, A2 >= A1, e.g. a polynomial fit that turns over at
the edge of its strain range) falls back to robust secant values of the same law: the median of
A1, A2 over the valid normal-strain range and the largest A4 over the valid shear-strain range; the
run records which was used (``moduli_source``).

Below the critical packing phi_c (0.523, simple cubic) the contact network breaks and the paper
multiplies the quasi-static stress by f(phi) = (phi/phi_c)^n, n = 6 (section 4). Here f acts on the
stress state itself, as an irreversible loss of contacts: when phi falls the stress is scaled by
f(phi_new)/f(phi_old) (so a monotonic loosening from phi_c gives exactly sigma f(phi)), and the
broken network's stiffness is f times the law's moduli; when phi rises again the stress is rebuilt
through those elastic increments rather than restored. (Keeping an unscaled stress and scaling
only the momentum stress lets the hidden state ratchet up through the tension cut-off while a
region is loose, and come back at full strength when it re-compacts: a blow-up.)

Collisional stress sigma_d: kinetic theory
------------------------------------------
Lun, Savage, Jeffrey & Chepurniy (1984, J. Fluid Mech. 140, 223) pressure and shear viscosity in
the form of Gidaspow (1994, *Multiphase Flow and Fluidization*, ch. 9; Ding & Gidaspow 1990), with
the Carnahan-Starling radial distribution g0 = (1 - phi/2) / (1 - phi)^3 (phi capped at
``phi_max``) and an algebraic granular-temperature balance (production by shear = collisional
dissipation; conduction, convection and the compression work neglected, as in Syamlal et al. /
van Wachem et al. 2001). Only the collisional (dense) part of the viscosity is kept: the kinetic
(streaming) part, 10 rho_p d sqrt(pi Theta) / (96 (1 + e) g0) (...)^2, matters only in the dilute
limit, where the algebraic balance fails (it gives Theta ~ 1/phi^2 and a pressure that grows as a
particle flies apart):

    p_c = rho_p phi Theta (1 + 2 (1 + e) phi g0)
    mu_c = K1 sqrt(Theta),  K1 = 4/5 phi^2 rho_p d g0 (1 + e) / sqrt(pi)
    gamma = K2 Theta^{3/2}, K2 = 12 (1 - e^2) g0 rho_p phi^2 / (d sqrt(pi))
    2 mu_c D':D' = gamma   =>   Theta = 2 K1 D':D' / K2 = 2 d^2 D':D' / (15 (1 - e))
    sigma_d = p_c I - 2 mu_c D'      (compressive positive: the viscous term opposes the rate).

In the quasi-static regime it is many orders of magnitude below sigma_s (paper section 2.2).

Density floor: a particle separating from the bulk (a spray of grains) keeps losing continuity
density; below phi = PHI_MIN (0.2) it is held there. Without it the SPH volume m/rho of such a
particle, and the sigma/rho^2 of its collisional pressure (p_c ~ phi gamma_dot^2), grow without bound
and feed back into its strain rate (a runaway seen at paper resolution).
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from hybridgran.constitutive.kernels import law_elastic_moduli, law_mobilised_friction
from hybridgran.jit import JIT

SQRT3 = math.sqrt(3.0)
PHI_MIN = 0.2  # continuity density floor: a particle never stands for material looser than this
N_TABLE = 41


class QuasiStatic(NamedTuple):
    """Scalars of the quasi-static stress update (SI)."""

    rho_lo: float  # law's valid bulk-density range (clamp), kg/m3
    rho_hi: float
    p_floor: float  # floor of P in the shear modulus A4 P, Pa
    phi_critical: float
    phi_exponent: float
    rho_particle: float
    table_rho0: float  # moduli table: first density and step, kg/m3
    table_drho: float


class Kinetic(NamedTuple):
    """Scalars of the kinetic-theory collisional stress (SI)."""

    diameter: float
    restitution: float
    rho_particle: float
    phi_max: float


def elastic_moduli_table(law, rho_lo, rho_hi, n=N_TABLE):
    """(A1, A2, A4) on an even density grid over [rho_lo, rho_hi]: (table (n, 3), source).

    Uses :func:`hybridgran.constitutive.lawfile.law_elastic_moduli`; where those are unusable (A1 <= 0, A4 <= 0 or
    A2 >= A1) the robust secant fallback described in the module docstring."""
    la = law.arrays
    rho = np.linspace(rho_lo, rho_hi, n)
    direct = np.array([law_elastic_moduli(la, r) for r in rho])
    ok = (direct[:, 0] > 0) & (direct[:, 2] > 0) & (direct[:, 1] < direct[:, 0]) & np.all(np.isfinite(direct), 1)
    if np.all(ok):
        return direct, "law_elastic_moduli"
    e_n = np.geomspace(la.e_min_normal, la.e_max_normal, 48)
    e_s = np.geomspace(la.e_min_shear, la.e_max_shear, 48)
    table = np.empty((n, 3))
    for i, r in enumerate(rho):
        a_n = law.coefficients(e_n, la.e_min_shear, r)
        a_s = law.coefficients(la.e_min_normal, e_s, r)
        a1 = a_n[:, 0]
        table[i, 0] = np.median(a1[a1 > 0]) if np.any(a1 > 0) else np.nan
        table[i, 1] = np.median(a_n[:, 1])
        table[i, 2] = a_s[:, 3].max()
    table[:, 1] = np.clip(table[:, 1], 0.0, 0.99 * table[:, 0])
    if not (np.all(np.isfinite(table)) and np.all(table[:, 0] > 0) and np.all(table[:, 2] > 0)):
        from hybridgran.errors import InputError

        raise InputError("law file: no positive small-strain moduli (A1, A4) in its valid range")
    return table, "secant fallback (median A1, A2; max A4 over the valid strain range)"


@numba.njit(**JIT)
def moduli_at(table, qs, rho):
    """Linear interpolation of the moduli table at a (clamped) bulk density."""
    x = (rho - qs.table_rho0) / qs.table_drho
    n = table.shape[0]
    k = int(math.floor(x))
    if k < 0:
        k, f = 0, 0.0
    elif k >= n - 1:
        k, f = n - 2, 1.0
    else:
        f = x - k
    return (
        (1 - f) * table[k, 0] + f * table[k + 1, 0],
        (1 - f) * table[k, 1] + f * table[k + 1, 1],
        (1 - f) * table[k, 2] + f * table[k + 1, 2],
    )


@numba.njit(**JIT)
def mobilised_friction(law, e_acc, rho, qs):
    """mu_m = F4(e_acc, rho) of the law (density clamped to the valid range), floored at 0."""
    r = min(max(rho, qs.rho_lo), qs.rho_hi)
    return max(law_mobilised_friction(law, e_acc, r), 0.0)


@numba.njit(**JIT)
def radial_distribution_cs(phi, phi_max):
    """Carnahan-Starling g0(phi), phi capped at phi_max."""
    p = min(phi, phi_max)
    return (1.0 - 0.5 * p) / (1.0 - p) ** 3


@numba.njit(**JIT)
def collisional_pressure_viscosity(phi, dd, kin):
    """(p_c [Pa], mu_c [Pa s]) at packing phi and D':D' = dd [1/s^2] (algebraic Theta balance)."""
    if phi <= 0.0 or dd <= 0.0:
        return 0.0, 0.0
    e = kin.restitution
    d = kin.diameter
    rp = kin.rho_particle
    g0 = radial_distribution_cs(phi, kin.phi_max)
    sp = math.sqrt(math.pi)
    k1 = 0.8 * phi * phi * rp * d * g0 * (1 + e) / sp
    theta = 2.0 * d * d * dd / (15.0 * (1.0 - e)) if e < 1.0 else 0.0
    return rp * phi * theta * (1 + 2 * (1 + e) * phi * g0), k1 * math.sqrt(theta)


@numba.njit(**JIT)
def packing_factor(phi, qs):
    """(phi / phi_c)^n below phi_c, else 1 (paper section 4)."""
    if phi >= qs.phi_critical:
        return 1.0
    if phi <= 0.0:
        return 0.0
    return (phi / qs.phi_critical) ** qs.phi_exponent


@numba.njit(**JIT)
def quasi_static_update_2d(i, lxx, lxz, lzx, lzz, dt, sig, strain, e_acc, rho, law, qs, table):
    """Advance particle i's sigma_s (sig[i], 4), total strain (strain[i], 4: exx, eyy, ezz, gzx),
    accumulated shear strain e_acc[i] and bulk density rho[i] by one step with velocity gradient
    L = [[lxx, lxz], [lzx, lzz]] (L_ab = du_a/dx_b). Returns c^2 = max(A1, A4 P)/rho (m^2/s^2)."""
    dxx = lxx
    dzz = lzz
    dxz = 0.5 * (lxz + lzx)
    w = 0.5 * (lxz - lzx)
    d_exx = -dxx * dt
    d_ezz = -dzz * dt
    d_g = -2.0 * dxz * dt
    rho_c = min(max(rho[i], qs.rho_lo), qs.rho_hi)
    a1, a2, a4 = moduli_at(table, qs, rho_c)
    f_old = packing_factor(rho[i] / qs.rho_particle, qs)
    a1 *= f_old
    a2 *= f_old
    a4 *= f_old
    sx = sig[i, 0]
    sy = sig[i, 1]
    sz = sig[i, 2]
    t = sig[i, 3]
    p_norm = max(math.sqrt(sx * sx + sy * sy + sz * sz), qs.p_floor)
    nx = sx + a1 * d_exx + a2 * d_ezz + 2.0 * w * t * dt
    ny = sy + a2 * (d_exx + d_ezz)
    nz = sz + a1 * d_ezz + a2 * d_exx - 2.0 * w * t * dt
    nt = t + a4 * p_norm * d_g + w * (sz - sx) * dt
    m = (d_exx + d_ezz) / 3.0
    de = (d_exx - m) ** 2 + m * m + (d_ezz - m) ** 2 + 0.5 * d_g * d_g
    e_new = e_acc[i] + math.sqrt(2.0 * de)
    p = (nx + ny + nz) / 3.0
    if p <= 0.0:
        nx = ny = nz = nt = 0.0
    else:
        mu = mobilised_friction(law, e_new, rho_c, qs)
        ax = nx - p
        ay = ny - p
        az = nz - p
        q = math.sqrt(0.5 * (ax * ax + ay * ay + az * az) + nt * nt)
        q_max = mu * SQRT3 * p
        if q > q_max:
            r = q_max / q
            nx = p + r * ax
            ny = p + r * ay
            nz = p + r * az
            nt = r * nt
    rho_new = max(rho[i] * math.exp(-(dxx + dzz) * dt), PHI_MIN * qs.rho_particle)
    f_new = packing_factor(rho_new / qs.rho_particle, qs)
    if f_new < f_old:
        loss = f_new / f_old
        nx *= loss
        ny *= loss
        nz *= loss
        nt *= loss
    sig[i, 0] = nx
    sig[i, 1] = ny
    sig[i, 2] = nz
    sig[i, 3] = nt
    strain[i, 0] += d_exx
    strain[i, 2] += d_ezz
    strain[i, 3] += d_g
    e_acc[i] = e_new
    rho[i] = rho_new
    p_new = math.sqrt(nx * nx + ny * ny + nz * nz)
    return max(a1, a4 * max(p_new, qs.p_floor), 1e-300) / rho_c


@numba.njit(**JIT)
def quasi_static_update_3d(i, L, dt, sig, strain, e_acc, rho, law, qs, table):
    """Quasi-3-D form of :func:`quasi_static_update_2d`: sig[i] and strain[i] are Voigt 6-vectors
    (xx, yy, zz, xy, yz, zx; engineering shear strains), L[i] the 9 components of du_a/dx_b row by
    row. The same elastic trial (the three shear moduli A4 P), Jaumann terms, Drucker-Prager cone
    on mu_m = F4(e_acc, rho), tension cut-off and (phi/phi_c)^n loss. Returns c^2."""
    l00, l01, l02 = L[i, 0], L[i, 1], L[i, 2]
    l10, l11, l12 = L[i, 3], L[i, 4], L[i, 5]
    l20, l21, l22 = L[i, 6], L[i, 7], L[i, 8]
    d01 = 0.5 * (l01 + l10)
    d12 = 0.5 * (l12 + l21)
    d20 = 0.5 * (l20 + l02)
    w01 = 0.5 * (l01 - l10)  # spin W_ab = (L_ab - L_ba) / 2
    w12 = 0.5 * (l12 - l21)
    w20 = 0.5 * (l20 - l02)
    de0 = -l00 * dt
    de1 = -l11 * dt
    de2 = -l22 * dt
    dg01 = -2.0 * d01 * dt
    dg12 = -2.0 * d12 * dt
    dg20 = -2.0 * d20 * dt
    rho_c = min(max(rho[i], qs.rho_lo), qs.rho_hi)
    a1, a2, a4 = moduli_at(table, qs, rho_c)
    f_old = packing_factor(rho[i] / qs.rho_particle, qs)
    a1 *= f_old
    a2 *= f_old
    a4 *= f_old
    s00, s11, s22 = sig[i, 0], sig[i, 1], sig[i, 2]
    s01, s12, s20 = sig[i, 3], sig[i, 4], sig[i, 5]
    p_norm = max(math.sqrt(s00 * s00 + s11 * s11 + s22 * s22), qs.p_floor)
    g = a4 * p_norm
    # Jaumann terms (W sigma - sigma W) dt, W antisymmetric: W_10 = -w01, W_21 = -w12, W_02 = -w20
    j00 = 2.0 * (w01 * s01 - w20 * s20)
    j11 = 2.0 * (w12 * s12 - w01 * s01)
    j22 = 2.0 * (w20 * s20 - w12 * s12)
    j01 = w01 * (s11 - s00) + w12 * s20 - w20 * s12
    j12 = w12 * (s22 - s11) + w20 * s01 - w01 * s20
    j20 = w20 * (s00 - s22) + w01 * s12 - w12 * s01
    n0 = s00 + a1 * de0 + a2 * (de1 + de2) + j00 * dt
    n1 = s11 + a1 * de1 + a2 * (de2 + de0) + j11 * dt
    n2 = s22 + a1 * de2 + a2 * (de0 + de1) + j22 * dt
    t01 = s01 + g * dg01 + j01 * dt
    t12 = s12 + g * dg12 + j12 * dt
    t20 = s20 + g * dg20 + j20 * dt
    m = (de0 + de1 + de2) / 3.0
    de = (de0 - m) ** 2 + (de1 - m) ** 2 + (de2 - m) ** 2 + 0.5 * (dg01 * dg01 + dg12 * dg12 + dg20 * dg20)
    e_new = e_acc[i] + math.sqrt(2.0 * de)
    p = (n0 + n1 + n2) / 3.0
    if p <= 0.0:
        n0 = n1 = n2 = t01 = t12 = t20 = 0.0
    else:
        mu = mobilised_friction(law, e_new, rho_c, qs)
        b0 = n0 - p
        b1 = n1 - p
        b2 = n2 - p
        q = math.sqrt(0.5 * (b0 * b0 + b1 * b1 + b2 * b2) + t01 * t01 + t12 * t12 + t20 * t20)
        q_max = mu * SQRT3 * p
        if q > q_max:
            r = q_max / q
            n0 = p + r * b0
            n1 = p + r * b1
            n2 = p + r * b2
            t01 *= r
            t12 *= r
            t20 *= r
    rho_new = max(rho[i] * math.exp(-(l00 + l11 + l22) * dt), PHI_MIN * qs.rho_particle)
    f_new = packing_factor(rho_new / qs.rho_particle, qs)
    if f_new < f_old:
        loss = f_new / f_old
        n0 *= loss
        n1 *= loss
        n2 *= loss
        t01 *= loss
        t12 *= loss
        t20 *= loss
    sig[i, 0] = n0
    sig[i, 1] = n1
    sig[i, 2] = n2
    sig[i, 3] = t01
    sig[i, 4] = t12
    sig[i, 5] = t20
    strain[i, 0] += de0
    strain[i, 1] += de1
    strain[i, 2] += de2
    strain[i, 3] += dg01
    strain[i, 4] += dg12
    strain[i, 5] += dg20
    e_acc[i] = e_new
    rho[i] = rho_new
    p_new = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    return max(a1, a4 * max(p_new, qs.p_floor), 1e-300) / rho_c
