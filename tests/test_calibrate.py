"""The quick calibration end to end: LAMMPS shear cell -> states.csv, law.json, summary.json, figures."""

import json

import numpy as np
import pytest

from hybridgran.constitutive.lawfile import Law, stress_from_coefficients
from hybridgran.io.files import read_csv

pytestmark = [pytest.mark.lammps, pytest.mark.slow]  # the quick calibration: ~2-3 min on 2 cores

REQUIRED = (
    "packing branch time_s shear_disp_m exx eyy ezz gxy gyz gzx sxx_Pa syy_Pa szz_Pa sxy_Pa syz_Pa szx_Pa "
    "bulk_density_kgm3 packing_fraction A1 A2 A3 A4 A5 A6 cond_normal cond_shear"
).split()


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from hybridgran.cli import main

    out = tmp_path_factory.mktemp("calibration")
    assert main(["calibrate", "--preset", "quick", "--out", str(out)]) == 0
    return out


def test_outputs_and_columns(quick):
    states = read_csv(quick / "states.csv")
    assert set(REQUIRED) <= set(states)
    assert set(states["packing"]) == {"settled", "remove5", "remove7"}
    assert set(states["branch"]) == {"loading", "unloading"}
    summary = json.loads((quick / "summary.json").read_text())
    for key in ("n_particles", "wall_time_s", "lammps_time_s", "fit_residuals"):
        assert key in summary
    assert (quick / "fig1_coefficients.png").stat().st_size > 10_000
    assert (quick / "fig2_stress_history.png").stat().st_size > 10_000
    Law.load(quick / "law.json")


def test_removal_loosens_the_packing(quick):
    summary = json.loads((quick / "summary.json").read_text())
    phi = {k: v["packing_fraction_initial"] for k, v in summary["packings"].items()}
    assert 0.55 < phi["settled"] < 0.66  # random loose to random close packing of frictional spheres
    assert phi["settled"] > phi["remove5"] > phi["remove7"]


def test_coefficients_are_solved_from_their_own_row(quick):
    """Eqs 1-6 with each row's A's and strain give back that row's stress (where well conditioned)."""
    s = read_csv(quick / "states.csv")
    strain = np.column_stack([s[c] for c in ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")])
    stress = np.column_stack([s[c] for c in ("sxx_Pa", "syy_Pa", "szz_Pa", "sxy_Pa", "syz_Pa", "szx_Pa")])
    a = np.column_stack([s[f"A{k}"] for k in range(1, 7)])
    ok = (s["cond_normal"] < 1e6) & (s["cond_shear"] < 1e6) & np.all(np.isfinite(a), axis=1)
    assert ok.sum() > 0.5 * len(ok)
    np.testing.assert_allclose(stress_from_coefficients(a[ok], strain[ok]), stress[ok], rtol=1e-6, atol=1e-6)


def test_cell_strain_follows_the_plate_and_friction_is_physical(quick):
    """Independent checks: the cell's integrated shear strain against the imposed plate displacement
    over the gap (kinematics), and the steady effective friction against simple-shear DEM of
    frictional spheres (mu_eff ~ 0.35-0.6 for mu = 0.5 with rolling resistance; da Cruz et al. 2005)."""
    s = read_csv(quick / "states.csv")
    summary = json.loads((quick / "summary.json").read_text())
    for name, info in summary["packings"].items():
        sel = (s["packing"] == name) & (s["stage"] == "shear")
        nominal = s["shear_disp_m"][sel][-1] / info["gap_m"]
        measured = abs(s["gzx"][sel][-1] - s["gzx"][sel][0])
        assert 0.6 * nominal < measured < 1.4 * nominal
        assert 0.3 < info["steady_friction_tau_over_szz"] < 0.7
        assert info["inertial_number"] < 3e-3
