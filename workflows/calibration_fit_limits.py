"""What limits the calibrated law's fit error: a flexible bound within eqs 1-6, and the parametric basis against it.

From a calibration folder's ``states.csv`` (``hybridgran calibrate``), for each model the relative RMS of the
stress change (per branch: normal stresses sxx, syy, szz; shear stresses) on three sets:

* fitted: the training states (sigmaN other than the held-out one), predicted by the model fitted to them;
* cv: the same states, each predicted by the model fitted without its run (leave-one-run-out, the folds of the
  model selection: neighbouring states of one run are one correlated time series, so random folds would leak);
* heldout: the states at the held-out sigmaN, by the model fitted to all training states (the test, never
  used for a choice).

Models (every one predicts A1..A6 per state and the stress by eqs 1-6, P of eqs 4-6 from the predicted
normal stress as :meth:`hybridgran.constitutive.lawfile.Law.stress` does):

* ``knn``: the bound. A1..A3 and A4..A6 (or F = A e, the law's secant form) constant over the k nearest
  training states of the branch in a feature space, solved by weighted least squares of eqs 1-3 (4-6) over
  them, A1..A3 scaling as P0^n; features (a) scalar strains |e_n|, |e_s| and bulk density, (b) + log P0,
  (c) + the strain direction e / |e|, (d) + the strain components. k, the strain transform (linear / log),
  the direction weight, n in {0, 1} and the secant form chosen by the CV error only.
* ``parametric``: the law's basis (:func:`hybridgran.constitutive.lawfile.basis`) and changes to it
  (:data:`PARAMETRIC`), a stress-level exponent chosen by the CV error.

Also outside eqs 1-6, for what a law would need: ``direct`` (the stress change itself, local-linear in the
features) and ``extended`` (eqs 1-3 plus terms they lack, :func:`extended_normal_rows`).

Weights as the calibration's (1 / |sigma0|^2 per state). Writes per part ``knn.json``, ``direct.json``,
``extended.json``, ``parametric.json``, ``within_run.json`` (:func:`within_run`), ``diagnostics.json``
(:func:`diagnostics`) and ``fit_limits.md`` (the table of the parts written). About 30 min on one free
core; ``--only PART`` runs one part.

    python workflows/calibration_fit_limits.py CALIBRATION_FOLDER --out docs/calibration_fit_limits
"""

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree

from hybridgran.constitutive.fit import normal_matrix, shear_matrix, strain_config
from hybridgran.constitutive.lawfile import basis, stress_from_coefficients
from hybridgran.dem.shearcell import STRAIN_COLUMNS, STRESS_COLUMNS
from hybridgran.io.files import read_csv

BRANCHES = ("loading", "unloading")
ERRORS = tuple(f"{b}.{g}" for b in BRANCHES for g in ("normal", "shear"))
NON_NEGATIVE = (0, 1, 3)  # A1, A2, A4 as in hybridgran.constitutive.fit
RIDGE = 1e-8


def load_states(folder):
    """The states table as arrays: strain, stress change, sigma0 (n, 6), rho, P0, branch, path, case, heldout."""
    s = read_csv(Path(folder) / "states.csv")
    st = {
        "strain": np.column_stack([s[c] for c in STRAIN_COLUMNS]),
        "stress": np.column_stack([s[c] for c in STRESS_COLUMNS]),
        "sigma0": np.column_stack([s["s0" + c[1:]] for c in STRESS_COLUMNS]),
        "rho": s["bulk_density_kgm3"],
        "branch": s["branch"],
        "path": s["path"],
        "case": s["case"],
        "sigma_n": s["normal_stress_Pa"],
        "heldout": np.asarray(s["heldout"]) == "True",
    }
    st["p0"] = np.linalg.norm(st["sigma0"][:, :3], axis=1)
    st["p"] = np.linalg.norm(st["stress"][:, :3] + st["sigma0"][:, :3], axis=1)  # P of eqs 4-6, DEM's
    st["weight"] = 1.0 / st["p0"] ** 2
    return st


def take(st, sel):
    return {k: v[sel] for k, v in st.items()}


def errors(st, a):
    """Relative RMS of eqs 1-6 with A's a (n, 6) against the DEM's stress change, per branch and group."""
    return stress_errors(st, stress_from_coefficients(a, st["strain"], st["sigma0"]))


