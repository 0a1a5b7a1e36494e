"""The stresses of eqs 10-12: the quasi-static stress sigma_s in one of three law forms (scene key
``law.form``) and the collisional stress from kinetic theory, per particle (x horizontal, z vertical,
y across the channel). :func:`quasi_static_update_2d` is the 2-D plane-strain update,
:func:`quasi_static_update_3d` the same on all six components for the quasi-3-D solver.

Convention (as in :mod:`hybridgran.constitutive.lawfile`): stress and strain compressive positive,
engineering shear, components stored as (xx, yy, zz, zx) in 2-D, where xy = yz = 0 and eps_yy = 0,
and as Voigt 6-vectors (xx, yy, zz, xy, yz, zx) in 3-D. Per step, with D the symmetric velocity
gradient and w its spin (tension-positive rates): d_eps = -D dt, d_gamma_zx = -2 D_xz dt.

Per particle three stresses are kept: ``sig0`` the settled geostatic stress (fixed), ``sig_int`` the
intact quasi-static stress and ``sig`` = f(phi) sig_int, the stress the momentum equation sees.

Settled state sigma0 (all forms)
--------------------------------
The bed starts in its geostatic stress (:func:`hybridgran.sph.state.geostatic_stress`):
sigma_zz the weight of the column above, sigma_xx = sigma_yy = K0 sigma_zz with Jaky's
K0 = 1 - sin(atan mu) (Jaky 1944, J. Soc. Hung. Archit. Eng.; the at-rest ratio of a normally
consolidated granular fill), mu = tan of the friction angle the form's cone carries on the plane of
a steady simple shear (:func:`hybridgran.sph.state.shear_plane_friction`): sqrt(3) mu_ss for the
elastoplastic form, mu_s for ``mu_i``, mu_ss sqrt(1 + 2 K0^2) for the paper form (it keeps
sigma0). Where the front/back walls carry friction the column is Janssen's (1895):
sigma_zz = rho g lam (1 - exp(-d / lam)), lam = W / (2 mu_w K0). The settling stage then runs at
full gravity: it removes the lattice's discretisation error, not the weight.

Steady friction mu_ss: the law's F4 (tau/P in simple shear) at the data's largest shear strain and
the scene's initial bulk density (clamped to the law's range); ``mu_i``: mu_s.

Packing multiplier (all forms)
------------------------------
Below phi_c (0.523, simple cubic) the paper multiplies the quasi-static stress by
f(phi) = (phi/phi_c)^n, n = 6 (section 4): a plain, reversible multiplier, sig = f(phi) sig_int.
A loose particle that re-compacts gets its intact stress back. The intact stress is still
cohesionless: where its mean is not compressive the output is zero (below). In every form that is a
cut-off of the output only: the paper form keeps the strain, the others the tension (a parted
particle), so material carries stress again only once it is back at the density where it parted.

``law.form = "paper"``: eqs 1-6 as written
------------------------------------------
    sig_int = sigma0 + A(e_n, e_s, rho_b) . eps          (normal stresses: A1, A2, A3 of eq 1-3)
    tau     = sigma0_tau + (A4, A5, A6) . gamma  P        (eqs 4-6; P = |normal stress vector|)
eps is the strain accumulated from the settled state (eps = 0 at the start of the run) through the
Jaumann rate: eps += d_eps + (w eps - eps w) dt, so a rigid rotation leaves it unchanged (objective;
Bui et al. 2008 use the same rate for the stress). e_n = |(exx, eyy, ezz)|, e_s = |(gxy, gyz, gzx)|
of that strain; A1..A6 the fitted surfaces at the current e_n, e_s and bulk density (clamped to the
law's range), A1..A3 times :meth:`hybridgran.constitutive.lawfile.Law.stress_level_factor` at
P0 = |sigma0 normals| (1 without the law's "stress_level" section). P in eqs 4-6 is the norm of
the total normal stresses sigma0 + A eps: the shear cell shears a bed consolidated to its normal
stress, and F4 = tau/P there is the ratio to that total.
Choices the paper leaves open, and why:
* branch: per particle and step, A1, A2 from the unloading branch when e_n decreased in the step
  and A3..A6 from it when e_s decreased (the shear cell's own definition: loading while the scalar
  strain grows). The fitted unloading surface is used only where it is a usable stiffness that
  carries no more than loading at the same strain (0 < A1u <= A1, 0 <= A2u < A1u; 0 <= A4u <= A4,
  the unloading curve below the loading one as in any hysteresis loop); elsewhere the loading one,
  so a fit that turns over cannot make a negative or runaway stiffness (the embedded law's
  unloading fit gives A1 = -9.6e7 Pa and F4 = 6 at its smallest strains: it is never used).
* strain range: the accumulated strain is capped at the data's largest scalar strains (its
  direction kept): beyond them the cell is in steady flow, where the stress no longer depends on
  strain, so further strain is flow, not stored strain; without the cap the Jaumann-accumulated
  small-strain tensor of a flowing region grows to e_n ~ 5 in 0.15 s and its extrapolated stress
  has no meaning.
* reversal: no memory of the reversal point; the branches join at the same total strain (the
  secant form gives the stress from the strain directly), so a reversal may jump by the
  difference of the two surfaces there, which the law defines and the fit bounds.
* shear couplings: the shear block of eqs 4-6, [[A4, A5, A6], [A6, A4, A5], [A5, A6, A4]] (times
  P), is kept positive definite by scaling A5, A6 down to |A5| + |A6| <= A4 (diagonal dominance)
  where the fit exceeds it. The embedded law's secants at the smallest shear strains have
  A5 ~ A6 ~ 2.5 A4 (163, 161 against 66 at 2e-4), an indefinite block: a shear mode of negative
  stiffness that grows without bound (the quasi-3-D paper bed blew up at 0.25 s); in 2-D plane
  strain A5, A6 do not act.
* strain reset: never (beyond the cap above); sigma0 stays the particle's settled stress.
* out-of-plane shears: in 2-D plane strain txy = A5 gzx P and tyz = A6 gzx P do not act in the
  x-z momentum balance and are not stored; tzx = A4 gzx P.
* no yield surface and no flow rule: the paper's law has none.

``law.form = "elastoplastic"``: a hypoelastic-plastic reading
-------------------------------------------------------------
* elastic trial with the law's small-strain moduli at the bulk density (A1, A2 in Pa; A4 the shear
  modulus over P, :func:`elastic_moduli_table`; A3, A5, A6 left out):
      d_sxx = A1 d_exx + A2 (d_eyy + d_ezz) (and cyclic),  d_tzx = A4 P d_gamma_zx,
  P = sqrt(sxx^2 + syy^2 + szz^2) floored at ``p_floor``;
* Jaumann terms (Bui, Fukagawa, Sako & Ohno 2008, Int. J. Numer. Anal. Meth. Geomech. 32, 1537, eq 6):
  sigma += (w sigma - sigma w) dt;
* a Drucker-Prager cone sqrt(J2) <= mu_m sqrt(3) p (sqrt(J2) = |tau| in pure shear, sqrt(3) p = P
  for equal normal stresses), mu_m = max(F4(e_acc, rho), mu_ss): the law's hardening with its
  steady friction as a floor. Without a floor the settled bed (e_acc = 0) starts frictionless
  (F4(0) = 0), and F4 at the data's smallest shear strain (0.005-0.013 for the embedded law) is
  below what the K0 state mobilises in this measure ((1 - K0)/(1 + 2 K0)), so the settled
  state would be returned to isotropy at the first step. With the floor the form is a
  Drucker-Prager cone of the law's steady friction (as Bui et al. 2008, with a constant friction
  angle) wherever F4 has not hardened past it, and the law's F4 beyond; the floor gives up the
  law's hardening branch in monotonic shear (the elastic line A4 P gamma reaches mu_ss first).
  Radial return of the deviator, elastic inside the cone, with the plastic dilatancy the shear cell
  measures where the law has a "dilatancy" section: the return's plastic shear strain d_gamma_p (the
  stress excess over A4 P, at most the step's equivalent shear strain) changes the volume by
  beta d_gamma_p, beta = k (phi - phi_c) (Pailha & Pouliquen 2009, J. Fluid Mech. 633, 115; k, phi_c
  fitted to the simple-shear runs' -d eps_zz / d gamma_zx: dense packings dilate, those looser than
  phi_c contract), so the elastic compression and the mean stress rise by K beta d_gamma_p
  (K = (A1 + 2 A2)/3) and the cone is taken at that mean stress (Bui et al. 2008 use a constant
  dilatancy angle). Sheared material thus tends to phi_c, the critical state, as in the cell.
  e_acc = sum sqrt(2 d_e':d_e') is the accumulated equivalent shear strain;
* cohesionless tension cut-off: where the trial p <= 0 the particle has parted: its output stress
  is zero and its intact stress isotropic, p_int = its mean when it parted plus the bulk modulus
  (A1 + 2 A2)/3 times the volumetric strain since, ln(rho/rho_parted) from the density (so the
  density floor bounds it); it carries stress again once re-compaction brings p_int above zero.
  Bui et al. (2008, 3.3) reset the stress to zero instead; then the stress-free density is
  wherever a particle last parted, and material loosened in the flow (down to phi ~ 0.25) stays
  loose at rest with no force to re-compact it: 14-17 % of the paper bed's deposit below phi = 0.5
  (docs/measurements.md). Keeping the tension makes the stress-free density that of the bed.

A law whose small-strain moduli are not usable (non-positive A1 or A4, A2 >= A1) falls back to
robust secant values of the same law: the median of A1, A2 over the valid normal-strain range and
the largest A4 over the valid shear-strain range; the run records which (``moduli_source``).

``law.form = "mu_i"``: mu(I) rheology, elasto-viscoplastic
------------------------------------------------------------
The same elastic trial, Jaumann terms, cut-off and return as "elastoplastic", with the cone
sqrt(J2) <= mu(I) p (Jop, Forterre & Pouliquen 2006, Nature 441, 727: |tau| = mu(I) p with
|tau| = sqrt(J2)), mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1), I = gamma_dot d / sqrt(p / rho_p),
gamma_dot = sqrt(2 D':D') (= |d gamma/dt| in simple shear), d the grain diameter, mu_s, mu_2, I0 from
the law's "mu_i" section (the same DEM shear cell). This is the elasto-viscoplastic form of
Dunatunga & Kamrin (2015, J. Fluid Mech. 779, 483): the pressure comes from the bed's compaction
with the law's small-strain stiffness (bulk modulus (A1 + 2 A2)/3 of the moduli table), and the
elastic response is what regularises the rheology at vanishing shear rate, where a purely viscous
mu(I) fluid's viscosity mu p / gamma_dot diverges (regularised instead by a cap in Lagree, Staron &
Popinet 2011, J. Fluid Mech. 686, 378, or Chauchat & Medale 2014, J. Fluid Mech. 751, 186); it keeps
the explicit time step the sound speed's. The dilatancy law phi(I) is not imposed (phi follows
from continuity).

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

from hybridgran.constitutive.kernels import density_weight, law_elastic_moduli, law_mobilised_friction, secant_basis
from hybridgran.jit import JIT, STRICT  # STRICT: the law's sums keep IEEE expm1 (constitutive.kernels)

SQRT3 = math.sqrt(3.0)
PHI_MIN = 0.2  # continuity density floor: a particle never stands for material looser than this
N_TABLE = 41
ELASTOPLASTIC, PAPER, MU_I = 0, 1, 2  # QuasiStatic.form: the index in config.scene.LAW_FORMS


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
    form: int = ELASTOPLASTIC  # ELASTOPLASTIC, PAPER or MU_I
    mu_floor: float = 0.0  # elastoplastic: the steady friction under F4(e_acc)
    diameter: float = 0.0  # mu_i: grain diameter d of I, m
    mu_s: float = 0.0  # mu_i: mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1)
    mu_2: float = 0.0
    i0: float = 1.0
    level_ref: float = 1.0  # paper: A1..A3 times (P0 / level_ref)^level_exp (Law.stress_level_factor)
    level_exp: float = 0.0
    dil_k: float = 0.0  # elastoplastic: plastic dilatancy beta = dil_k (phi - dil_phi_c) (law's "dilatancy")
    dil_phi_c: float = 0.0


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


def steady_friction(law, rho):
    """mu_ss: the law's F4 at the data's largest shear strain at bulk density rho (clamped)."""
    la = law.arrays
    r = min(max(rho, la.rho_lo), la.rho_hi)
    return float(law_mobilised_friction(la, la.e_max_shear, r))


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
    """mu_m = F4(e_acc, rho) of the law (density clamped to the valid range), floored at qs.mu_floor."""
    r = min(max(rho, qs.rho_lo), qs.rho_hi)
    return max(law_mobilised_friction(law, e_acc, r), qs.mu_floor, 0.0)


@numba.njit(**JIT)
def friction_mu_i(shear_rate, p, qs):
    """mu(I), I = gamma_dot d / sqrt(p / rho_p) (Jop et al. 2006); mu_2 where p = 0."""
    if p <= 0.0:
        return qs.mu_2
    inertial = shear_rate * qs.diameter / math.sqrt(p / qs.rho_particle)
    if inertial <= 0.0:
        return qs.mu_s
    return qs.mu_s + (qs.mu_2 - qs.mu_s) / (qs.i0 / inertial + 1.0)


@numba.njit(**JIT)
def cone_limit(p, e_acc, rho, shear_rate, law, qs):
    """The largest sqrt(J2) at mean stress p: mu_m sqrt(3) p (elastoplastic) or mu(I) p (mu_i)."""
    if qs.form == MU_I:
        return friction_mu_i(shear_rate, p, qs) * p
    return mobilised_friction(law, e_acc, rho, qs) * SQRT3 * p


@numba.njit(**JIT)
def dilated_mean_stress(p, q, q_max, shear_increment, a1, a2, a4, p_norm, rho, qs):
    """Mean stress after the plastic dilatancy of a return from q to q_max: p + K beta d_gamma_p, with
    beta = dil_k (phi - dil_phi_c), K = (A1 + 2 A2)/3, and the plastic shear strain d_gamma_p the
    stress excess over the shear stiffness A4 P, at most the step's equivalent shear strain (the flow
    cannot shear more than the material did). The plastic strain expands the volume by beta d_gamma_p,
    so at a given total strain the elastic compression, and p, grow by K beta d_gamma_p: a dilatant
    material pushes its surroundings apart (and a loose one, beta < 0, loses pressure and contracts)."""
    if qs.dil_k == 0.0:
        return p
    d_gamma_p = min((q - q_max) / max(a4 * p_norm, 1e-300), shear_increment)
    beta = qs.dil_k * (rho / qs.rho_particle - qs.dil_phi_c)
    return p + (a1 + 2.0 * a2) / 3.0 * beta * d_gamma_p


@numba.njit(**JIT)
def plastic_return(p, q, shear_increment, dt, e_acc, rho_c, rho, a1, a2, a4, p_norm, law, qs):
    """(p, r) of the trial state (mean stress p, deviator norm q = sqrt(J2)) after the return to the
    cone: the mean stress with the plastic dilatancy, and the factor r <= 1 of the deviator (1: elastic)."""
    shear_rate = shear_increment / dt if dt > 0.0 else 0.0
    q_max = cone_limit(p, e_acc, rho_c, shear_rate, law, qs)
    if q <= q_max:
        return p, 1.0
    p_d = dilated_mean_stress(p, q, q_max, shear_increment, a1, a2, a4, p_norm, rho, qs)
    if p_d != p:
        q_max = cone_limit(max(p_d, 0.0), e_acc, rho_c, shear_rate, law, qs)
    return p_d, min(q_max / q, 1.0)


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
def level_factor(s0, s1, s2, qs):
    """Law.stress_level_factor at P0 = |(s0, s1, s2)|, the settled normal stresses."""
    if qs.level_exp == 0.0:
        return 1.0
    p0 = max(math.sqrt(s0 * s0 + s1 * s1 + s2 * s2), 1e-3 * qs.level_ref)
    return (p0 / qs.level_ref) ** qs.level_exp


@numba.njit(**STRICT)
def _normal_secants(law, e, t, branch):
    """(A1, A2) of ``branch`` at normal strain e: law_secant's sums, each basis value shared."""
    c = law.coef[branch]
    scales = law.scales[0]
    a1 = 0.0
    a2 = 0.0
    for i in range(scales.shape[0]):
        phi = secant_basis(scales[i], e)
        a1 += phi * (c[0, i, 0] * (1.0 - t) + c[0, i, 1] * t)
        a2 += phi * (c[1, i, 0] * (1.0 - t) + c[1, i, 1] * t)
    return a1, a2


