"""A law file outside the solver: its summary as text (:func:`describe`), its A-surfaces and mu(I) as
figures (:func:`plot_law`) and its A's on a (strain, density) grid as a table (:func:`coefficient_grid`,
written by :func:`export_grid` as CSV or JSON) for use in other codes.

The grid spans the law's valid range: scalar normal strain e_n for A1, A2 and scalar shear strain e_s for
A3..A6, both geometric from the smallest to the largest strain of the calibration data, and bulk density
linear between the loosest and densest states. A1..A3 in Pa at the law's reference stress level (the
optional "stress_level" section scales them by (P0 / reference_Pa)^exponent in a run).
"""

from pathlib import Path

import numpy as np

from hybridgran.constitutive.lawfile import BRANCHES, COEFFICIENTS, UNITS, mu_of_inertial, phi_of_inertial
from hybridgran.errors import InputError
from hybridgran.io.files import write_csv, write_json

GRID_COLUMNS = ("normal_strain", "shear_strain", "bulk_density_kgm3")


def _name(law):
    from hybridgran.constitutive.lawfile import default_law_path

    path = getattr(law, "path", None)
    return "the embedded default law" if path is None or path == default_law_path() else str(path)


def coefficient_name(k):
    """Column name of coefficient ``k`` (0..5) with its unit: A1_Pa .. A3_Pa, A4 .. A6 (dimensionless)."""
    key = COEFFICIENTS[k]
    return f"{key}_Pa" if UNITS[key] == "Pa" else key


def branches(law):
    """The branches the file fits (a law without an unloading fit uses its loading branch for both)."""
    return [b for b in BRANCHES if law.data["branches"].get(b)]


def coefficient_grid(law, n_strain=25, n_density=5):
    """{branch: {normal_strain (n_strain,), shear_strain (n_strain,), bulk_density_kgm3 (n_density,),
    A1_Pa .. A6: (n_strain, n_density)}} over the valid range of the module docstring."""
    if n_strain < 2 or n_density < 1:
        raise InputError(f"grid of {n_strain} strains x {n_density} densities: need at least 2 x 1")
    vr = law.data["valid_range"]
    e_n = np.geomspace(*vr["normal_strain"], n_strain)
    e_s = np.geomspace(*vr["shear_strain"], n_strain)
    rho = np.linspace(*vr["bulk_density_kgm3"], n_density)
    grid = {}
    for branch in branches(law):
        a = law.coefficients(np.repeat(e_n, n_density), np.repeat(e_s, n_density), np.tile(rho, n_strain), branch)
        table = {"normal_strain": e_n, "shear_strain": e_s, "bulk_density_kgm3": rho}
        table.update({coefficient_name(k): a[:, k].reshape(n_strain, n_density) for k in range(6)})
        grid[branch] = table
    return grid


def export_grid(law, path, n_strain=25, n_density=5):
    """Write the grid to ``path``: .csv (one row per branch, strain and density) or .json (the nested grid)."""
    path = Path(path)
    grid = coefficient_grid(law, n_strain, n_density)
    if path.suffix == ".json":
        data = {
            "law": _name(law),
            "note": "A1, A2 at normal_strain; A3..A6 at shear_strain; A[i][j] at strain i, density j; "
            "stresses compressive positive; A1..A3 at the reference stress level",
            "stress_level": law.data.get("stress_level"),
            "branches": grid,
        }
        return write_json(path, data)
    if path.suffix != ".csv":
        raise InputError(f"{path}: export writes .csv or .json, not {path.suffix or 'no suffix'!r}")
    columns = {"branch": [], **{c: [] for c in GRID_COLUMNS}, **{coefficient_name(k): [] for k in range(6)}}
    for branch, table in grid.items():
        n_strain, n_density = table["A1_Pa"].shape
        columns["branch"] += [branch] * (n_strain * n_density)
        columns["normal_strain"] += np.repeat(table["normal_strain"], n_density).tolist()
        columns["shear_strain"] += np.repeat(table["shear_strain"], n_density).tolist()
        columns["bulk_density_kgm3"] += np.tile(table["bulk_density_kgm3"], n_strain).tolist()
        for k in range(6):
            columns[coefficient_name(k)] += table[coefficient_name(k)].ravel().tolist()
    return write_csv(path, columns)


def describe(law):
    """The law as text: valid ranges, per branch and coefficient the span of values over the valid range,
    fit residuals, the mu(I) section when present and a provenance summary."""
    d = law.data
    vr = d["valid_range"]
    lines = [
        f"law: {_name(law)} (format {d['format']} version {d['version']})",
        f"description: {d.get('description', '')}",
        "valid range (the calibration data's span; outside it the law is extrapolated):",
        f"  normal strain e_n  {vr['normal_strain'][0]:.3g} .. {vr['normal_strain'][1]:.3g}",
        f"  shear strain e_s   {vr['shear_strain'][0]:.3g} .. {vr['shear_strain'][1]:.3g}",
        f"  bulk density       {vr['bulk_density_kgm3'][0]:.1f} .. {vr['bulk_density_kgm3'][1]:.1f} kg/m3",
    ]
    grid = coefficient_grid(law)
    lines.append("coefficients over the valid range (min .. max; A1, A2 of e_n, A3..A6 of e_s):")
    lines.append(f"  {'branch':<10s}" + "".join(f"{f'{key} ({UNITS[key]})':>24s}" for key in COEFFICIENTS))
    for branch, table in grid.items():
        spans = [table[coefficient_name(k)] for k in range(6)]
        lines.append(f"  {branch:<10s}" + "".join(f"{a.min():>11.4g} .. {a.max():<9.4g}" for a in spans))
    residuals = d.get("fit_residuals") or {}
    if residuals:
        lines.append("fit residuals (rms of the stress the fit matches; relative to the rms stress):")
        for branch, parts in residuals.items():
            for part, r in parts.items():
                lines.append(
                    f"  {branch:<10s} {part:<7s} rms {r['rms_Pa']:.4g} Pa, relative {r['relative_rms']:.3f}, "
                    f"{r['n_states']} states"
                )
    if law.mu_i:
        lines += _describe_mu_i(law.mu_i)
    if d.get("stress_level"):
        s = d["stress_level"]
        lines.append(f"stress level: A1..A3 x (P0 / {s['reference_Pa']:.4g} Pa)^{s['exponent']:.3g}")
    lines += _describe_provenance(d.get("provenance") or {})
    return "\n".join(lines)


