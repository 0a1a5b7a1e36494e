"""``hybridgran law show|plot|export``: the law file outside the solver. The exported A's are checked
against the functional form of hybridgran/constitutive/lawfile.py evaluated here from the raw
coefficients of the file, so a mixed-up branch, coefficient, strain or density column fails."""

import json

import numpy as np
import pytest

from hybridgran.cli import main
from hybridgran.constitutive.lawfile import COEFFICIENTS, default_law_path
from hybridgran.io.files import read_csv

# a synthetic mu(I) section written for these tests (not a fit): Jop et al. 2006's glass-bead values
# mu_s = tan 21 deg, mu_2 = tan 33 deg, I0 = 0.279, with a made-up linear dilatancy and four points
MU_I = {
    "form": "mu_s + (mu_2 - mu_s) / (I0 / I + 1)",
    "mu_s": 0.383,
    "mu_2": 0.643,
    "I0": 0.279,
    "phi_max": 0.6,
    "b_phi": 0.2,
    "relative_rms": 0.05,
    "phi_rms": 0.004,
    "points": {
        "inertial_number": [1e-3, 1e-2, 0.05, 0.2],
        "mu": [0.385, 0.392, 0.425, 0.49],
        "packing_fraction": [0.6, 0.598, 0.59, 0.56],
        "normal_stress_Pa": [500.0] * 4,
        "plate_speed_mps": [0.001, 0.01, 0.05, 0.2],
    },
}


@pytest.fixture
def law_with_mu_i(tmp_path):
    data = json.loads(default_law_path().read_text())
    data.update(version=2, mu_i=MU_I)
    path = tmp_path / "law_mu_i.json"
    path.write_text(json.dumps(data))
    return path


@pytest.fixture
def law_without_mu_i(tmp_path):
    data = json.loads(default_law_path().read_text())
    data.pop("mu_i", None)
    path = tmp_path / "law_no_mu_i.json"
    path.write_text(json.dumps(data))
    return path


def a_by_hand(c, scales, e, t):
    """A_k(e, t) = sum_i (1 - exp(-e / e_i)) (c_i0 (1 - t) + c_i1 t) / e."""
    c = np.asarray(c, float)
    weights = c[:, 0] * (1 - t) + c[:, 1] * t
    return float(np.sum((1 - np.exp(-e / np.asarray(scales))) * weights) / e)


def test_export_csv_holds_the_law_as_the_file_defines_it(tmp_path, capsys):
    assert main(["law", "export", "--out", str(tmp_path), "--n-strain", "7", "--n-density", "3"]) == 0
    path = tmp_path / "law_coefficients.csv"
    assert capsys.readouterr().out.strip() == str(path)
    table = read_csv(path)
    assert list(table) == [
        "branch",
        "normal_strain",
        "shear_strain",
        "bulk_density_kgm3",
        "A1_Pa",
        "A2_Pa",
        "A3_Pa",
        "A4",
        "A5",
        "A6",
    ]
    data = json.loads(default_law_path().read_text())
    vr = data["valid_range"]
    rho_lo, rho_hi = vr["bulk_density_kgm3"]
    assert len(table["branch"]) == 2 * 7 * 3
    for row in range(len(table["branch"])):
        branch = data["branches"][table["branch"][row]]
        t = (table["bulk_density_kgm3"][row] - rho_lo) / (rho_hi - rho_lo)
        for k, key in enumerate(COEFFICIENTS):
            normal = k < 2
            e = table["normal_strain" if normal else "shear_strain"][row]
            scales = data["strain_scales"]["normal" if normal else "shear"]
            column = f"{key}_Pa" if k < 3 else key
            assert table[column][row] == pytest.approx(a_by_hand(branch[key]["c"], scales, e, t), rel=1e-9, abs=1e-9)
    for name, key in (("normal_strain", "normal_strain"), ("shear_strain", "shear_strain")):
        assert min(table[name]) == pytest.approx(vr[key][0]) and max(table[name]) == pytest.approx(vr[key][1])
    assert min(table["bulk_density_kgm3"]) == pytest.approx(rho_lo)


def test_export_json_nests_the_same_grid(tmp_path):
    assert main(["law", "export", "--out", str(tmp_path), "--format", "json", "--n-strain", "4"]) == 0
    data = json.loads((tmp_path / "law_coefficients.json").read_text())
    assert data["law"] == "the embedded default law"
    loading = data["branches"]["loading"]
    assert np.shape(loading["A1_Pa"]) == (4, 5) and len(loading["normal_strain"]) == 4
    assert len(loading["bulk_density_kgm3"]) == 5


def test_export_refuses_a_grid_of_one_strain(tmp_path, capsys):
    assert main(["law", "export", "--out", str(tmp_path), "--n-strain", "1"]) == 2
    assert "need at least 2 x 1" in capsys.readouterr().err


def test_show_prints_ranges_residuals_and_provenance(capsys):
    assert main(["law", "show"]) == 0
    text = capsys.readouterr().out
    data = json.loads(default_law_path().read_text())
    lo, hi = data["valid_range"]["shear_strain"]
    assert f"{lo:.3g} .. {hi:.3g}" in text
    assert f"rms {data['fit_residuals']['loading']['normal']['rms_Pa']:.4g} Pa" in text
    assert "the embedded default law" in text and "preset paper" in text and "mu(I)" in text


def test_show_prints_the_mu_i_section_when_present(law_with_mu_i, capsys):
    assert main(["law", "show", str(law_with_mu_i)]) == 0
    text = capsys.readouterr().out
    assert "mu_s 0.383, mu_2 0.643, I0 0.279" in text and "4 DEM points, I 0.001 .. 0.2" in text


def test_plot_writes_the_surfaces_and_mu_i_only_when_present(tmp_path, law_with_mu_i, law_without_mu_i):
    from matplotlib.image import imread

    assert main(["law", "plot", str(law_without_mu_i), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["law_A_surfaces.png"]
    assert main(["law", "plot", str(law_with_mu_i), "--out", str(tmp_path / "b")]) == 0
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["law_A_surfaces.png", "law_mu_i.png"]
    image = imread(tmp_path / "b" / "law_mu_i.png")
    assert image.shape[0] > 200 and image.shape[1] > 400 and np.ptp(image) > 0  # drawn, not blank
