"""Fit the law of :mod:`hybridgran.constitutive.lawfile` to DEM states, and solve A1..A6 state by state.

Per state, eqs 1-3 and eqs 4-6 are two 3x3 linear systems for (A1, A2, A3) and (A4, A5, A6). In a
periodic shear cell most strain components vanish, so some states are singular or ill-conditioned
(e.g. where ezz changes sign); those are flagged by their condition number, never fitted raw.

The fit instead matches the stresses the law predicts (bounded linear least squares): with
A_k = sum c_ij phi_ij(e, rho), eqs 1-3 are linear in the c's of A1..A3, and eqs 4-6 (with P taken
from the DEM stress) linear in those of
A4..A6, so each group is one weighted linear least-squares problem over all states together.
"""

import numpy as np
from scipy.optimize import lsq_linear

from hybridgran.constitutive.lawfile import (
    BRANCHES,
    COEFFICIENTS,
    FORMAT,
    N_DENSITY_POWERS,
    N_STRAIN_SCALES,
    UNITS,
    VERSION,
    basis,
)

ILL_CONDITIONED = 1e6
RIDGE = 1e-8  # relative Tikhonov term: keeps coefficients the data do not excite (A5, A6) near 0
# In loading, stress grows with strain and with density for these terms (compression stiffness, K0 stress,
# mobilised friction): their coefficients are fitted non-negative, which keeps the small-strain
# moduli positive; a post-peak softening is then not represented (it shows in the fit residual).
NON_NEGATIVE = ("A1", "A2", "A4")
COEFFICIENT_BOUND = 2.0  # |c| <= 2 x the group's stress scale (see fit_group)
STRESS_LEVEL_EXPONENTS = np.round(np.arange(0.0, 1.51, 0.125), 3)  # searched by the training residual


def normal_matrix(strain):
    """Rows of eqs 1-3: sigma_n = M @ (A1, A2, A3); strain (n, 6) -> (n, 3, 3)."""
    exx, eyy, ezz, gxy, gyz, gzx = strain.T
    return np.stack(
        [
            np.stack([exx, eyy + ezz, gxy + gzx], -1),
            np.stack([eyy, exx + ezz, gxy + gyz], -1),
            np.stack([ezz, eyy + exx, gzx + gyz], -1),
        ],
        1,
    )


def shear_matrix(strain):
    """Rows of eqs 4-6: tau / P = M @ (A4, A5, A6); strain (n, 6) -> (n, 3, 3)."""
    exx, eyy, ezz, gxy, gyz, gzx = strain.T
    return np.stack([np.stack([gxy, gzx, gyz], -1), np.stack([gyz, gxy, gzx], -1), np.stack([gzx, gyz, gxy], -1)], 1)


def solve_states(strain, stress, sigma0=None):
    """A1..A6 (n, 6) and condition numbers (n, 2) of the per-state 3x3 systems (NaN when singular);
    stress is sigma - sigma0, P of eqs 4-6 that of the whole stress (sigma0 default 0)."""
    strain = np.atleast_2d(strain)
    stress = np.atleast_2d(stress)
    p = _pressure(stress, sigma0)
    out = np.full((len(strain), 6), np.nan)
    cond = np.full((len(strain), 2), np.inf)
    for g, (mat, rhs) in enumerate(
        (
            (normal_matrix(strain), stress[:, :3]),
            (shear_matrix(strain), stress[:, 3:] / np.where(p > 0, p, np.nan)[:, None]),
        )
    ):
        for i in range(len(strain)):
            m = mat[i]
            if not np.all(np.isfinite(m)) or not np.all(np.isfinite(rhs[i])):
                continue
            c = np.linalg.cond(m)
            cond[i, g] = c
            if np.isfinite(c) and c < 1e14:
                out[i, 3 * g : 3 * g + 3] = np.linalg.solve(m, rhs[i])
    return out, cond


def _pressure(stress, sigma0):
    """P of eqs 4-6: the norm of the whole normal stress, sigma0 + (sigma - sigma0)."""
    total = stress[:, :3] if sigma0 is None else stress[:, :3] + np.asarray(sigma0, float)[:, :3]
    return np.linalg.norm(total, axis=1)


def stress_level_factor(sigma0, stress_level):
    """(P0 / reference)^exponent per state, P0 = |sigma0's normal stresses| (1 without a stress level)."""
    if stress_level is None or sigma0 is None:
        return 1.0
    from hybridgran.constitutive.lawfile import level_factor

    return level_factor(stress_level, np.linalg.norm(np.asarray(sigma0, float)[:, :3], axis=1))


