"""The SPH law forms driven through the DEM shear cell's own load path, against the cell.

One SPH particle (the solver's quasi-3-D stress update, nothing else) starts at the cell's bulk density
in an at-rest state at sigmaN (sigma_xx = sigma_yy = K0 sigmaN, Jaky's K0 of the form's steady
friction: the state's start only, the steady ratio does not depend on it) and is sheared as the cell
shears its measurement cell: du_x/dz = const, the lateral strains zero, du_z/dz adjusted each step so
that sigma_zz stays at sigmaN (the plate's load). Its tau_zx/sigma_zz at a shear strain of
``--gamma`` is set beside the DEM cell's late-loading tau_zx/sigma_zz of each simple-shear run of a
calibration (its summary.json). A simple shear at constant normal stress with no lateral strain is
also the infinite slope: tau/sigma on the slope-parallel plane at steady flow, tan of the angle at
which a uniform layer of that material flows. So the table says what friction each form carries
into the collapse, before any SPH discretisation of the bed.

    python workflows/cell_path_friction.py docs/paper_calibration/summary.json --out docs/law_forms
"""

import argparse
import math
from pathlib import Path

import numpy as np

from hybridgran.config.scene import load_scene
from hybridgran.io.files import read_json, write_json
from hybridgran.sph.kernels.constitutive import quasi_static_update_3d
from hybridgran.sph.state import jaky_k0, make_setup, shear_plane_friction

FORMS = ("elastoplastic", "mu_i")  # the paper form's stress is eqs 1-6 themselves: the fit's residuals
DT_S = 2e-5
SHEAR_RATE = 1.0  # 1/s: quasi-static for the two forms (mu_i: I ~ 1e-3 at 100 Pa, 0.2 mm grains)


def cell_path(setup, sigma_n, rho, gamma_end):
    """tau_zx/sigma_zz and packing of one particle sheared to ``gamma_end`` at constant sigma_zz."""
    qs, table, law = setup.qs, setup.table, setup.law.arrays
    k0 = jaky_k0(shear_plane_friction(qs, setup.law, rho))
    sig_int = np.array([[k0 * sigma_n, k0 * sigma_n, sigma_n, 0.0, 0.0, 0.0]])
    sig, sig0 = sig_int.copy(), sig_int.copy()
    strain, e_acc, density = np.zeros((1, 6)), np.zeros(1), np.array([rho])
    grad = np.zeros((1, 9))
    a1 = float(table[:, 0].mean())  # the gain of the sigma_zz control: the stiffness's scale
    for _ in range(round(gamma_end / (SHEAR_RATE * DT_S))):
        grad[0, 2] = SHEAR_RATE  # du_x/dz
        grad[0, 8] = -0.5 * (sigma_n - sig[0, 2]) / (a1 * DT_S)  # du_z/dz: back to sigmaN
        quasi_static_update_3d(0, grad, DT_S, sig, sig_int, sig0, strain, e_acc, density, law, qs, table)
    return abs(sig[0, 5]) / sig[0, 2], density[0] / qs.rho_particle


def rows(calibration, law=None, gamma_end=0.5):
    cases = {k: c for k, c in calibration["cases"].items() if c.get("path") == "shear" and "normal_stress_Pa" in c}
    out = []
    for form in FORMS:
        setup = make_setup(load_scene("one-sided", {"law.form": form}), law)
        for name, case in cases.items():
            ratio, phi = cell_path(setup, case["normal_stress_Pa"], case["bulk_density_initial_kgm3"], gamma_end)
            dem = case["late_loading_friction_tau_over_szz"]
            out.append(
                {
                    "form": form,
                    "case": name,
                    "normal_stress_Pa": case["normal_stress_Pa"],
                    "packing_initial": case["packing_fraction_initial"],
                    "dem_tau_over_szz": dem,
                    "sph_tau_over_szz": ratio,
                    "sph_packing_end": phi,
                    "dem_angle_deg": math.degrees(math.atan(dem)),
                    "sph_angle_deg": math.degrees(math.atan(ratio)),
                }
            )
    return out


def markdown(table, gamma_end):
    lines = [
        f"| form | DEM run | σN (Pa) | φ0 | DEM τ/σzz (atan) | SPH τ/σzz at γ = {gamma_end:g} (atan) | SPH φ |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lines.append(
            f"| {r['form']} | {r['case']} | {r['normal_stress_Pa']:.0f} | {r['packing_initial']:.3f} | "
            f"{r['dem_tau_over_szz']:.3f} ({r['dem_angle_deg']:.1f}°) | {r['sph_tau_over_szz']:.3f} "
            f"({r['sph_angle_deg']:.1f}°) | {r['sph_packing_end']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("calibration", type=Path, help="a calibration's summary.json")
    p.add_argument("--law", default=None, help="law JSON (default: the embedded law)")
    p.add_argument("--gamma", type=float, default=0.5, help="the shear strain the ratio is read at")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    table = rows(read_json(args.calibration), args.law, args.gamma)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "cell_path_friction.json", {"gamma": args.gamma, "rows": table})
    (args.out / "cell_path_friction.md").write_text(markdown(table, args.gamma), encoding="utf-8")
    print(markdown(table, args.gamma))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
