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


def solve_states(strain, stress):
    """A1..A6 (n, 6) and condition numbers (n, 2) of the per-state 3x3 systems (NaN when singular)."""
    strain = np.atleast_2d(strain)
    stress = np.atleast_2d(stress)
    p = np.linalg.norm(stress[:, :3], axis=1)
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


def fit_group(strain, stress, rho, weight, cfg, group, branch="loading"):
    """Weighted LS for one group (0: A1-A3 from normal stresses, 1: A4-A6 from shear stresses)."""
    p = np.linalg.norm(stress[:, :3], axis=1)
    design = _design(strain, rho, cfg, group, p)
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
    lower = np.concatenate(
        [np.full(nb, 0.0 if bounded and COEFFICIENTS[3 * group + k] in NON_NEGATIVE else -np.inf) for k in range(3)]
    )
    coef = lsq_linear(a_aug, b_aug, bounds=(lower, np.inf), method="bvls").x / scale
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


def fit_law(strain, stress, rho, branch, *, weight=None, normal_weight=None, provenance=None, description=""):
    """Fit loading and unloading branches; return a law dict (see :mod:`hybridgran.constitutive.lawfile`).

    weight: per-state weights (default 1); normal_weight: per-state weights of the normal-stress
    group (eqs 1-3) when it should lean on other states than the shear group, e.g. on the
    oedometric compression path, the one path where A1 and A2 are determined (default: weight).
    """
    strain = np.asarray(strain, float)
    stress = np.asarray(stress, float)
    rho = np.asarray(rho, float)
    branch = np.asarray(branch)
    weight = np.ones(len(strain)) if weight is None else np.asarray(weight, float)
    normal_weight = weight if normal_weight is None else np.asarray(normal_weight, float)
    cfg = strain_config(strain, rho)
    branches, residuals = {}, {}
    for name in BRANCHES:
        sel = branch == name
        if np.count_nonzero(sel) < 3 * N_STRAIN_SCALES * N_DENSITY_POWERS // 2:
            continue
        body = {}
        residuals[name] = {}
        for group in (0, 1):
            w = (normal_weight if group == 0 else weight)[sel]
            coefs, res = fit_group(strain[sel], stress[sel], rho[sel], w, cfg, group, name)
            residuals[name]["normal" if group == 0 else "shear"] = res
            for k in range(3):
                key = COEFFICIENTS[3 * group + k]
                body[key] = {"c": coefs[k].tolist(), "units": UNITS[key]}
        branches[name] = body
    if "loading" not in branches:
        raise ValueError("not enough loading states to fit the law")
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