def _design(strain, rho, cfg, group, p=None):
    """Least-squares design: rows = 3 stress components per state, columns = 3 coefficients x 8."""
    e_n = np.linalg.norm(strain[:, :3], axis=1)
    e_s = np.linalg.norm(strain[:, 3:], axis=1)
    dens = cfg["rho_range"]
    phin = basis(e_n, rho, cfg["scales_normal"], *dens)
    phis = basis(e_s, rho, cfg["scales_shear"], *dens)
    n = len(strain)
    nb = N_STRAIN_SCALES * N_DENSITY_POWERS
    if group == 0:
        mat = normal_matrix(strain)
        phis_by_k = (phin, phin, phis)
    else:
        mat = shear_matrix(strain) * p[:, None, None]
        phis_by_k = (phis, phis, phis)
    design = np.zeros((n, 3, 3 * nb))
    for k in range(3):
        design[:, :, k * nb : (k + 1) * nb] = mat[:, :, k : k + 1] * phis_by_k[k].reshape(n, 1, nb)
    return design.reshape(3 * n, 3 * nb)


def fit_group(strain, stress, rho, weight, cfg, group, branch="loading", sigma0=None, stress_level=None):
    """Weighted LS for one group (0: A1-A3 from normal stresses, 1: A4-A6 from shear stresses).

    Every coefficient is bounded by COEFFICIENT_BOUND times the group's stress scale (the largest
    |stress change| in Pa for A1..A3, the largest |tau change| / P for A4..A6): a term may not reach
    far beyond the data it describes, so no pair of large terms can cancel each other.
    """
    p = _pressure(stress, sigma0)
    design = _design(strain, rho, cfg, group, p)
    if group == 0:
        design = (
            design * np.repeat(np.broadcast_to(stress_level_factor(sigma0, stress_level), (len(strain),)), 3)[:, None]
        )
    target = stress[:, 3 * group : 3 * group + 3].reshape(-1)
    w = np.repeat(np.sqrt(weight), 3)
    a = design * w[:, None]
    b = target * w
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    a_s = a / scale
    # ridge rows keep coefficients the data do not excite (A5, A6) near 0
    lam = np.sqrt(RIDGE * np.trace(a_s.T @ a_s))
    a_aug = np.vstack([a_s, lam * np.eye(a_s.shape[1])])
    b_aug = np.concatenate([b, np.zeros(a_s.shape[1])])
    nb = N_STRAIN_SCALES * N_DENSITY_POWERS
    bounded = branch == "loading"
    ratio = np.abs(target.reshape(-1, 3)) / (p[:, None] if group == 1 else 1.0)
    bound = COEFFICIENT_BOUND * float(np.max(ratio[np.isfinite(ratio)], initial=0.0) or 1.0)
    lower = np.concatenate(
        [np.full(nb, 0.0 if bounded and COEFFICIENTS[3 * group + k] in NON_NEGATIVE else -bound) for k in range(3)]
    )
    upper = np.full(3 * nb, bound)
    coef = lsq_linear(a_aug, b_aug, bounds=(lower * scale, upper * scale), method="bvls").x / scale
    pred = design @ coef
    resid = pred - target
    rms = float(np.sqrt(np.average(resid**2, weights=np.repeat(weight, 3))))
    ref = float(np.sqrt(np.average(target**2, weights=np.repeat(weight, 3)))) or 1.0
    coefs = [coef[k * nb : (k + 1) * nb].reshape(N_STRAIN_SCALES, N_DENSITY_POWERS) for k in range(3)]
    return coefs, {"rms_Pa": rms, "relative_rms": rms / ref, "n_states": int(np.count_nonzero(weight > 0))}


def strain_config(strain, rho):
    """Strain ranges (1st..99.5th percentile), basis scales spread geometrically over them, density centring."""
    e_n = np.linalg.norm(strain[:, :3], axis=1)
    e_s = np.linalg.norm(strain[:, 3:], axis=1)

    def span(e):
        e = e[e > 0]
        if len(e) == 0:
            return [1e-5, 1e-1]
        lo, hi = np.percentile(e, [1, 99.5])
        lo = max(lo, hi * 1e-4, 1e-7)
        return [float(lo), float(max(hi, lo * 10))]

    rho_lo, rho_hi = float(np.min(rho)), float(np.max(rho))
    normal, shear = span(e_n), span(e_s)
    return {
        "normal": normal,
        "shear": shear,
        "scales_normal": np.geomspace(normal[0] / 2, normal[1], N_STRAIN_SCALES).tolist(),
        "scales_shear": np.geomspace(shear[0] / 2, shear[1], N_STRAIN_SCALES).tolist(),
        "rho_range": [rho_lo, rho_hi],
    }


