"""The law inside the SPH kernels: the Numba evaluation equals the Law object's, and the
hypoelastic-plastic update reproduces the law in monotonic shear."""

import math

import numpy as np
import pytest

from hybridgran.constitutive.kernels import law_coefficients, law_stress
from hybridgran.constitutive.lawfile import Law
from hybridgran.sph.kernels.constitutive import (
    Kinetic,
    QuasiStatic,
    collisional_pressure_viscosity,
    elastic_moduli_table,
    mobilised_friction,
    moduli_at,
    packing_factor,
    quasi_static_update_2d,
    shift_parted_tension,
    steady_friction,
)

ZERO = np.zeros((1, 4))  # the settled stress sigma0, unused by the elastoplastic form


@pytest.fixture(scope="module")
def law():
    return Law.load()


def quasi_static(law):
    lo, hi = law.valid_density_range
    table, _ = elastic_moduli_table(law, lo, hi)
    return QuasiStatic(lo, hi, 10.0, 0.523, 6.0, 2500.0, lo, (hi - lo) / (len(table) - 1)), table


def test_numba_law_equals_python_law(law):
    rng = np.random.default_rng(0)
    la = law.arrays
    strain = rng.normal(0, 2e-3, (50, 6))
    rho = rng.uniform(1300, 1600, 50)
    coef = law.coefficients(np.linalg.norm(strain[:, :3], axis=1), np.linalg.norm(strain[:, 3:], axis=1), rho)
    stress = law.stress(strain, rho)
    out = np.empty(6)
    for k in range(50):
        law_coefficients(la, np.linalg.norm(strain[k, :3]), np.linalg.norm(strain[k, 3:]), rho[k], 0, out)
        np.testing.assert_allclose(out, coef[k], rtol=1e-12, atol=1e-12 * np.abs(coef[k]).max())
        law_stress(la, strain[k], rho[k], 0, out)
        np.testing.assert_allclose(out, stress[k], rtol=1e-10, atol=1e-10 * np.abs(stress[k]).max())


def test_mobilised_friction_is_the_laws_f4(law):
    qs, _ = quasi_static(law)
    la = law.arrays
    for e in np.geomspace(la.e_min_shear, la.e_max_shear, 7)[1:-1]:
        for rho in (1300.0, 1450.0, 1700.0):
            r = min(max(rho, qs.rho_lo), qs.rho_hi)  # the kernel clamps to the valid range
            f4 = law.coefficients(1e-3, e, r)[0, 3] * e  # tau/P = A4 gamma in simple shear
            assert mobilised_friction(la, e, rho, qs) == pytest.approx(max(f4, 0.0), rel=1e-10, abs=1e-15)


def test_moduli_table_is_usable_and_interpolated(law):
    qs, table = quasi_static(law)
    assert np.all(table[:, 0] > 0) and np.all(table[:, 2] > 0) and np.all(table[:, 1] < table[:, 0])
    a1, a2, a4 = moduli_at(table, qs, qs.rho_lo)
    assert (a1, a2, a4) == pytest.approx(tuple(table[0]))
    mid = moduli_at(table, qs, qs.rho_lo + 0.5 * qs.table_drho)
    assert mid == pytest.approx(tuple(0.5 * (table[0] + table[1])))
    assert moduli_at(table, qs, 1e9) == pytest.approx(tuple(table[-1]))


def shear(law, gamma_end, n=4000, p0=1000.0, rho=1500.0, mu_floor=0.0):
    """Drive one particle through pure shear (no spin) from an isotropic state; return the
    history (gamma, tau, p)."""
    qs, table = quasi_static(law)
    qs = qs._replace(mu_floor=mu_floor)
    sig = np.array([[p0, p0, p0, 0.0]])
    strain = np.zeros((1, 4))
    e_acc = np.zeros(1)
    rhoa = np.array([rho])
    rate, dt = 1.0, gamma_end / n
    out = []
    for _ in range(n):
        quasi_static_update_2d(
            0, 0.0, 0.5 * rate, 0.5 * rate, 0.0, dt, sig, sig, ZERO, strain, e_acc, rhoa, law.arrays, qs, table
        )
        out.append((abs(strain[0, 3]), abs(sig[0, 3]), sig[0, :3].mean()))
    return np.array(out), sig, e_acc, rhoa


