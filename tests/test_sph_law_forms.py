"""The three law forms of the SPH stress (sph/kernels/constitutive.py): the paper's eqs 1-6 against
the Law object, objectivity, the 2-D/3-D agreement, mu(I) against its formula, and their contract
(scene key, summary, resume, a law without mu_i)."""

import copy
import math

import numpy as np
import pytest
from lawforms import JOP_2006_GLASS_BEADS, law_for, law_with_mu_i

from hybridgran.config.scene import load_scene
from hybridgran.constitutive.lawfile import Law, mu_of_inertial
from hybridgran.errors import InputError
from hybridgran.sph.kernels.constitutive import (
    MU_I,
    PAPER,
    QuasiStatic,
    branch_moduli,
    elastic_moduli_table,
    quasi_static_update_2d,
    quasi_static_update_3d,
)
from hybridgran.sph.run import Run
from hybridgran.sph.state import form_scalars

SIG0 = np.array([[600.0, 600.0, 1000.0, 0.0]])  # a settled K0 = 0.6 state, Pa


def quasi_static(law, **form):
    lo, hi = law.valid_density_range
    table, _ = elastic_moduli_table(law, lo, hi)
    return QuasiStatic(lo, hi, 10.0, 0.523, 6.0, 2500.0, lo, (hi - lo) / (len(table) - 1), **form), table


def paper_stress_2d(law, strain4, rho):
    """sigma0 + eqs 1-6 of the Law object (numpy) for a 2-D strain (exx, eyy, ezz, gzx), loading;
    A1..A3 times Law.stress_level_factor at P0 = |sigma0 normals|."""
    e = np.array([strain4[0], 0.0, strain4[2], 0.0, 0.0, strain4[3]])
    a = law.coefficients(np.linalg.norm(e[:3]), abs(e[5]), rho)[0]
    a[:3] *= law.stress_level_factor(np.linalg.norm(SIG0[0, :3]))
    n = SIG0[0, :3] + np.array(
        [a[0] * e[0] + a[1] * e[2] + a[2] * e[5], a[1] * (e[0] + e[2]), a[0] * e[2] + a[1] * e[0] + a[2] * e[5]]
    )
    return np.array([*n, a[3] * e[5] * np.linalg.norm(n)])  # fmt: skip


def law_with_stress_level():
    data = copy.deepcopy(Law.load().data)
    data["stress_level"] = {"reference_Pa": 500.0, "exponent": 0.5}  # a synthetic section: A1..A3 x 1.6
    return Law(data)


@pytest.mark.parametrize("law", [Law.load(), law_with_stress_level()], ids=["paper law", "stress level"])
def test_paper_form_in_monotonic_shear_is_sigma0_plus_the_laws_eqs(law):
    level = form_scalars("paper", law, 1500.0, 1e-3)
    qs, table = quasi_static(law, **level)
    sig, intact, strain = np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4))
    rho = np.array([1450.0])
    for _ in range(500):  # pure shear with a little compaction, no spin
        quasi_static_update_2d(0, -0.05, 0.5, 0.5, -0.1, 1e-4, sig, intact, SIG0, strain, np.zeros(1), rho,
                               law.arrays, qs, table)  # fmt: skip
    assert strain[0, 3] == pytest.approx(-0.05, rel=1e-10) and strain[0, 2] == pytest.approx(5e-3, rel=1e-10)
    np.testing.assert_allclose(sig[0], paper_stress_2d(law, strain[0], rho[0]), rtol=1e-10)
    assert abs(sig[0, 3]) / np.linalg.norm(sig[0, :3]) > 0.1  # the law's friction is mobilised


def test_paper_strain_stops_at_the_datas_range_in_steady_shear():
    """Sheared past the data's largest shear strain the stored strain stays there and tau/P is the
    law's F4 at that strain (steady flow)."""
    law = Law.load()
    qs, table = quasi_static(law, form=PAPER)
    sig, intact, strain = np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4))
    rho = np.array([1450.0])
    for _ in range(1000):  # simple shear to gamma = 1
        quasi_static_update_2d(0, 0.0, 0.5, 0.5, 0.0, 2e-3, sig, intact, SIG0, strain, np.zeros(1), rho,
                               law.arrays, qs, table)  # fmt: skip
    e_max = law.arrays.e_max_shear
    assert strain[0, 3] == pytest.approx(-e_max, rel=1e-12)
    f4 = law.coefficients(0.0, e_max, 1450.0)[0, 3] * e_max
    assert abs(sig[0, 3]) / np.linalg.norm(sig[0, :3]) == pytest.approx(f4, rel=1e-10)