def stress_errors(st, pred):
    """Relative RMS of predicted stress changes (n, 6) against the DEM's, per branch and group."""
    out = {}
    for b in BRANCHES:
        sel = st["branch"] == b
        for g, cols in (("normal", slice(0, 3)), ("shear", slice(3, 6))):
            t = st["stress"][sel, cols]
            out[f"{b}.{g}"] = float(np.sqrt(np.mean((pred[sel, cols] - t) ** 2)) / np.sqrt(np.mean(t**2)))
    return out


def group_rows(st, group):
    """Per state the 3x3 matrix and target of one group: eqs 1-3 (Pa), or eqs 4-6 with P from the DEM (Pa)."""
    if group == 0:
        return normal_matrix(st["strain"]), st["stress"][:, :3]
    return shear_matrix(st["strain"]) * st["p"][:, None, None], st["stress"][:, 3:]


def extended_normal_rows(st, extra):
    """Eqs 1-3's matrix (n, 3, 3 + len(extra)) with terms outside them appended, each with its own coefficient:
    "dev": |dev eps| on each normal stress (a pressure from distortion, as dilatancy needs), "sq": (eps eps)_ii
    (the second-order term of an isotropic tensor function, sigma = f0 I + f1 eps + f2 eps^2)."""
    mat, _ = group_rows(st, 0)
    exx, eyy, ezz, gxy, gyz, gzx = st["strain"].T
    eps = np.stack([np.stack([exx, gxy / 2, gzx / 2], -1), np.stack([gxy / 2, eyy, gyz / 2], -1)], 1)
    eps = np.concatenate([eps, np.stack([gzx / 2, gyz / 2, ezz], -1)[:, None, :]], axis=1)
    cols = [mat]
    if "dev" in extra:
        dev = eps - np.einsum("nii->n", eps)[:, None, None] / 3 * np.eye(3)
        cols.append(np.repeat(np.linalg.norm(dev, axis=(1, 2))[:, None, None], 3, axis=1))
    if "sq" in extra:
        cols.append(np.einsum("nij,nji->ni", eps, eps)[:, :, None])
    return np.concatenate(cols, axis=2)


# --- the bound: A's locally constant over the nearest states -----------------------------------------------


def knn_features(st, ref, variant, transform, w_dir):
    """Feature matrix (n, m) of a variant, standardised by the reference (training) states."""

    def scalar(s):
        e = np.column_stack([np.linalg.norm(s["strain"][:, :3], axis=1), np.linalg.norm(s["strain"][:, 3:], axis=1)])
        return np.log(np.maximum(e, 1e-5)) if transform == "log" else e

    def cols(s):
        f = [scalar(s), s["rho"][:, None]]
        if variant >= "b":
            f.append(np.log(s["p0"])[:, None])
        return np.column_stack(f)

    mu, sd = cols(ref).mean(0), cols(ref).std(0)
    z = (cols(st) - mu) / np.where(sd > 0, sd, 1.0)
    if variant >= "c":
        norm = np.linalg.norm(st["strain"], axis=1, keepdims=True)
        z = np.column_stack([z, w_dir * st["strain"] / np.where(norm > 0, norm, 1.0)])
    if variant >= "d":
        scale = np.sqrt(np.mean(np.sum(ref["strain"] ** 2, axis=1)))
        z = np.column_stack([z, w_dir * st["strain"] / scale])
    return z


def branch_neighbours(train, query, variant, k, transform, w_dir):
    """Per branch with query states: (query mask, training states, query states, their features, the
    indices (nq, k) of each query state's k nearest training states of that branch)."""
    for b in BRANCHES:
        tr, q = train["branch"] == b, query["branch"] == b
        if not q.any():
            continue
        t, qq = take(train, tr), take(query, q)
        zt = knn_features(t, t, variant, transform, w_dir)
        zq = knn_features(qq, t, variant, transform, w_dir)
        _, idx = cKDTree(zt).query(zq, k=min(k, len(t["rho"])))
        yield q, t, qq, zt, zq, idx.reshape(q.sum(), -1)