@numba.njit(**STRICT)
def _shear_secants(law, e, t, branch):
    """(A3, A4, A5, A6) of ``branch`` at shear strain e, the basis evaluated once."""
    c = law.coef[branch]
    scales = law.scales[1]
    a3 = 0.0
    a4 = 0.0
    a5 = 0.0
    a6 = 0.0
    for i in range(scales.shape[0]):
        phi = secant_basis(scales[i], e)
        a3 += phi * (c[2, i, 0] * (1.0 - t) + c[2, i, 1] * t)
        a4 += phi * (c[3, i, 0] * (1.0 - t) + c[3, i, 1] * t)
        a5 += phi * (c[4, i, 0] * (1.0 - t) + c[4, i, 1] * t)
        a6 += phi * (c[5, i, 0] * (1.0 - t) + c[5, i, 1] * t)
    return a3, a4, a5, a6


@numba.njit(**JIT)
def branch_moduli(law, e_n, e_s, rho, unload_n, unload_s):
    """(A1, A2, A3, A4, A5, A6) of the branch per scalar strain (see "paper"); the loading surface
    where the unloading one is not a usable stiffness (0 < A1u <= A1, 0 <= A2u < A1u; 0 <= A4u <= A4)."""
    t = density_weight(law, rho)
    a1, a2 = _normal_secants(law, e_n, t, 0)
    if unload_n:
        u1, u2 = _normal_secants(law, e_n, t, 1)
        if 0.0 < u1 <= a1 and 0.0 <= u2 < u1:
            a1, a2 = u1, u2
    a3, a4, a5, a6 = _shear_secants(law, e_s, t, 0)
    if unload_s:
        u3, u4, u5, u6 = _shear_secants(law, e_s, t, 1)
        if 0.0 <= u4 <= a4:
            a3, a4, a5, a6 = u3, u4, u5, u6
    coupling = abs(a5) + abs(a6)
    if coupling > a4:  # keep the shear block positive definite (module docstring)
        r = max(a4, 0.0) / coupling
        a5 *= r
        a6 *= r
    return a1, a2, a3, a4, a5, a6