def test_monotonic_shear_follows_the_law(law):
    """tau / P of the SPH stress equals the law's tau / P (Law.stress) along a monotonic shear."""
    hist, sig, e_acc, rho = shear(law, 0.3)
    assert rho[0] == pytest.approx(1500.0)  # isochoric
    for g, tau, p in hist[200::400]:
        if g < 2e-3:
            continue
        strain = np.array([[1e-3, 1e-3, 1e-3, 0, 0, g]])
        ref = law.stress(strain, 1500.0)[0]
        ratio_law = ref[5] / np.linalg.norm(ref[:3])
        assert tau / (math.sqrt(3) * p) == pytest.approx(ratio_law, rel=2e-3)
    assert e_acc[0] == pytest.approx(0.3, rel=1e-9)


def test_friction_floor_caps_the_shear_at_the_steady_friction(law):
    """With the steady friction as the floor (law.form = "elastoplastic" as run) tau / P rises on
    the elastic line A4 P gamma to mu_ss and holds there while F4 is below it."""
    mu_ss = steady_friction(law, 1500.0)
    hist, sig, e_acc, rho = shear(law, 0.1, mu_floor=mu_ss)
    qs, table = quasi_static(law)
    a4 = moduli_at(table, qs, 1500.0)[2]
    ratio = hist[:, 1] / (math.sqrt(3) * hist[:, 2])
    elastic = hist[:, 0] < 0.9 * mu_ss / a4
    np.testing.assert_allclose(ratio[elastic], a4 * hist[elastic, 0], rtol=1e-6)
    for g, r in zip(hist[~elastic][::200, 0], ratio[~elastic][::200], strict=True):
        if g > 1.1 * mu_ss / a4:
            assert r == pytest.approx(max(mu_ss, mobilised_friction(law.arrays, g, 1500.0, qs)), rel=1e-9)


def test_unloading_is_elastic(law):
    """Reversing the shear first unloads elastically (tau drops faster than the envelope)."""
    hist, sig, e_acc, rho = shear(law, 0.05)
    qs, table = quasi_static(law)
    strain = np.zeros((1, 4))
    tau0 = sig[0, 3]
    for _ in range(20):  # reverse by 2e-3
        quasi_static_update_2d(0, 0.0, -0.5, -0.5, 0.0, 1e-4, sig, sig, ZERO, strain, e_acc, rho, law.arrays, qs, table)
    p = sig[0, :3].mean()
    mu = mobilised_friction(law.arrays, e_acc[0], rho[0], qs)
    a4 = moduli_at(table, qs, rho[0])[2]
    expected = abs(tau0) - a4 * math.sqrt(3) * p * 2e-3  # elastic: d tau = A4 P d gamma
    assert abs(sig[0, 3]) == pytest.approx(max(expected, 0.0), rel=1e-6, abs=1e-9)
    assert abs(sig[0, 3]) < 0.999 * mu * math.sqrt(3) * p  # strictly inside the cone


def test_tension_cut_off(law):
    qs, table = quasi_static(law)
    sig = np.zeros((1, 4))
    intact = np.array([[100.0, 100.0, 100.0, 20.0]])
    strain = np.zeros((1, 4))
    e_acc = np.zeros(1)
    rho = np.array([1500.0])
    quasi_static_update_2d(0, 10.0, 0.0, 0.0, 10.0, 1e-2, sig, intact, ZERO, strain, e_acc, rho, law.arrays, qs, table)
    assert np.all(sig == 0.0)
    assert intact[0, 3] == 0.0 and intact[0, 0] == intact[0, 1] == intact[0, 2] < 0.0  # parted: isotropic tension
    assert rho[0] < 1500.0 * math.exp(-0.19)