def test_paper_strain_is_objective_under_a_rigid_rotation():
    """A spin only rotates the accumulated strain (Jaumann): its tensor invariants stay."""
    law = Law.load()
    qs, table = quasi_static(law, form=PAPER)
    strain = np.array([[2e-3, 0.0, -1e-3, 4e-3]])
    args = (np.zeros((1, 4)), np.zeros((1, 4)), SIG0, strain, np.zeros(1), np.array([1450.0]), law.arrays, qs, table)
    for _ in range(1000):  # spin 1 rad/s for 0.1 s
        quasi_static_update_2d(0, 0.0, 1.0, -1.0, 0.0, 1e-4, *args)
    exx, ezz, g = strain[0, 0], strain[0, 2], strain[0, 3]
    assert exx + ezz == pytest.approx(1e-3, rel=1e-9)
    assert exx * ezz - 0.25 * g * g == pytest.approx(2e-3 * -1e-3 - 0.25 * 4e-3**2, rel=1e-3)
    assert exx != pytest.approx(2e-3, rel=1e-2)  # and it did rotate


@pytest.mark.parametrize("form", [PAPER, MU_I])
def test_3d_update_equals_plane_strain_update_for_in_plane_motion(form):
    law = law_with_mu_i()
    mu = {k: JOP_2006_GLASS_BEADS[k] for k in ("mu_s", "mu_2")}
    qs, table = quasi_static(law, form=form, diameter=1e-3, i0=0.279, **mu)
    rng = np.random.default_rng(3)
    s2, i2, e2, a2, r2 = np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4)), np.zeros(1), np.full(1, 1450.0)
    s3, i3, e3, a3, r3 = np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((1, 6)), np.zeros(1), np.full(1, 1450.0)
    i2[0] = SIG0[0]
    i3[0, :4] = [600.0, 600.0, 1000.0, 0.0]
    sig0_3 = np.zeros((1, 6))
    sig0_3[0, :3] = SIG0[0, :3]
    for _ in range(200):
        lxx, lxz, lzx, lzz = rng.normal(0, 2.0, 4)
        c2 = quasi_static_update_2d(0, lxx, lxz, lzx, lzz, 1e-4, s2, i2, SIG0, e2, a2, r2, law.arrays, qs, table)
        L = np.array([[lxx, 0, lxz, 0, 0, 0, lzx, 0, lzz]])
        c3 = quasi_static_update_3d(0, L, 1e-4, s3, i3, sig0_3, e3, a3, r3, law.arrays, qs, table)
        assert c3 == pytest.approx(c2, rel=1e-10)
    np.testing.assert_allclose(s3[0, [0, 1, 2, 5]], s2[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(e3[0, [0, 1, 2, 5]], e2[0], rtol=1e-9, atol=1e-15)


def test_mu_i_form_shears_at_mu_of_i():
    """Steady simple shear at rate gamma_dot: sqrt(J2) / p -> mu(I) of the law's mu_i section."""
    law = law_with_mu_i()
    mu_i = law.mu_i
    d = 1e-3
    qs, table = quasi_static(law, form=MU_I, diameter=d, mu_s=mu_i["mu_s"], mu_2=mu_i["mu_2"], i0=mu_i["I0"])
    for rate in (1.0, 50.0):
        sig, intact = np.zeros((1, 4)), np.array([[800.0, 800.0, 800.0, 0.0]])
        rho = np.array([1450.0])
        for _ in range(2000):
            quasi_static_update_2d(0, 0.0, 0.5 * rate, 0.5 * rate, 0.0, 1e-4 / rate, sig, intact, SIG0,
                                   np.zeros((1, 4)), np.zeros(1), rho, law.arrays, qs, table)  # fmt: skip
        p = sig[0, :3].mean()
        q = math.sqrt(0.5 * ((sig[0, :3] - p) ** 2).sum() + sig[0, 3] ** 2)
        inertial = rate * d / math.sqrt(p / 2500.0)
        assert q / p == pytest.approx(float(mu_of_inertial(mu_i, inertial)), rel=1e-6)


SMALL = {"physics.dimension": 2, "column.width_m": 0.03, "column.height_m": 0.03, "sph.spacing_m": 0.003}


def test_law_form_is_a_scene_key_and_mu_i_needs_the_section():
    assert load_scene("one-sided", ["law.form=paper"]).law_form == "paper"
    with pytest.raises(InputError, match="law.form"):
        load_scene("one-sided", ["law.form=hypoplastic"])
    data = Law.load().data
    without = Law({k: v for k, v in data.items() if k != "mu_i"}, source="the embedded law without mu_i")
    with pytest.raises(InputError, match="needs the law's 'mu_i' section"):
        Run(load_scene("one-sided", {**SMALL, "law.form": "mu_i"}), law=without, progress=False)


def test_summary_records_the_form_and_a_resume_refuses_another(tmp_path):
    scene = {**SMALL, "law.form": "paper", "sph.t_end_s": 0.02, "sph.checkpoint_every": 1}
    scene.update({"output.vtu": False, "output.figures": False, "sph.stop_at_rest": False})
    from hybridgran.sph.run import run_collapse

    s = run_collapse(load_scene("one-sided", scene), out_dir=tmp_path, progress=False, keep_checkpoint=True)
    assert s["law_form"] == "paper"
    assert s["loose_fraction_at_rest"] is None or 0.0 <= s["loose_fraction_at_rest"] <= 1.0
    run = Run(load_scene("one-sided", {**scene, "law.form": "elastoplastic"}), out_dir=tmp_path, progress=False)
    with pytest.raises(InputError, match="law.form = 'paper'"):
        run.restore_checkpoint()


def test_a_summary_with_an_unknown_law_form_is_refused(tmp_path):
    import json

    from hybridgran.io.runfolder import SUMMARY_SCHEMA, _read_summary

    base = {k: 1.0 for k in SUMMARY_SCHEMA} | {"engine": "sph", "scene": "s", "at_rest": True, "n_particles": 1}
    base["n_steps"] = 1
    path = tmp_path / "summary.json"
    for bad, match in (({"law_form": "hypoplastic"}, "law_form"), ({"loose_fraction_at_rest": 1.5}, "loose")):
        path.write_text(json.dumps(base | bad))
        with pytest.raises(InputError, match=match):
            _read_summary(path)
    path.write_text(json.dumps(base | {"law_form": "mu_i", "loose_fraction_at_rest": 0.01}))
    assert _read_summary(path)["law_form"] == "mu_i"


def test_paper_shear_block_is_positive_definite_where_the_fit_is_not():
    """Over the law's shear-strain range the form's A5, A6 satisfy |A5| + |A6| <= A4: the fit's own
    values where they already do, else scaled down in proportion (the embedded law's secants at the
    smallest shear strains have A5 ~ A6 ~ 2.5 A4)."""
    law = Law.load()
    la = law.arrays
    for e_s in np.geomspace(la.e_min_shear, la.e_max_shear, 9):
        for rho in (la.rho_lo, la.rho_hi):
            raw = law.coefficients(1e-3, e_s, rho)[0]
            a = np.array(branch_moduli(la, 1e-3, e_s, rho, False, False))
            np.testing.assert_allclose(a[:4], raw[:4], rtol=1e-12)
            if abs(raw[4]) + abs(raw[5]) <= raw[3]:
                np.testing.assert_allclose(a[4:], raw[4:], rtol=1e-12)
            else:
                assert abs(a[4]) + abs(a[5]) == pytest.approx(a[3], rel=1e-12)
                np.testing.assert_allclose(a[4:], raw[4:] * a[3] / (abs(raw[4]) + abs(raw[5])), rtol=1e-12)


def coarse_packing_below_surface(positions, packing, bin_m):
    """Mean packing per x-z bin of side ``bin_m``, the top occupied bin of each column left out (the
    one-bin surface layer)."""
    col = np.floor(positions[:, 0] / bin_m).astype(int)
    row = np.floor(positions[:, -1] / bin_m).astype(int)
    top = np.full(col.max() + 1, -1)
    np.maximum.at(top, col, row)
    inner = row < top[col]
    keys, where = np.unique(np.column_stack([col[inner], row[inner]]), axis=0, return_inverse=True)
    return np.bincount(where.ravel(), packing[inner]) / np.bincount(where.ravel())


@pytest.mark.parametrize("form", ["elastoplastic", "mu_i"])
def test_the_paper_beds_deposit_has_no_loose_phase(form):
    """At rest, the 2-D paper bed's deposit is at packing >= 0.52 in every bin of two spacings below the
    surface layer, and under 2 % of its particles below 0.5. Before parted particles kept their
    tension, 14 % were below 0.5, down to 0.25 (docs/measurements.md)."""
    from hybridgran.sph.run import run_collapse

    scene = load_scene("one-sided", {"physics.dimension": 2, "output.vtu": False, "output.figures": False,
                                     "law.form": form})  # fmt: skip
    final = {}
    s = run_collapse(scene, law=law_for(form), progress=False, final_state=final)
    assert s["at_rest"]
    assert s["loose_fraction_at_rest"] <= 0.02
    bins = coarse_packing_below_surface(final["positions"], final["packing_fraction"], 2 * scene.sph["spacing_m"])
    assert bins.min() >= 0.52