@numba.njit(**JIT)
def parted_mean_stress(trace_old, a1, a2, rho_old, rho_new):
    """Mean intact stress of a parted particle after a step: the old mean plus the bulk modulus
    (A1 + 2 A2)/3 times the volumetric strain the density records, ln(rho_new/rho_old): the trial's
    mean, save that the density floor bounds the tension a spray can store."""
    return trace_old / 3.0 + (a1 + 2.0 * a2) / 3.0 * math.log(rho_new / rho_old)


@numba.njit(**STRICT)
def shift_parted_tension(active, sig_int, rho_old, rho, table, qs):
    """After a density filter: a parted particle's tension records its density since it parted (the
    module docstring), so the filter's change of density, rho_old[j] -> rho[active[j]], moves its
    mean intact stress as a step of that volumetric strain would (:func:`parted_mean_stress`, the
    moduli at the old density). Compressive particles keep their stress."""
    for j in range(len(active)):
        i = active[j]
        trace = sig_int[i, 0] + sig_int[i, 1] + sig_int[i, 2]
        if trace > 0.0:
            continue
        a1, a2, _ = moduli_at(table, qs, min(max(rho_old[j], qs.rho_lo), qs.rho_hi))
        shift = parted_mean_stress(trace, a1, a2, rho_old[j], rho[i]) - trace / 3.0
        for c in range(3):
            sig_int[i, c] += shift


