"""The quick calibration end to end: LAMMPS shear cell -> states.csv, mu_i_points.csv, law.json, summary.json,
figures; checked against the contract and against what the cell must obey (its load, its kinematics)."""

import json

import numpy as np
import pytest

from hybridgran.constitutive.lawfile import Law, stress_from_coefficients
from hybridgran.dem.shearcell import PRESETS
from hybridgran.io.files import read_csv

pytestmark = [pytest.mark.lammps, pytest.mark.slow]  # the quick calibration: ~4 min on 2 cores

REQUIRED = (
    "case packing normal_stress_Pa path plate_speed_mps heldout branch stage time_s exx eyy ezz gxy gyz gzx "
    "sxx_Pa syy_Pa szz_Pa sxy_Pa syz_Pa szx_Pa s0xx_Pa s0zz_Pa bulk_density_kgm3 packing_fraction "
    "A1 A2 A3 A4 A5 A6 cond_normal cond_shear"
).split()
QUICK = PRESETS["quick"]
SCENE_INITIAL_DENSITY = 1500.0  # the built-in scenes' bed: packing 0.6 of 2500 kg/m3 grains


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from hybridgran.cli import main

    out = tmp_path_factory.mktemp("calibration")
    assert main(["calibrate", "--preset", "quick", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def states(quick):
    return read_csv(quick / "states.csv")


@pytest.fixture(scope="module")
def summary(quick):
    return json.loads((quick / "summary.json").read_text())


def test_outputs_follow_the_contract(quick, states, summary):
    assert set(REQUIRED) <= set(states)
    assert set(states["packing"]) == {"dense", "settled", "remove5", "remove7"}
    assert set(states["path"]) == {"shear", "lateral"}
    assert set(states["normal_stress_Pa"]) == set(QUICK.normal_stresses_Pa)
    held = np.asarray(states["heldout"]).astype(str) == "True"  # the CSV's booleans
    np.testing.assert_array_equal(held, np.asarray(states["normal_stress_Pa"]) == QUICK.heldout_stress_Pa)
    for branch in ("loading", "unloading"):
        for group in ("normal", "shear"):
            assert np.isfinite(summary["fit_residuals"][branch][group]["relative_rms_heldout"])
    assert set(summary["mu_i"]) >= {"mu_s", "mu_2", "I0", "relative_rms"}
    assert {"file", "inputs", "derived"} <= set(summary["contact_model"])
    for name in ("fig1_coefficients.png", "fig2_stress_history.png", "fig3_mu_i.png"):
        assert (quick / name).stat().st_size > 10_000
    law = Law.load(quick / "law.json")
    assert law.mu_i["mu_2"] >= law.mu_i["mu_s"] > 0
    # dense packings dilate more in shear (k > 0), and the packing of zero dilatancy is the critical
    # state the steady runs reach at their lowest I, an independent measure of it (paper preset: 0.559
    # against 0.567; quick: 0.543 against 0.563)
    steady = law.mu_i["points"]
    phi_steady = steady["packing_fraction"][int(np.argmin(steady["inertial_number"]))]
    assert law.dilatancy["k"] > 0 and abs(law.dilatancy["phi_c"] - phi_steady) < 0.03


def test_the_law_covers_the_density_of_the_built_in_beds(quick, summary):
    """The dense (frictionless-deposited) packing brings the law's range past the scenes' initial bed."""
    lo, hi = Law.load(quick / "law.json").valid_density_range
    assert lo < SCENE_INITIAL_DENSITY < hi
    assert summary["law_density_range_kgm3"] == [lo, hi]


def test_the_preparations_order_the_packings(summary):
    """Frictionless deposition packs densest (random close packing ~0.64, Agnolin & Roux 2007), the
    frictional deposit less (~0.58-0.6), and removing grains loosens it further."""
    phi = {c["packing"]: c["packing_fraction_initial"] for c in summary["cases"].values()}
    assert phi["dense"] > 0.62 > phi["settled"] > phi["remove5"] > phi["remove7"]


def test_the_cell_carries_the_applied_normal_stress(states):
    """Static balance: the cell's sigma_zz (eq 7 from the contact forces) equals the plate's load sigmaN on
    both paths (on the lateral path the load follows the shrinking box area). 5 %: the quasi-static
    states' force fluctuations in a cell of a few hundred grains."""
    szz = np.asarray(states["szz_Pa"]) + np.asarray(states["s0zz_Pa"])
    sigma_n = np.asarray(states["normal_stress_Pa"])
    for path in ("shear", "lateral"):
        sel = np.asarray(states["path"]) == path
        ratio = szz[sel] / sigma_n[sel]
        assert abs(np.median(ratio) - 1.0) < 0.05, (path, np.median(ratio))


def test_the_lateral_strain_is_the_box_strain(states, summary):
    """exx of the lateral path is -ln(Lx / Lx0): its largest value is -ln(1 - lateral_strain)."""
    sel = np.asarray(states["path"]) == "lateral"
    exx = np.asarray(states["exx"])[sel]
    np.testing.assert_allclose(exx.max(), -np.log(1 - QUICK.lateral_strain), rtol=0.02)
    assert np.all(np.abs(np.asarray(states["exx"])[~sel]) < 1e-12)  # the shear path keeps the box


def test_coefficients_are_solved_from_their_own_row(states):
    """Eqs 1-6 with each row's A's, strain and sigma0 give back that row's stress (where well conditioned)."""
    s = states
    strain = np.column_stack([s[c] for c in ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")])
    stress = np.column_stack([s[c] for c in ("sxx_Pa", "syy_Pa", "szz_Pa", "sxy_Pa", "syz_Pa", "szx_Pa")])
    sigma0 = np.column_stack([s[c] for c in ("s0xx_Pa", "s0yy_Pa", "s0zz_Pa", "s0xy_Pa", "s0yz_Pa", "s0zx_Pa")])
    a = np.column_stack([s[f"A{k}"] for k in range(1, 7)])
    ok = (s["cond_normal"] < 1e6) & (s["cond_shear"] < 1e6) & np.all(np.isfinite(a), axis=1)
    assert ok.sum() > 0.3 * len(ok)
    np.testing.assert_allclose(
        stress_from_coefficients(a[ok], strain[ok], sigma0[ok]), stress[ok], rtol=1e-6, atol=1e-6
    )


def test_cell_strain_follows_the_plate_and_friction_is_physical(states, summary):
    """The cell's shear strain over loading against the imposed plate displacement over the gap
    (kinematics: measured 0.89-1.35 x nominal over the paper preset's packings and stresses, the rough
    plates holding their neighbour layers; a lost or doubled strain falls outside 0.8-1.6), and the late-loading
    friction of the settled packing against simple-shear DEM of frictional spheres (mu_eff ~ 0.35-0.65
    for mu = 0.5 with rolling resistance; da Cruz et al. 2005, GDR MiDi 2004)."""
    for name, info in summary["cases"].items():
        if info["path"] != "shear":
            continue
        sel = (np.asarray(states["case"]) == name) & (np.asarray(states["stage"]) == "loading")
        t = np.asarray(states["time_s"])[sel]
        nominal = info["plate_speed_mps"] * (t[-1] - t[0]) / info["gap_m"]
        measured = abs(states["gzx"][sel][-1] - states["gzx"][sel][0])
        assert 0.8 * nominal < measured < 1.6 * nominal, (name, measured / nominal)
        if info["packing"] == "settled":
            assert 0.35 < info["late_loading_friction_tau_over_szz"] < 0.7


def test_mu_rises_with_the_inertial_number(quick):
    """Steady flow: the friction at the largest inertial number exceeds that at the smallest at each normal
    stress (mu(I) increases, GDR MiDi 2004), and the measured I follows the plate speed's target within a
    factor 2 (the cell shears faster than nominal; see the kinematics test)."""
    points = read_csv(quick / "mu_i_points.csv")
    for sigma in QUICK.normal_stresses_Pa:
        sel = np.asarray(points["normal_stress_Pa"]) == sigma
        inertial, mu = np.asarray(points["inertial_number"])[sel], np.asarray(points["mu"])[sel]
        assert mu[np.argmax(inertial)] > mu[np.argmin(inertial)]
        target = np.sort(QUICK.steady_inertial_numbers)
        assert np.all((np.sort(inertial) > 0.5 * target) & (np.sort(inertial) < 2.0 * target))