def fit_law(
    strain, stress, rho, branch, *, sigma0=None, stress_level=False, weight=None, provenance=None, description=""
):
    """Fit loading and unloading branches; return a law dict (see :mod:`hybridgran.constitutive.lawfile`).

    stress is sigma - sigma0 at strains from the reference state whose stress is sigma0 (n, 6) (default
    0); weight: per-state weights (default 1). stress_level: also fit the law's "stress_level" extension,
    A1..A3 scaled by (P0 / P_ref)^n with P0 = |sigma0's normal stresses|, P_ref their geometric mean
    over the states and n the exponent of STRESS_LEVEL_EXPONENTS with the smallest training residual of
    the normal stresses (loading and unloading together).
    """
    strain = np.asarray(strain, float)
    stress = np.asarray(stress, float)
    rho = np.asarray(rho, float)
    branch = np.asarray(branch)
    weight = np.ones(len(strain)) if weight is None else np.asarray(weight, float)
    cfg = strain_config(strain, rho)
    level = None
    if stress_level:
        p0 = np.linalg.norm(np.asarray(sigma0, float)[:, :3], axis=1)
        reference = float(np.exp(np.mean(np.log(p0[p0 > 0]))))
        trials = [{"reference_Pa": reference, "exponent": float(n)} for n in STRESS_LEVEL_EXPONENTS]
        level = min(trials, key=lambda t: _normal_residual(strain, stress, rho, branch, weight, cfg, sigma0, t))
        level["form"] = "A1..A3 x (P0 / reference_Pa)^exponent, P0 = |normal stresses of sigma0|"
    branches, residuals = {}, {}
    for name in BRANCHES:
        sel = branch == name
        if np.count_nonzero(sel) < 3 * N_STRAIN_SCALES * N_DENSITY_POWERS // 2:
            continue
        body = {}
        residuals[name] = {}
        s0 = None if sigma0 is None else np.asarray(sigma0, float)[sel]
        for group in (0, 1):
            coefs, res = fit_group(strain[sel], stress[sel], rho[sel], weight[sel], cfg, group, name, s0, level)
            residuals[name]["normal" if group == 0 else "shear"] = res
            for k in range(3):
                key = COEFFICIENTS[3 * group + k]
                body[key] = {"c": coefs[k].tolist(), "units": UNITS[key]}
        branches[name] = body
    if "loading" not in branches:
        raise ValueError("not enough loading states to fit the law")
    out = _law_dict(cfg, branches, residuals, provenance, description)
    if level is not None:
        out["stress_level"] = level
    return out


def _normal_residual(strain, stress, rho, branch, weight, cfg, sigma0, level):
    """Squared residual of the normal stresses, both branches fitted with the stress level ``level``."""
    total = 0.0
    for name in BRANCHES:
        sel = branch == name
        if np.count_nonzero(sel) < 3 * N_STRAIN_SCALES * N_DENSITY_POWERS // 2:
            continue
        s0 = np.asarray(sigma0, float)[sel]
        _, res = fit_group(strain[sel], stress[sel], rho[sel], weight[sel], cfg, 0, name, s0, level)
        total += res["rms_Pa"] ** 2 * res["n_states"]
    return total


def _law_dict(cfg, branches, residuals, provenance, description):
    return {
        "format": FORMAT,
        "version": VERSION,
        "description": description,
        "form": (
            "A_k(e, rho) = F_k(e, t) / e; t = (clip(rho, rho_lo, rho_hi) - rho_lo)/(rho_hi - rho_lo) with "
            "[rho_lo, rho_hi] = valid_range.bulk_density_kgm3; F_k = sum_{i<5} (1 - exp(-e/e_i)) "
            "(c[i][0] (1 - t) + c[i][1] t), e_i = strain_scales; e = |(exx,eyy,ezz)| "
            "for A1,A2 and |(gxy,gyz,gzx)| for A3..A6; stress and strain compressive positive, engineering shear"
        ),
        "units": {
            "A1..A3": "Pa",
            "A4..A6": "1 (tau = A gamma P)",
            "c of A1..A3": "Pa",
            "c of A4..A6": "1",
            "strain": "1",
            "density": "kg/m3",
        },
        "strain_scales": {"normal": cfg["scales_normal"], "shear": cfg["scales_shear"]},
        "valid_range": {
            "bulk_density_kgm3": cfg["rho_range"],
            "normal_strain": cfg["normal"],
            "shear_strain": cfg["shear"],
        },
        "branches": branches,
        "fit_residuals": residuals,
        "provenance": provenance or {},
    }