@numba.njit(**JIT)
def new_density(rho, trace_l, dt, qs):
    """Continuity over one step, floored at PHI_MIN."""
    return max(rho * math.exp(-trace_l * dt), PHI_MIN * qs.rho_particle)


@numba.njit(**JIT)
def quasi_static_update_2d(i, lxx, lxz, lzx, lzz, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs, table):
    """Advance particle i's stresses (sig[i] = f(phi) sig_int[i], 4), strain (strain[i], 4: exx, eyy,
    ezz, gzx), accumulated shear strain e_acc[i] and bulk density rho[i] by one step with velocity
    gradient L = [[lxx, lxz], [lzx, lzz]] (L_ab = du_a/dx_b), in the form qs.form; sig0[i] is the
    settled stress. Returns c^2 (m^2/s^2) from the law's stiffness."""
    if qs.form == PAPER:
        return _paper_update_2d(i, lxx, lxz, lzx, lzz, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs)
    dxx = lxx
    dzz = lzz
    dxz = 0.5 * (lxz + lzx)
    w = 0.5 * (lxz - lzx)
    d_exx = -dxx * dt
    d_ezz = -dzz * dt
    d_g = -2.0 * dxz * dt
    rho_c = min(max(rho[i], qs.rho_lo), qs.rho_hi)
    a1, a2, a4 = moduli_at(table, qs, rho_c)
    sx = sig_int[i, 0]
    sy = sig_int[i, 1]
    sz = sig_int[i, 2]
    t = sig_int[i, 3]
    p_norm = max(math.sqrt(sx * sx + sy * sy + sz * sz), qs.p_floor)
    nx = sx + a1 * d_exx + a2 * d_ezz + 2.0 * w * t * dt
    ny = sy + a2 * (d_exx + d_ezz)
    nz = sz + a1 * d_ezz + a2 * d_exx - 2.0 * w * t * dt
    nt = t + a4 * p_norm * d_g + w * (sz - sx) * dt
    m = (d_exx + d_ezz) / 3.0
    de = (d_exx - m) ** 2 + m * m + (d_ezz - m) ** 2 + 0.5 * d_g * d_g
    e_new = e_acc[i] + math.sqrt(2.0 * de)
    p = (nx + ny + nz) / 3.0
    rho_new = new_density(rho[i], dxx + dzz, dt, qs)
    if p <= 0.0:  # parted: isotropic tension kept, none of it output (module docstring)
        nx = ny = nz = parted_mean_stress(sig_int[i, 0] + sig_int[i, 1] + sig_int[i, 2], a1, a2, rho[i], rho_new)
        nt = 0.0
    else:
        ax = nx - p
        ay = ny - p
        az = nz - p
        q = math.sqrt(0.5 * (ax * ax + ay * ay + az * az) + nt * nt)
        p_r, r = plastic_return(p, q, math.sqrt(2.0 * de), dt, e_new, rho_c, rho[i], a1, a2, a4, p_norm, law, qs)
        if r < 1.0 or p_r != p:
            p = p_r
            nx = p + r * ax
            ny = p + r * ay
            nz = p + r * az
            nt = r * nt
    f = packing_factor(rho_new / qs.rho_particle, qs) if p > 0.0 else 0.0
    sig_int[i, 0] = nx
    sig_int[i, 1] = ny
    sig_int[i, 2] = nz
    sig_int[i, 3] = nt
    sig[i, 0] = f * nx
    sig[i, 1] = f * ny
    sig[i, 2] = f * nz
    sig[i, 3] = f * nt
    strain[i, 0] += d_exx
    strain[i, 2] += d_ezz
    strain[i, 3] += d_g
    e_acc[i] = e_new
    rho[i] = rho_new
    p_new = math.sqrt(nx * nx + ny * ny + nz * nz) if p > 0.0 else 0.0
    return max(a1, a4 * max(p_new, qs.p_floor), 1e-300) / rho_c


