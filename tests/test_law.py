"""The law: per-state A-solve round trip, stress-matching fit, Numba vs numpy evaluation, file checks."""

import json

import numpy as np
import pytest

from hybridgran.constitutive.fit import fit_law, solve_states
from hybridgran.constitutive.kernels import law_coefficients, law_stress, scalar_strains
from hybridgran.constitutive.lawfile import Law
from hybridgran.errors import InputError


def general_states(n, rng):
    """Strain states with every component excited (so both 3x3 systems are regular)."""
    strain = rng.normal(size=(n, 6)) * np.array([1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 5e-2])
    return strain


def test_solve_states_round_trip():
    rng = np.random.default_rng(1)
    strain = general_states(50, rng)
    a_true = np.column_stack(
        [
            rng.uniform(1e5, 5e5, 50),
            rng.uniform(1e4, 1e5, 50),
            rng.uniform(-1e3, 1e3, 50),
            rng.uniform(1, 10, 50),
            rng.uniform(-1, 1, 50),
            rng.uniform(-1, 1, 50),
        ]
    )
    from hybridgran.constitutive.lawfile import stress_from_coefficients

    stress = stress_from_coefficients(a_true, strain)
    a, cond = solve_states(strain, stress)
    ok = cond.max(axis=1) < 1e8
    assert ok.sum() > 40
    np.testing.assert_allclose(a[ok], a_true[ok], rtol=1e-6)


def test_singular_state_is_flagged_not_solved():
    strain = np.zeros((1, 6))
    strain[0, 2] = 1e-3  # oedometric: eqs 1 and 2 coincide
    stress = np.array([[50.0, 50.0, 100.0, 0, 0, 0]])
    a, cond = solve_states(strain, stress)
    assert cond[0, 0] > 1e12 or not np.isfinite(cond[0, 0])
    assert np.all(np.isnan(a[0, :3]))


def synthetic_law(rng):
    """Data from a known saturating law (not exactly in the fitted basis), over a density range."""
    strain = general_states(600, rng)
    rho = rng.uniform(1400, 1550, 600)
    e_n = np.linalg.norm(strain[:, :3], axis=1)
    e_s = np.linalg.norm(strain[:, 3:], axis=1)
    t = (rho - 1400) / 150
    f1 = 400 * -np.expm1(-e_n / 3e-3) * (1 + 0.3 * t)
    f4 = 0.45 * -np.expm1(-e_s / 5e-3) * (1 + 0.1 * t)
    f3 = 20 * -np.expm1(-e_s / 1e-2)
    a = np.column_stack([f1 / e_n, 0.5 * f1 / e_n, f3 / e_s, f4 / e_s, 0.01 * f4 / e_s, -0.02 * f4 / e_s])
    from hybridgran.constitutive.lawfile import stress_from_coefficients

    return strain, rho, stress_from_coefficients(a, strain)


def test_fit_reproduces_known_law_stress():
    rng = np.random.default_rng(2)
    strain, rho, stress = synthetic_law(rng)
    law = Law(fit_law(strain, stress, rho, np.array(["loading"] * len(rho))))
    pred = law.stress(strain, rho)
    scale = np.abs(stress).mean(axis=0)
    assert np.all(np.abs(pred - stress).mean(axis=0) < 0.05 * scale)


def test_numba_law_equals_python_law():
    rng = np.random.default_rng(3)
    strain, rho, stress = synthetic_law(rng)
    law = Law(fit_law(strain, stress, rho, np.array(["loading"] * len(rho))))
    out = np.empty(6)
    for i in range(0, 600, 37):
        e_n, e_s = scalar_strains(strain[i])
        law_coefficients(law.arrays, e_n, e_s, rho[i], 0, out)
        np.testing.assert_allclose(out, law.coefficients(e_n, e_s, rho[i])[0], rtol=1e-12)
        law_stress(law.arrays, strain[i], rho[i], 0, out)
        np.testing.assert_allclose(out, law.stress(strain[i : i + 1], rho[i : i + 1])[0], rtol=1e-10, atol=1e-9)


def test_embedded_default_law_loads():
    law = Law.load()
    a = law.coefficients(1e-3, 1e-2, np.mean(law.valid_density_range))
    assert np.all(np.isfinite(a)) and a[0, 0] > 0


def test_wrong_version_is_a_clear_error(tmp_path):
    data = Law.load().data
    bad = dict(data, version=99)
    path = tmp_path / "law.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(InputError, match="version"):
        Law.load(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        Law.load(path)
    broken = json.loads(json.dumps(data))
    broken["branches"]["loading"]["A4"]["c"] = [[1.0]]
    path.write_text(json.dumps(broken))
    with pytest.raises(InputError, match="A4"):
        Law.load(path)