def relative_rms(pred, target, reference=None):
    """sqrt(mean((pred - target)^2)) / sqrt(mean(reference^2)) over every entry, reference = target by
    default (NaN for a zero reference)."""
    pred, target = np.asarray(pred, float), np.asarray(target, float)
    ref = float(np.sqrt(np.mean(np.asarray(target if reference is None else reference, float) ** 2)))
    return float(np.sqrt(np.mean((pred - target) ** 2)) / ref) if ref > 0 else float("nan")


def fit_mu_i(points):
    """mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1) (Jop, Forterre & Pouliquen 2006) by bounded least
    squares in mu, and phi(I) = phi_max - b_phi I by linear least squares; the law file's "mu_i" section.

    points: {inertial_number, mu, packing_fraction, normal_stress_Pa, plate_speed_mps: (n,)}, n >= 3.
    """
    from scipy.optimize import least_squares

    from hybridgran.constitutive.lawfile import mu_of_inertial

    inertial = np.asarray(points["inertial_number"], float)
    mu = np.asarray(points["mu"], float)
    phi = np.asarray(points["packing_fraction"], float)
    if len(inertial) < 3 or not np.all(np.isfinite(inertial) & (inertial > 0) & np.isfinite(mu)):
        raise ValueError(f"mu(I) needs >= 3 finite points with I > 0, got I = {inertial.tolist()}")

    def residual(x):
        mu_s, dmu, log_i0 = x
        return mu_of_inertial({"mu_s": mu_s, "mu_2": mu_s + dmu, "I0": np.exp(log_i0)}, inertial) - mu

    guess = (float(mu.min()), float(np.ptp(mu)) + 0.05, np.log(0.3))
    fit = least_squares(residual, guess, bounds=([0.0, 0.0, np.log(1e-4)], [2.0, 2.0, np.log(10.0)]))
    mu_s, dmu, log_i0 = fit.x
    slope, intercept = np.polyfit(inertial, phi, 1)
    out = {
        "form": "mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1); phi(I) = phi_max - b_phi I",
        "mu_s": float(mu_s),
        "mu_2": float(mu_s + dmu),
        "I0": float(np.exp(log_i0)),
        "phi_max": float(intercept),
        "b_phi": float(-slope),
    }
    out["relative_rms"] = relative_rms(mu_of_inertial(out, inertial), mu)
    # mu_2 and I0 are determined only if mu rises within the points' range of I
    out["determined"] = bool(1e-4 * 1.01 < out["I0"] < 10.0 * 0.99 and out["mu_2"] - out["mu_s"] > 1e-3)
    out["phi_rms"] = float(np.sqrt(np.mean((intercept + slope * inertial - phi) ** 2)))
    out["points"] = {k: np.asarray(v).tolist() for k, v in points.items()}
    return out


def fit_dilatancy(points):
    """The dilatancy of simple shear against packing, beta = -d(eps_zz)/d(gamma_zx) = k (phi - phi_c)
    (Roux & Radjai 1998; Pailha & Pouliquen 2009, J. Fluid Mech. 633, 115: tan psi = K (phi - phi_eq)),
    by linear least squares; the law file's "dilatancy" section.

    points: {packing_fraction, dilatancy, normal_stress_Pa: (n,)}, n >= 3, with a spread of packing."""
    phi = np.asarray(points["packing_fraction"], float)
    beta = np.asarray(points["dilatancy"], float)
    if len(phi) < 3 or not np.all(np.isfinite(phi) & np.isfinite(beta)) or np.ptp(phi) <= 0:
        raise ValueError(f"the dilatancy fit needs >= 3 finite points at different packings, got {phi.tolist()}")
    k, intercept = np.polyfit(phi, beta, 1)
    return {
        "form": "beta = -d eps_zz / d gamma_zx = k (phi - phi_c)",
        "k": float(k),
        "phi_c": float(-intercept / k),
        "rms": float(np.sqrt(np.mean((k * phi + intercept - beta) ** 2))),
        "points": {key: np.asarray(v).tolist() for key, v in points.items()},
    }