@numba.njit(**JIT)
def _paper_update_2d(i, lxx, lxz, lzx, lzz, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs):
    """The "paper" form of :func:`quasi_static_update_2d` (module docstring)."""
    dxz = 0.5 * (lxz + lzx)
    w = 0.5 * (lxz - lzx)
    exx, ezz, g = strain[i, 0], strain[i, 2], strain[i, 3]
    en_old = math.sqrt(exx * exx + ezz * ezz)
    es_old = abs(g)
    # Jaumann-rotated accumulated strain (engineering shear g = 2 e_xz)
    nxx = exx - lxx * dt + w * g * dt
    nzz = ezz - lzz * dt - w * g * dt
    ng = g - 2.0 * dxz * dt + 2.0 * w * (ezz - exx) * dt
    e_n = math.sqrt(nxx * nxx + nzz * nzz)
    e_s = abs(ng)
    if e_n > law.e_max_normal:  # beyond the data's strain range: steady flow, not stored strain
        nxx *= law.e_max_normal / e_n
        nzz *= law.e_max_normal / e_n
        e_n = law.e_max_normal
    if e_s > law.e_max_shear:
        ng *= law.e_max_shear / e_s
        e_s = law.e_max_shear
    m = -(lxx + lzz) * dt / 3.0
    de = (-lxx * dt - m) ** 2 + m * m + (-lzz * dt - m) ** 2 + 2.0 * (dxz * dt) ** 2
    rho_new = new_density(rho[i], lxx + lzz, dt, qs)
    rho_c = min(max(rho_new, qs.rho_lo), qs.rho_hi)
    a1, a2, a3, a4, a5, a6 = branch_moduli(law, e_n, e_s, rho_c, e_n < en_old, e_s < es_old)
    s0x, s0y, s0z = sig0[i, 0], sig0[i, 1], sig0[i, 2]
    lv = level_factor(s0x, s0y, s0z, qs)
    nx = s0x + lv * (a1 * nxx + a2 * nzz + a3 * ng)
    ny = s0y + lv * a2 * (nxx + nzz)
    nz = s0z + lv * (a1 * nzz + a2 * nxx + a3 * ng)
    pn = math.sqrt(nx * nx + ny * ny + nz * nz)
    nt = sig0[i, 3] + a4 * ng * pn
    if nx + ny + nz <= 0.0:  # cohesionless: no stress; the strain is kept
        nx = ny = nz = nt = 0.0
        pn = 0.0
    f = packing_factor(rho_new / qs.rho_particle, qs)
    sig_int[i, 0] = nx
    sig_int[i, 1] = ny
    sig_int[i, 2] = nz
    sig_int[i, 3] = nt
    sig[i, 0] = f * nx
    sig[i, 1] = f * ny
    sig[i, 2] = f * nz
    sig[i, 3] = f * nt
    strain[i, 0] = nxx
    strain[i, 2] = nzz
    strain[i, 3] = ng
    e_acc[i] += math.sqrt(2.0 * de)
    rho[i] = rho_new
    return max(lv * a1, a4 * max(pn, qs.p_floor), 1e-300) / rho_c