def knn_coefficients(train, query, variant, k, transform, w_dir, level, secant=True):
    """A1..A6 (n, 6) of the query states, from the k nearest training states of the same branch (weighted least
    squares of eqs 1-3, 4-6 over them) with each group's three A's constant over the neighbours, or (secant) the
    law's F_k = A_k e constant (e = |e_n| for A1, A2, |e_s| for A3..A6: the secant moduli of a saturating
    stress fall as 1 / e); A1..A3 scale as (P0 / 1 Pa)^level between states (level 0: A's of strain and
    density only, as the paper's)."""
    out = np.zeros((len(query["rho"]), 6))
    for q, t, qq, _, _, idx in branch_neighbours(train, query, variant, k, transform, w_dir):
        for g in (0, 1):
            mat, rhs = group_rows(t, g)
            col_scale, q_scale = np.ones((len(t["rho"]), 3)), np.ones((q.sum(), 3))
            if g == 0:
                col_scale *= (t["p0"] ** level)[:, None]
                q_scale *= (qq["p0"] ** level)[:, None]
            if secant:
                col_scale /= np.maximum(secant_strains(t, g), 1e-12)
                q_scale /= np.maximum(secant_strains(qq, g), 1e-12)
            m = (mat * col_scale[:, None, :])[idx].reshape(q.sum(), -1, 3)  # (nq, 3k, 3)
            r = rhs[idx].reshape(q.sum(), -1)
            w = np.repeat(t["weight"][idx], 3, axis=1)
            gram = np.einsum("qri,qr,qrj->qij", m, w, m)
            lam = 1e-9 * np.einsum("qii->q", gram)[:, None, None] + 1e-300
            coef = np.linalg.solve(gram + lam * np.eye(3), np.einsum("qri,qr,qr->qi", m, w, r)[..., None])[..., 0]
            out[np.nonzero(q)[0], 3 * g : 3 * g + 3] = coef * q_scale
    return out


def secant_strains(st, group):
    """The scalar strain of each of a group's three A's (n, 3): e_n, e_n, e_s for A1..A3, e_s for A4..A6."""
    e_n = np.linalg.norm(st["strain"][:, :3], axis=1)
    e_s = np.linalg.norm(st["strain"][:, 3:], axis=1)
    return np.column_stack([e_n, e_n, e_s] if group == 0 else [e_s, e_s, e_s])


def direct_stress(train, query, variant, k, transform, w_dir, level, ridge=1e-6):
    """Outside eqs 1-6, for comparison: the stress change / P0^level of each query state by local-linear
    regression in the features over its k nearest training states of the same branch (any smooth function
    of the variables, no eqs 1-6 structure); the slopes carry a ridge of ``ridge`` times their own column's
    normal-equation diagonal (neighbours of one run span few directions of feature space)."""
    out = np.zeros((len(query["rho"]), 6))
    for q, t, qq, zt, zq, idx in branch_neighbours(train, query, variant, k, transform, w_dir):
        x = np.concatenate([np.ones(idx.shape + (1,)), zt[idx] - zq[:, None, :]], axis=-1)  # (nq, k, 1 + m)
        y = (t["stress"] / (t["p0"] ** level)[:, None])[idx]
        w = t["weight"][idx]
        gram = np.einsum("qri,qr,qrj->qij", x, w, x)
        lam = (
            ridge * np.einsum("qii->qi", gram)[:, :, None] * np.eye(x.shape[-1]) * np.r_[0.0, np.ones(x.shape[-1] - 1)]
        )
        beta = np.linalg.solve(gram + lam + 1e-300 * np.eye(x.shape[-1]), np.einsum("qri,qr,qrc->qic", x, w, y))
        out[np.nonzero(q)[0]] = beta[:, 0, :] * (qq["p0"] ** level)[:, None]
    return out


def direct_study(train, test, variant):
    """The direct regression of one feature variant, hyperparameters by the mean CV error."""
    best = None
    grid = itertools.product(
        (8, 16, 32, 64), ("linear", "log"), (0.5, 2.0) if variant >= "c" else (1.0,), (0.0, 1.0), (1e-6, 1e-3, 0.1, 1.0)
    )
    for k, transform, w_dir, level, ridge in grid:
        args = (variant, k, transform, w_dir, level, ridge)
        cv = np.zeros_like(train["stress"])
        for case in sorted(set(train["case"].tolist())):
            out = train["case"] == case
            cv[out] = direct_stress(take(train, ~out), take(train, out), *args)
        res = {
            "fitted": stress_errors(train, direct_stress(train, train, *args)),
            "cv": stress_errors(train, cv),
            "heldout": stress_errors(test, direct_stress(train, test, *args)),
        }
        score = float(np.mean(list(res["cv"].values())))
        if best is None or score < best[0]:
            choice = {"k": k, "strain": transform, "w_dir": w_dir, "P0 exponent": level, "slope ridge": ridge}
            best = (score, choice, res)
    return {"choice": best[1], **best[2]}