def _describe_mu_i(mu_i):
    lines = [
        f"mu(I) ({mu_i.get('form', 'mu_s + (mu_2 - mu_s) / (I0 / I + 1)')}):",
        f"  mu_s {mu_i['mu_s']:.4g}, mu_2 {mu_i['mu_2']:.4g}, I0 {mu_i['I0']:.4g}; "
        f"phi(I) = {mu_i['phi_max']:.4g} - {mu_i['b_phi']:.4g} I",
    ]
    if "relative_rms" in mu_i:
        phi_rms = mu_i.get("phi_rms", float("nan"))
        lines.append(f"  relative rms of mu {mu_i['relative_rms']:.3g}, rms of phi {phi_rms:.3g}")
    inertial = (mu_i.get("points") or {}).get("inertial_number")
    if inertial:
        lines.append(f"  {len(inertial)} DEM points, I {min(inertial):.3g} .. {max(inertial):.3g}")
    return lines


def _describe_provenance(prov):
    if not prov:
        return ["provenance: none recorded"]
    preset = prov.get("preset") or {}
    materials = prov.get("materials") or {}
    parts = [
        f"hybridgran {prov.get('hybridgran_version', '?')}",
        f"LAMMPS {prov.get('lammps_version', '?')}",
        f"preset {preset.get('name', '?') if isinstance(preset, dict) else preset}",
        f"packings {', '.join(prov.get('packings', [])) or '?'}",
        f"seed {prov.get('seed', '?')}",
        f"material {materials.get('name', '?')}",
        f"created {prov.get('created', '?')}",
    ]
    return ["provenance: " + "; ".join(parts)]


def plot_law(law, out_dir):
    """Write law_A_surfaces.png (A1 over e_n and density, A4 over e_s and density, each branch) and, when
    the law has a mu(I) section, law_mu_i.png; return the paths written."""
    from hybridgran.io.figures import pyplot, save_png

    plt = pyplot()
    out_dir = Path(out_dir)
    grid = coefficient_grid(law, n_strain=60, n_density=40)
    fig, axes = plt.subplots(len(grid), 2, figsize=(10, 3.6 * len(grid)), squeeze=False)
    for row, (branch, table) in enumerate(grid.items()):
        panels = (("A1_Pa", "normal_strain", "normal strain $e_n$"), ("A4", "shear_strain", "shear strain $e_s$"))
        for col, (name, strain, label) in enumerate(panels):
            ax = axes[row, col]
            mesh = ax.pcolormesh(table[strain], table["bulk_density_kgm3"], table[name].T, shading="gouraud")
            ax.set_xscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel("bulk density (kg/m$^3$)")
            unit = "Pa" if name.endswith("_Pa") else "-"
            ax.set_title(f"{name.split('_')[0]} ({unit}), {branch}", fontsize=10)
            fig.colorbar(mesh, ax=ax, label=f"{name.split('_')[0]} ({unit})")
    fig.tight_layout()
    paths = [save_png(fig, out_dir / "law_A_surfaces.png")]
    if law.mu_i:
        paths.append(_plot_mu_i(plt, law.mu_i, out_dir / "law_mu_i.png"))
    return paths


def _plot_mu_i(plt, mu_i, path):
    from hybridgran.io.figures import save_png

    points = mu_i.get("points") or {}
    inertial = np.asarray(points.get("inertial_number", []), float)
    lo = min(inertial.min() / 2, 0.1 * mu_i["I0"]) if inertial.size else 1e-3 * mu_i["I0"]
    hi = max(inertial.max() * 2, 10 * mu_i["I0"]) if inertial.size else 10 * mu_i["I0"]
    curve = np.geomspace(lo, hi, 200)
    fig, (ax_mu, ax_phi) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax_mu.plot(curve, mu_of_inertial(mu_i, curve), "k-", label="fitted mu(I)")
    ax_phi.plot(curve, phi_of_inertial(mu_i, curve), "k-", label="fitted phi(I)")
    if inertial.size:
        ax_mu.plot(inertial, points["mu"], "o", ms=4, label="DEM points")
        if points.get("packing_fraction"):
            ax_phi.plot(inertial, points["packing_fraction"], "o", ms=4, label="DEM points")
    for ax, label in ((ax_mu, "friction coefficient mu"), (ax_phi, "packing fraction phi")):
        ax.set_xscale("log")
        ax.set_xlabel("inertial number I")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)