@numba.njit(**JIT)
def _jaumann_6(w01, w12, w20, s00, s11, s22, s01, s12, s20):
    """(W s - s W) of a symmetric tensor s (tensor shear components), W_01 = w01 etc."""
    j00 = 2.0 * (w01 * s01 - w20 * s20)
    j11 = 2.0 * (w12 * s12 - w01 * s01)
    j22 = 2.0 * (w20 * s20 - w12 * s12)
    j01 = w01 * (s11 - s00) + w12 * s20 - w20 * s12
    j12 = w12 * (s22 - s11) + w20 * s01 - w01 * s20
    j20 = w20 * (s00 - s22) + w01 * s12 - w12 * s01
    return j00, j11, j22, j01, j12, j20


@numba.njit(**JIT)
def quasi_static_update_3d(i, L, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs, table):
    """Quasi-3-D form of :func:`quasi_static_update_2d`: sig[i], sig_int[i], sig0[i] and strain[i] are
    Voigt 6-vectors (xx, yy, zz, xy, yz, zx; engineering shear strains), L[i] the 9 components of
    du_a/dx_b row by row. Returns c^2."""
    if qs.form == PAPER:
        return _paper_update_3d(i, L, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs)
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
    s00, s11, s22 = sig_int[i, 0], sig_int[i, 1], sig_int[i, 2]
    s01, s12, s20 = sig_int[i, 3], sig_int[i, 4], sig_int[i, 5]
    p_norm = max(math.sqrt(s00 * s00 + s11 * s11 + s22 * s22), qs.p_floor)
    g = a4 * p_norm
    j00, j11, j22, j01, j12, j20 = _jaumann_6(w01, w12, w20, s00, s11, s22, s01, s12, s20)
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
    rho_new = new_density(rho[i], l00 + l11 + l22, dt, qs)
    if p <= 0.0:  # parted: isotropic tension kept, none of it output (module docstring)
        n0 = n1 = n2 = parted_mean_stress(s00 + s11 + s22, a1, a2, rho[i], rho_new)
        t01 = t12 = t20 = 0.0
    else:
        b0 = n0 - p
        b1 = n1 - p
        b2 = n2 - p
        q = math.sqrt(0.5 * (b0 * b0 + b1 * b1 + b2 * b2) + t01 * t01 + t12 * t12 + t20 * t20)
        p_r, r = plastic_return(p, q, math.sqrt(2.0 * de), dt, e_new, rho_c, rho[i], a1, a2, a4, p_norm, law, qs)
        if r < 1.0 or p_r != p:
            p = p_r
            n0 = p + r * b0
            n1 = p + r * b1
            n2 = p + r * b2
            t01 *= r
            t12 *= r
            t20 *= r
    f = packing_factor(rho_new / qs.rho_particle, qs) if p > 0.0 else 0.0
    _store_6(sig_int, sig, i, f, n0, n1, n2, t01, t12, t20)
    strain[i, 0] += de0
    strain[i, 1] += de1
    strain[i, 2] += de2
    strain[i, 3] += dg01
    strain[i, 4] += dg12
    strain[i, 5] += dg20
    e_acc[i] = e_new
    rho[i] = rho_new
    p_new = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2) if p > 0.0 else 0.0
    return max(a1, a4 * max(p_new, qs.p_floor), 1e-300) / rho_c