def test_parted_particle_carries_again_at_the_density_where_it_parted(law):
    """Dilated from 800 Pa isotropic and re-compacted along the same path, a particle carries no stress
    below the density where its mean stress reached zero, rho0 exp(-p0/K) with K = (A1 + 2 A2)/3 (the
    bulk modulus, constant below the law's density range), and is back at 800 Pa at rho0."""
    qs, table = quasi_static(law)
    rho0 = 0.55 * qs.rho_particle
    assert rho0 < qs.rho_lo  # K constant along the path
    a1, a2, _ = moduli_at(table, qs, rho0)
    k = (a1 + 2.0 * a2) / 3.0
    rho_parted = rho0 * math.exp(-800.0 / k)
    sig = np.zeros((1, 4))
    intact = np.full((1, 4), 800.0)
    intact[0, 3] = 0.0
    rho = np.array([rho0])
    rate, steps = 0.5, 200
    dt = math.log(rho0 / (0.45 * qs.rho_particle)) / (2 * rate * steps)  # to phi = 0.45 and back
    seen = []
    for sign in [1.0] * steps + [-1.0] * steps:
        quasi_static_update_2d(0, sign * rate, 0.0, 0.0, sign * rate, dt, sig, intact, ZERO, np.zeros((1, 4)),
                               np.zeros(1), rho, law.arrays, qs, table)  # fmt: skip
        seen.append((rho[0], sig[0, :3].mean()))
    rho_s, p_s = np.array(seen).T
    margin = 1e-6 * rho_parted
    assert np.all(p_s[rho_s < rho_parted - margin] == 0.0)
    assert np.all(p_s[rho_s > rho_parted + margin] > 0.0)
    assert rho[0] == pytest.approx(rho0, rel=1e-12)
    assert intact[0, :3].mean() == pytest.approx(800.0, rel=1e-9)


def test_a_density_filter_moves_parted_tension_as_a_step_of_that_density_would(law):
    """Particle 0 parted (isotropic tension), particle 1 compressive. A step of isotropic compression
    takes 0's density from rho0 to rho1 and its tension towards zero; the filter's shift, handed the
    same two densities, must give the same intact stress, and leave particle 1's alone."""
    qs, table = quasi_static(law)
    rho0 = 0.55 * qs.rho_particle
    stepped = np.array([[-50.0, -50.0, -50.0, 0.0]])
    rho = np.array([rho0])
    quasi_static_update_2d(0, -0.5, 0.0, 0.0, -0.5, 1e-3, np.zeros((1, 4)), stepped, ZERO, np.zeros((1, 4)),
                           np.zeros(1), rho, law.arrays, qs, table)  # fmt: skip
    assert rho[0] > rho0 and -50.0 < stepped[0, 0] < 0.0  # compacted, still parted
    filtered = np.array([[-50.0, -50.0, -50.0, 0.0], [300.0, 200.0, 250.0, 10.0]])
    shift_parted_tension(np.array([0, 1]), filtered, np.array([rho0, rho0]), np.array([rho[0], 1.1 * rho0]), table, qs)
    np.testing.assert_allclose(filtered[0], stepped[0], rtol=1e-12, atol=1e-9)
    assert filtered[1].tolist() == [300.0, 200.0, 250.0, 10.0]


def test_packing_factor():
    qs = QuasiStatic(1350.0, 1550.0, 1.0, 0.523, 6.0, 2500.0, 1350.0, 5.0)
    assert packing_factor(0.6, qs) == 1.0
    assert packing_factor(0.523 * 0.9, qs) == pytest.approx(0.9**6)