# --- parametric: linear in coefficients, A_k = Phi_k(state) @ c_k ------------------------------------------


def phi_law(cfg, n_density=2, strain_form="exp", n_scales=5, p0_nodes=None):
    """Basis functions Phi_k(st) (n, nb) of A_k, k = 0..5, for a variant of the law's basis."""

    def hats(x, nodes):
        """Piecewise-linear hat functions on nodes (clipped outside): (n, len(nodes))."""
        x = np.clip(x, nodes[0], nodes[-1])
        return np.column_stack([np.interp(x, nodes, np.eye(len(nodes))[i]) for i in range(len(nodes))])

    def strain_part(e, span):
        if strain_form == "exp":
            scales = np.geomspace(span[0] / 2, span[1], n_scales)
            return basis(e, np.zeros_like(e), scales, -1.0, 1.0)[..., 0] * 2.0  # density weight 1
        # F = sum c_i h_i(log e), linear in e below the first node: A = F / e
        nodes = np.linspace(np.log(span[0] / 2), np.log(span[1]), n_scales)
        le = np.log(np.maximum(e, 1e-300))
        f = hats(le, nodes)
        f[:, 0] = np.where(le < nodes[0], np.exp(le - nodes[0]), f[:, 0])
        return f / np.where(e > 0, e, np.exp(nodes[0]))[:, None]

    def density_part(rho):
        lo, hi = cfg["rho_range"]
        return hats(rho, np.linspace(lo, hi, n_density))

    def phi(st):
        e_n = np.linalg.norm(st["strain"][:, :3], axis=1)
        e_s = np.linalg.norm(st["strain"][:, 3:], axis=1)
        d = density_part(st["rho"])
        if p0_nodes is not None:
            pp = hats(np.log(st["p0"]), np.log(p0_nodes))
            d = (d[:, :, None] * pp[:, None, :]).reshape(len(d), -1)
        out = []
        for k in range(6):
            s = strain_part(e_n, cfg["normal"]) if k < 2 else strain_part(e_s, cfg["shear"])
            out.append((s[:, :, None] * d[:, None, :]).reshape(len(s), -1))
        return out

    return phi


def parametric_fit(st, phi, exponent=None, p_ref=None, non_negative=True, weighted=True):
    """Coefficients c_k per branch by bounded weighted least squares, as hybridgran.constitutive.fit.fit_group."""
    fits = {}
    for b in BRANCHES:
        t = take(st, st["branch"] == b)
        ph = phi(t)
        level = np.ones(len(t["rho"])) if exponent is None else (t["p0"] / p_ref) ** exponent
        coefs = []
        for g in (0, 1):
            mat, rhs = group_rows(t, g)
            if g == 0:
                mat = mat * level[:, None, None]
            blocks = [mat[:, :, k : k + 1] * ph[3 * g + k][:, None, :] for k in range(3)]
            design = np.concatenate(blocks, axis=2).reshape(3 * len(t["rho"]), -1)
            w = np.repeat(np.sqrt(t["weight"] if weighted else np.ones(len(t["rho"]))), 3)
            a, bb = design * w[:, None], rhs.reshape(-1) * w
            scale = np.linalg.norm(a, axis=0)
            scale[scale == 0] = 1.0
            a_s = a / scale
            lam = np.sqrt(RIDGE * np.trace(a_s.T @ a_s))
            ratio = np.abs(rhs) / (t["p"][:, None] if g == 1 else 1.0)
            bound = 2.0 * float(np.max(ratio[np.isfinite(ratio)]))
            lower = np.concatenate(
                [
                    np.full(
                        ph[3 * g + k].shape[1],
                        0.0 if non_negative and b == "loading" and 3 * g + k in NON_NEGATIVE else -bound,
                    )
                    for k in range(3)
                ]
            )
            upper = np.full(design.shape[1], bound)
            c = (
                lsq_linear(
                    np.vstack([a_s, lam * np.eye(a_s.shape[1])]),
                    np.concatenate([bb, np.zeros(a_s.shape[1])]),
                    bounds=(lower * scale, upper * scale),
                    method="bvls",
                ).x
                / scale
            )
            sizes = np.cumsum([0] + [ph[3 * g + k].shape[1] for k in range(3)])
            coefs += [c[sizes[k] : sizes[k + 1]] for k in range(3)]
        fits[b] = coefs
    return {"phi": phi, "coefs": fits, "exponent": exponent, "p_ref": p_ref}


