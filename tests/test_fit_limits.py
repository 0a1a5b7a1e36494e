"""workflows/calibration_fit_limits.py measures what limits the law's fit: its bound must be exact where eqs 1-6
hold with smooth A's, and its re-implementation of the law's fit must be hybridgran's."""

import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest

from hybridgran.constitutive.fit import fit_law
from hybridgran.constitutive.lawfile import Law, stress_from_coefficients

WORKFLOWS = Path(__file__).resolve().parents[1] / "workflows"


@pytest.fixture(scope="module")
def limits():
    spec = importlib.util.spec_from_file_location("calibration_fit_limits", WORKFLOWS / "calibration_fit_limits.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def synthetic_states(a_of, n_paths=4, n_steps=15, seed=3):
    """Runs of a shear-cell-like table: each of n_paths random strain directions at sigmaN 100, 300 and 900 Pa,
    both branches, stress changes by eqs 1-6 with A's a_of(strain, rho, p0) (n, 6)."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("strain", "sigma0", "rho", "branch", "case")}
    for run, (direction, sigma_n) in enumerate(
        itertools.product(rng.normal(size=(n_paths, 6)) * [1, 1, 1, 2, 2, 2], (100.0, 300.0, 900.0))
    ):
        amount = np.linspace(1e-3, 0.05, n_steps)[:, None]
        for branch in ("loading", "unloading"):
            cols["strain"].append(amount * direction / np.linalg.norm(direction))
            cols["sigma0"].append(np.tile([0.5 * sigma_n, 0.5 * sigma_n, sigma_n, 0.0, 0.0, 0.0], (n_steps, 1)))
            cols["rho"].append(1400.0 + 200.0 * rng.random() + 10.0 * amount[:, 0])
            cols["branch"].append(np.full(n_steps, branch))
            cols["case"].append(np.full(n_steps, f"run{run}"))
    st = {k: np.concatenate(v) for k, v in cols.items()}
    st["p0"] = np.linalg.norm(st["sigma0"][:, :3], axis=1)
    st["stress"] = stress_from_coefficients(a_of(st["strain"], st["rho"], st["p0"]), st["strain"], st["sigma0"])
    st["p"] = np.linalg.norm(st["stress"][:, :3] + st["sigma0"][:, :3], axis=1)
    st["weight"] = 1.0 / st["p0"] ** 2
    st["heldout"] = st["sigma0"][:, 2] == 300.0
    return st


def elastic_in_p0(strain, rho, p0):
    """Constant A's with A1..A3 proportional to P0 (rigid grains: the confining stress is the only stress scale)."""
    a = np.array([40.0, 15.0, 3.0, 0.6, 0.05, 0.02])
    out = np.tile(a, (len(strain), 1))
    out[:, :3] *= p0[:, None]
    return out


def test_bound_is_exact_for_a_law_of_eqs_1_6_and_needs_the_right_p0_scaling(limits):
    st = synthetic_states(elastic_in_p0)
    train, test = limits.take(st, ~st["heldout"]), limits.take(st, st["heldout"])
    for k in (4, 32):
        a = limits.knn_coefficients(train, test, "a", k, "linear", 1.0, 1.0, secant=False)
        assert max(limits.errors(test, a).values()) < 1e-6
    # without the P0 scaling the neighbours at 100 and 900 Pa disagree: the held-out normal stresses are missed
    a = limits.knn_coefficients(train, test, "a", 32, "linear", 1.0, 0.0, secant=False)
    assert limits.errors(test, a)["loading.normal"] > 0.1


def test_direct_regression_is_exact_for_a_stress_linear_in_the_features(limits):
    """Normal stress / P0 linear in the strain components: the local-linear fit of variant (d) reproduces it on
    the held-out sigmaN; the scalar strains alone (variant a) cannot tell the paths apart."""
    st = synthetic_states(elastic_in_p0)
    train, test = limits.take(st, ~st["heldout"]), limits.take(st, st["heldout"])
    err = limits.stress_errors(test, limits.direct_stress(train, test, "d", 64, "linear", 2.0, 1.0))
    assert err["loading.normal"] < 1e-3 and err["unloading.normal"] < 1e-3
    err = limits.stress_errors(test, limits.direct_stress(train, test, "a", 64, "linear", 2.0, 1.0))
    assert err["loading.normal"] > 0.3


def test_parametric_fit_is_the_laws_fit(limits):
    """The workflow's law basis, bounds and ridge give the coefficients hybridgran's fit_law gives."""
    law = Law.load()

    def from_default_law(strain, rho, p0):
        return law.coefficients(np.linalg.norm(strain[:, :3], axis=1), np.linalg.norm(strain[:, 3:], axis=1), rho)

    st = synthetic_states(from_default_law)
    st["stress"] += np.random.default_rng(4).normal(scale=2.0, size=st["stress"].shape)  # not exactly the law's
    st["p"] = np.linalg.norm(st["stress"][:, :3] + st["sigma0"][:, :3], axis=1)
    data = fit_law(st["strain"], st["stress"], st["rho"], st["branch"], sigma0=st["sigma0"], weight=st["weight"])
    cfg = limits.strain_config(st["strain"], st["rho"])
    model = limits.parametric_fit(st, limits.phi_law(cfg))
    ours = limits.parametric_coefficients(model, st)
    theirs = np.concatenate(
        [
            Law(data).coefficients(
                np.linalg.norm(st["strain"][sel, :3], axis=1),
                np.linalg.norm(st["strain"][sel, 3:], axis=1),
                st["rho"][sel],
                b,
            )
            for b in ("loading", "unloading")
            for sel in [st["branch"] == b]
        ]
    )
    order = np.concatenate([np.nonzero(st["branch"] == b)[0] for b in ("loading", "unloading")])
    assert np.max(np.abs(ours[order] - theirs) / np.abs(theirs).max(axis=0)) < 1e-6