def test_collisional_stress_is_small_and_grows_with_shear_rate():
    kin = Kinetic(2e-4, 0.9, 2500.0, 0.64)
    assert collisional_pressure_viscosity(0.6, 0.0, kin) == (0.0, 0.0)
    p1, mu1 = collisional_pressure_viscosity(0.6, 50.0, kin)  # shear rate 10 /s
    p2, mu2 = collisional_pressure_viscosity(0.6, 5000.0, kin)  # 100 /s
    assert 0 < p1 < 1.0 and 0 < mu1 < 0.1  # far below the ~100-1000 Pa quasi-static stress
    assert p2 == pytest.approx(100 * p1) and mu2 == pytest.approx(10 * mu1)  # Bagnold scaling
    p_dilute, _ = collisional_pressure_viscosity(0.01, 5000.0, kin)
    assert p_dilute < 0.05 * p2  # vanishes as a particle flies apart


def test_packing_multiplier_is_reversible(law):
    """Below phi_c the stress is the intact stress times (phi/phi_c)^6, a plain multiplier: the same
    intact stress at a packing above phi_c again carries in full."""
    qs, table = quasi_static(law)
    qs = qs._replace(mu_floor=steady_friction(law, 1500.0))  # as make_setup: the state lies inside the cone
    intact = np.array([[800.0, 700.0, 800.0, 50.0]])
    for phi in (0.45, 0.55):
        sig = np.zeros((1, 4))
        rho = np.array([phi * qs.rho_particle])
        quasi_static_update_2d(0, 0.0, 0.0, 0.0, 0.0, 1e-4, sig, intact, ZERO, np.zeros((1, 4)), np.zeros(1), rho,
                               law.arrays, qs, table)  # fmt: skip
        np.testing.assert_allclose(intact, [[800.0, 700.0, 800.0, 50.0]], rtol=1e-12)
        np.testing.assert_allclose(sig, min(1.0, (phi / qs.phi_critical) ** 6) * intact, rtol=1e-12)


def test_loose_cycling_does_not_ratchet(law):
    """A particle loosened below phi_c and then cycled in volume keeps an intact stress bounded by
    one cycle's elastic increment (the tension cut-off does not pump it up)."""
    qs, table = quasi_static(law)
    rho0 = 0.53 * qs.rho_particle
    sig = np.array([[800.0, 800.0, 800.0, 0.0]])
    intact = sig.copy()
    strain = np.zeros((1, 4))
    e_acc = np.full(1, 0.1)
    rho = np.array([rho0])
    rate = 0.5
    steps = 100
    dt = math.log(rho0 / (0.45 * qs.rho_particle)) / (2 * rate * steps)  # to phi = 0.45
    for _ in range(steps):
        quasi_static_update_2d(
            0, rate, 0.0, 0.0, rate, dt, sig, intact, ZERO, strain, e_acc, rho, law.arrays, qs, table
        )
    phi = rho[0] / qs.rho_particle
    assert phi == pytest.approx(0.45, rel=1e-9)
    amp = 2e-3  # volumetric strain amplitude of the cycles, each half-cycle in 10 steps
    a1 = moduli_at(table, qs, rho[0])[0]
    for _ in range(100):
        for sign in (-1.0, 1.0, 1.0, -1.0):
            for _ in range(10):
                quasi_static_update_2d(
                    0,
                    sign * rate,
                    0.0,
                    0.0,
                    sign * rate,
                    amp / (20 * rate),
                    sig,
                    intact,
                    ZERO,
                    strain,
                    e_acc,
                    rho,
                    law.arrays,
                    qs,
                    table,
                )
    assert intact[0, :3].mean() < 2 * a1 * amp
    carried = intact[0, :3].mean() > 0.0  # else parted: no output
    np.testing.assert_allclose(sig, carried * packing_factor(rho[0] / qs.rho_particle, qs) * intact, rtol=1e-12)