def parametric_coefficients(model, st):
    out = np.zeros((len(st["rho"]), 6))
    for b in BRANCHES:
        sel = st["branch"] == b
        t = take(st, sel)
        ph = model["phi"](t)
        a = np.column_stack([ph[k] @ model["coefs"][b][k] for k in range(6)])
        if model["exponent"] is not None:
            a[:, :3] *= ((t["p0"] / model["p_ref"]) ** model["exponent"])[:, None]
        out[sel] = a
    return out


# --- the three errors of a model --------------------------------------------------------------------------


def three_errors(train, test, fit, predict):
    """fitted, leave-one-run-out cv and held-out errors of a model given fit(states) and predict(model, states)."""
    model = fit(train)
    cv_a = np.zeros((len(train["rho"]), 6))
    for case in sorted(set(train["case"].tolist())):
        out = train["case"] == case
        cv_a[out] = predict(fit(take(train, ~out)), take(train, out))
    return {
        "fitted": errors(train, predict(model, train)),
        "cv": errors(train, cv_a),
        "heldout": errors(test, predict(model, test)),
    }


def diagnostics(st):
    """Why eqs 1-3 miss: per path and branch the A1..A3 / P0 that each state alone asks for (10/50/90th
    percentiles, fraction negative), and per run the late-loading (second half) mean sigma / P0 and final ezz."""
    from hybridgran.constitutive.fit import solve_states

    a, cond = solve_states(st["strain"], st["stress"], st["sigma0"])
    moved = np.linalg.norm(st["strain"], axis=1) > 0
    per_state = {"condition_normal_percentiles_10_50_90": np.percentile(cond[moved, 0], [10, 50, 90]).tolist()}
    for path in sorted(set(st["path"].tolist())):
        for b in BRANCHES:
            sel = moved & (st["path"] == path) & (st["branch"] == b)
            for k in range(3):
                x = a[sel, k] / st["p0"][sel]
                per_state[f"{path}.{b}.A{k + 1}_over_P0"] = {
                    "percentiles_10_50_90": np.nanpercentile(x, [10, 50, 90]).tolist(),
                    "fraction_negative": float(np.mean(x < 0)),
                }
    runs = {}
    for case in sorted(set(st["case"].tolist())):
        sel = np.nonzero((st["case"] == case) & (st["branch"] == "loading") & moved)[0]
        late = sel[len(sel) // 2 :]
        ratio = st["stress"][late] / st["p0"][late, None]
        runs[case] = {
            "sxx_syy_tzx_over_P0": [float(ratio[:, 0].mean()), float(ratio[:, 1].mean()), float(ratio[:, 5].mean())],
            "ezz_end": float(st["strain"][sel[-1], 2]),
        }
    return {"per_state": per_state, "late_loading": runs}


def within_run(train, k=4):
    """Each training state from the k nearest other states of its own run (features e_n, e_s): through eqs 1-6
    (F = A e constant over them) and directly (local-linear stress). Not a predictive model (it knows the
    run); it measures how smooth the A's that eqs 1-6 need are along one trajectory, against the stress."""
    a = np.zeros((len(train["rho"]), 6))
    direct = np.zeros_like(train["stress"])
    for case in sorted(set(train["case"].tolist())):
        rows = np.nonzero(train["case"] == case)[0]
        for j, i in enumerate(rows):
            others, me = take(train, np.delete(rows, j)), take(train, np.array([i]))
            a[i] = knn_coefficients(others, me, "a", k, "linear", 1.0, 0.0, True)[0]
            direct[i] = direct_stress(others, me, "a", k, "linear", 1.0, 0.0)[0]
    return {"eqs 1-6": errors(train, a), "direct": stress_errors(train, direct), "k": k}


def extended_normal(train, query, variant, k, extra):
    """Normal stress changes (n, 3) by eqs 1-3 plus the ``extra`` terms (:func:`extended_normal_rows`), their
    coefficients constant over the k nearest training states of the branch, A's scaling as P0 (strain features
    linear, direction weight 2: the choices of bound (c), (d))."""
    out = np.zeros((len(query["rho"]), 3))
    for b in BRANCHES:
        tr, q = train["branch"] == b, query["branch"] == b
        if not q.any():
            continue
        t, qq = take(train, tr), take(query, q)
        zt = knn_features(t, t, variant, "linear", 2.0)
        _, idx = cKDTree(zt).query(knn_features(qq, t, variant, "linear", 2.0), k=min(k, len(t["rho"])))
        mat = extended_normal_rows(t, extra) * t["p0"][:, None, None]
        nc = mat.shape[2]
        m = mat[idx].reshape(q.sum(), -1, nc)
        r = t["stress"][:, :3][idx].reshape(q.sum(), -1)
        w = np.repeat(t["weight"][idx], 3, axis=1)
        gram = np.einsum("qri,qr,qrj->qij", m, w, m)
        lam = 1e-9 * np.einsum("qii->q", gram)[:, None, None] + 1e-300
        coef = np.linalg.solve(gram + lam * np.eye(nc), np.einsum("qri,qr,qr->qi", m, w, r)[..., None])[..., 0]
        out[np.nonzero(q)[0]] = np.einsum("qij,qj->qi", extended_normal_rows(qq, extra), coef) * qq["p0"][:, None]
    return out


def extended_study(train, test, variant, extra):
    """Outside eqs 1-6: the bound with extra normal-stress terms; k by the mean CV error of the normal stresses."""

    def normal_only(st, pred):
        full = np.zeros_like(st["stress"])
        full[:, :3] = pred
        return {k: v for k, v in stress_errors(st, full).items() if k.endswith("normal")}

    best = None
    for k in (8, 16, 32, 64):
        cv = np.zeros((len(train["rho"]), 3))
        for case in sorted(set(train["case"].tolist())):
            out = train["case"] == case
            cv[out] = extended_normal(take(train, ~out), take(train, out), variant, k, extra)
        res = {
            "fitted": normal_only(train, extended_normal(train, train, variant, k, extra)),
            "cv": normal_only(train, cv),
            "heldout": normal_only(test, extended_normal(train, test, variant, k, extra)),
        }
        score = float(np.mean(list(res["cv"].values())))
        if best is None or score < best[0]:
            best = (score, {"k": k, "P0 exponent": 1.0}, res)
    return {"choice": best[1], **best[2]}


def knn_study(train, test, variant):
    """The bound of one feature variant: hyperparameters by the mean CV error of the four groups."""
    grid = itertools.product(
        (4, 8, 16, 32, 64, 128), ("linear", "log"), (0.5, 2.0) if variant >= "c" else (1.0,), (0.0, 1.0), (False, True)
    )
    best = None
    for k, transform, w_dir, level, secant in grid:

        def predict(model, st, k=k, transform=transform, w_dir=w_dir, level=level, secant=secant):
            return knn_coefficients(model, st, variant, k, transform, w_dir, level, secant)

        res = three_errors(train, test, lambda st: st, predict)
        score = float(np.mean(list(res["cv"].values())))
        if best is None or score < best[0]:
            choice = {"k": k, "strain": transform, "w_dir": w_dir, "P0 exponent": level, "F = A e local": secant}
            best = (score, choice, res)
    return {"choice": best[1], **best[2]}


def parametric_study(train, test, variant):
    """One parametric variant; a stress-level exponent (if any) chosen by the CV error of loading normal."""
    p_ref = float(np.exp(np.mean(np.log(train["p0"]))))
    exponents = variant.get("exponents", (None,))
    best = None
    for n in exponents:
        phi_kw = {k: variant[k] for k in ("n_density", "strain_form", "n_scales") if k in variant}
        if variant.get("p0_surface"):
            phi_kw["p0_nodes"] = [float(np.min(train["p0"])), float(np.max(train["p0"]))]

        def fit(st, n=n, phi_kw=phi_kw):
            c = strain_config(st["strain"], st["rho"])
            return parametric_fit(
                st,
                phi_law(c, **phi_kw),
                n,
                p_ref,
                non_negative=variant.get("non_negative", True),
                weighted=variant.get("weighted", True),
            )

        res = three_errors(train, test, fit, parametric_coefficients)
        score = res["cv"]["loading.normal"]
        if best is None or score < best[0]:
            best = (score, n, res)
    return {"choice": {"exponent": best[1]}, **best[2]}


PARAMETRIC = {
    "law as fitted (5 exp scales x 2 density, A1,A2,A4 >= 0)": {},
    "+ stress level (P0/Pref)^n, n by CV": {"exponents": tuple(np.round(np.arange(0.0, 1.51, 0.125), 3))},
    "no non-negativity": {"non_negative": False},
    "no non-negativity + stress level": {
        "non_negative": False,
        "exponents": tuple(np.round(np.arange(0.0, 1.51, 0.125), 3)),
    },
    "4 density nodes": {"n_density": 4},
    "8 strain scales": {"n_scales": 8},
    "log-strain hat basis (8 nodes)": {"strain_form": "log", "n_scales": 8},
    "P0 as surface variable (log P0 hats)": {"p0_surface": True},
    "P0 surface + no non-negativity": {"p0_surface": True, "non_negative": False},
    "unweighted": {"weighted": False},
}


VARIANTS = (("a", "e_n, e_s, rho"), ("b", "+ P0"), ("c", "+ strain direction"), ("d", "+ strain components"))
PARTS = ("knn", "direct", "extended", "parametric")


def part_rows(part, train, test):
    """The table rows of one part of the study."""
    if part == "knn":
        return {f"bound ({v}) {what}": knn_study(train, test, v) for v, what in VARIANTS}
    if part == "direct":
        return {f"direct, no eqs 1-6 ({v}) {what}": direct_study(train, test, v) for v, what in VARIANTS}
    if part == "extended":
        return {
            f"eqs 1-3 + {' + '.join(extra) or 'nothing'} ({v})": extended_study(train, test, v, extra)
            for extra in ((), ("dev",), ("dev", "sq"))
            for v in ("a", "c")
        }
    return {name: parametric_study(train, test, variant) for name, variant in PARAMETRIC.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("calibration", type=Path, help="a calibration folder (with states.csv)")
    parser.add_argument("--out", type=Path, default=Path("fit_limits"))
    parser.add_argument("--only", choices=PARTS + ("within_run", "diagnostics"), default=None)
    args = parser.parse_args(argv)
    st = load_states(args.calibration)
    moved = np.linalg.norm(st["strain"], axis=1) > 0  # state 0 of a path: the reference, not fitted
    train, test = take(st, ~st["heldout"] & moved), take(st, st["heldout"])
    args.out.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "diagnostics"):
        (args.out / "diagnostics.json").write_text(json.dumps(diagnostics(st), indent=1))
    if args.only in (None, "within_run"):
        runs = {k: within_run(train, k) for k in (2, 4)}
        (args.out / "within_run.json").write_text(json.dumps(runs, indent=1))
    for part in PARTS if args.only is None else (args.only,) if args.only in PARTS else ():
        rows = part_rows(part, train, test)
        (args.out / f"{part}.json").write_text(json.dumps(rows, indent=1))
        print(table(rows), flush=True)
    found = [args.out / f"{part}.json" for part in PARTS if (args.out / f"{part}.json").exists()]
    (args.out / "fit_limits.md").write_text(table({k: v for f in found for k, v in json.loads(f.read_text()).items()}))


def table(rows):
    """Markdown table: per model its choice and fitted / CV / held-out errors of the four groups (- where absent)."""
    head = "| model | choice | " + " | ".join(f"{e} fit / CV / held-out" for e in ERRORS) + " |\n"
    head += "|---|---|" + "---|" * len(ERRORS) + "\n"
    body = ""
    for name, r in rows.items():
        cells = [
            " / ".join(f"{r[s][e]:.2f}" if e in r[s] else "-" for s in ("fitted", "cv", "heldout")) for e in ERRORS
        ]
        choice = ", ".join(f"{k} {v}" for k, v in r["choice"].items())
        body += f"| {name} | {choice} | " + " | ".join(cells) + " |\n"
    return head + body


if __name__ == "__main__":
    main()