@numba.njit(**JIT)
def _store_6(sig_int, sig, i, f, n0, n1, n2, t01, t12, t20):
    """sig_int[i] = the intact stress, sig[i] = f times it."""
    sig_int[i, 0] = n0
    sig_int[i, 1] = n1
    sig_int[i, 2] = n2
    sig_int[i, 3] = t01
    sig_int[i, 4] = t12
    sig_int[i, 5] = t20
    for k in range(6):
        sig[i, k] = f * sig_int[i, k]


@numba.njit(**JIT)
def _paper_update_3d(i, L, dt, sig, sig_int, sig0, strain, e_acc, rho, law, qs):
    """The "paper" form of :func:`quasi_static_update_3d` (module docstring)."""
    l00, l01, l02 = L[i, 0], L[i, 1], L[i, 2]
    l10, l11, l12 = L[i, 3], L[i, 4], L[i, 5]
    l20, l21, l22 = L[i, 6], L[i, 7], L[i, 8]
    d01 = 0.5 * (l01 + l10)
    d12 = 0.5 * (l12 + l21)
    d20 = 0.5 * (l20 + l02)
    w01 = 0.5 * (l01 - l10)
    w12 = 0.5 * (l12 - l21)
    w20 = 0.5 * (l20 - l02)
    e0, e1, e2 = strain[i, 0], strain[i, 1], strain[i, 2]
    g01, g12, g20 = strain[i, 3], strain[i, 4], strain[i, 5]
    en_old = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    es_old = math.sqrt(g01 * g01 + g12 * g12 + g20 * g20)
    j00, j11, j22, j01, j12, j20 = _jaumann_6(w01, w12, w20, e0, e1, e2, 0.5 * g01, 0.5 * g12, 0.5 * g20)
    e0 += (-l00 + j00) * dt
    e1 += (-l11 + j11) * dt
    e2 += (-l22 + j22) * dt
    g01 += (-2.0 * d01 + 2.0 * j01) * dt
    g12 += (-2.0 * d12 + 2.0 * j12) * dt
    g20 += (-2.0 * d20 + 2.0 * j20) * dt
    e_n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    e_s = math.sqrt(g01 * g01 + g12 * g12 + g20 * g20)
    if e_n > law.e_max_normal:  # beyond the data's strain range: steady flow, not stored strain
        r = law.e_max_normal / e_n
        e0, e1, e2, e_n = e0 * r, e1 * r, e2 * r, law.e_max_normal
    if e_s > law.e_max_shear:
        r = law.e_max_shear / e_s
        g01, g12, g20, e_s = g01 * r, g12 * r, g20 * r, law.e_max_shear
    m = (l00 + l11 + l22) / 3.0
    de = ((l00 - m) ** 2 + (l11 - m) ** 2 + (l22 - m) ** 2 + 2.0 * (d01 * d01 + d12 * d12 + d20 * d20)) * dt * dt
    rho_new = new_density(rho[i], l00 + l11 + l22, dt, qs)
    rho_c = min(max(rho_new, qs.rho_lo), qs.rho_hi)
    a1, a2, a3, a4, a5, a6 = branch_moduli(law, e_n, e_s, rho_c, e_n < en_old, e_s < es_old)
    lv = level_factor(sig0[i, 0], sig0[i, 1], sig0[i, 2], qs)
    n0 = sig0[i, 0] + lv * (a1 * e0 + a2 * (e1 + e2) + a3 * (g01 + g20))
    n1 = sig0[i, 1] + lv * (a1 * e1 + a2 * (e0 + e2) + a3 * (g01 + g12))
    n2 = sig0[i, 2] + lv * (a1 * e2 + a2 * (e0 + e1) + a3 * (g20 + g12))
    pn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    t01 = sig0[i, 3] + (a4 * g01 + a5 * g20 + a6 * g12) * pn
    t12 = sig0[i, 4] + (a4 * g12 + a5 * g01 + a6 * g20) * pn
    t20 = sig0[i, 5] + (a4 * g20 + a5 * g12 + a6 * g01) * pn
    if n0 + n1 + n2 <= 0.0:  # cohesionless: no stress; the strain is kept
        n0 = n1 = n2 = t01 = t12 = t20 = 0.0
        pn = 0.0
    f = packing_factor(rho_new / qs.rho_particle, qs)
    _store_6(sig_int, sig, i, f, n0, n1, n2, t01, t12, t20)
    strain[i, 0] = e0
    strain[i, 1] = e1
    strain[i, 2] = e2
    strain[i, 3] = g01
    strain[i, 4] = g12
    strain[i, 5] = g20
    e_acc[i] += math.sqrt(2.0 * de)
    rho[i] = rho_new
    return max(lv * a1, a4 * max(pn, qs.p_floor), 1e-300) / rho_c