@pytest.mark.parametrize("phi", [0.60, 0.53])
def test_plastic_dilatancy_in_constant_volume_shear(law, phi):
    """Pure shear at constant volume, at the cone: all shear past the elastic part is plastic, and the
    law's dilatancy beta = k (phi - phi_c) turns it into elastic compression, so the mean stress
    moves by K beta per unit plastic shear strain (K = (A1 + 2 A2)/3): up for a dense packing
    (dilatant hardening), down for one looser than phi_c."""
    dil = law.dilatancy
    qs, table = quasi_static(law)
    qs = qs._replace(mu_floor=steady_friction(law, 1500.0), dil_k=dil["k"], dil_phi_c=dil["phi_c"])
    rho = np.array([phi * qs.rho_particle])
    a1, a2, _ = moduli_at(table, qs, min(max(rho[0], qs.rho_lo), qs.rho_hi))
    k_beta = (a1 + 2 * a2) / 3 * dil["k"] * (phi - dil["phi_c"])
    p0 = 300.0
    sig = np.zeros((1, 4))
    intact = np.array([[p0, p0, p0, 0.0]])
    e_acc = np.zeros(1)
    steps, dgamma = 4000, 2e-5
    first_plastic = None
    for n in range(steps):
        p_before = intact[0, :3].mean()
        quasi_static_update_2d(0, 0.0, 0.5 * dgamma / 1e-3, 0.5 * dgamma / 1e-3, 0.0, 1e-3, sig, intact, ZERO,
                               np.zeros((1, 4)), e_acc, rho, law.arrays, qs, table)  # fmt: skip
        if first_plastic is None and intact[0, :3].mean() != p_before:
            first_plastic, p_start = n, p_before
    assert rho[0] == phi * qs.rho_particle  # constant volume
    assert first_plastic is not None
    plastic_gamma = (steps - first_plastic) * dgamma
    expected = p_start + k_beta * plastic_gamma
    assert intact[0, :3].mean() == pytest.approx(expected, rel=0.02)
    assert (intact[0, :3].mean() - p_start) * (phi - dil["phi_c"]) > 0


@pytest.mark.parametrize("form", ["elastoplastic", "mu_i"])
def test_steady_simple_shear_carries_the_shear_plane_friction(law, form):
    """Sheared at constant sigma_zz with no lateral strain (the shear cell's path), one quasi-3-D
    particle's tau_zx / sigma_zz settles at the Coulomb friction the setup gives Jaky's K0:
    sqrt(3) mu_ss (elastoplastic) or mu_s (mu_i), from the cones sqrt(J2) <= mu sqrt(3) p and mu p."""
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.kernels.constitutive import quasi_static_update_3d
    from hybridgran.sph.state import make_setup, shear_plane_friction

    setup = make_setup(load_scene("one-sided", {"law.form": form}), law)
    qs = setup.qs._replace(dil_k=0.0)  # no plastic dilatancy (the sigma_zz control still compacts a little)
    sigma_n, dt, rate = 500.0, 2e-5, 1.0
    sig = np.array([[setup.k0 * sigma_n, setup.k0 * sigma_n, sigma_n, 0.0, 0.0, 0.0]])
    sig_int, sig0 = sig.copy(), sig.copy()
    strain, e_acc, rho, grad = np.zeros((1, 6)), np.zeros(1), np.array([setup.rho0]), np.zeros((1, 9))
    a1 = float(setup.table[:, 0].mean())
    for _ in range(round(0.5 / (rate * dt))):
        grad[0, 2] = rate  # du_x/dz
        grad[0, 8] = -0.5 * (sigma_n - sig[0, 2]) / (a1 * dt)  # du_z/dz holds sigma_zz at sigma_n
        quasi_static_update_3d(0, grad, dt, sig, sig_int, sig0, strain, e_acc, rho, law.arrays, qs, setup.table)
    # tau < sqrt(J2) by the normal deviator the spin keeps up (sigma_xx 3 % below sigma_zz): 1-2 %
    assert abs(sig[0, 5]) / sig[0, 2] == pytest.approx(shear_plane_friction(qs, law, rho[0]), rel=0.02)
    assert sig[0, 0] / sig[0, 2] == pytest.approx(1.0, abs=0.04)  # the K0 state's deviator has gone
