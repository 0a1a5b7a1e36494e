"""Calibration figures: the paper's Fig. 1 (A1 and A4 against scalar strain and bulk density, with
the fitted surfaces) and Fig. 2 (DEM stress against the law's stress along the load/unload history);
:func:`render`, which draws a run's independent figures side by side."""

import multiprocessing
import os
from pathlib import Path

import numpy as np

from hybridgran.io.files import atomic_path

_JOBS = []  # the figure jobs of the current render(), inherited by its forked workers


def _run_job(k):
    return _JOBS[k]()


def render(jobs):
    """Call each of ``jobs`` (no-argument callables, each drawing and writing one figure and
    returning its path) and return their results in order.

    Matplotlib draws on one core, a figure about half a second, and a run's figures depend on
    nothing but the data they were given: several jobs run in forked worker processes, one per
    core, so the figures a run ends with cost the slowest of them rather than their sum. Serial
    where fork is unavailable or there is one core or one job."""
    global _JOBS
    jobs = list(jobs)
    workers = min(len(jobs), os.cpu_count() or 1)
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return [job() for job in jobs]
    _JOBS = jobs
    try:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            return pool.map(_run_job, range(len(jobs)), chunksize=1)
    finally:
        _JOBS = []


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path, dpi=110, tight=False):
    """Write ``fig`` to ``path`` as PNG atomically (no reader sees a half-written file), close it and
    return the path; ``tight`` crops the margins (one extra draw)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None, format="png")
    pyplot().close(fig)
    return Path(path)


def stacked_panels(n, data_aspect=None, width_in=7.0):
    """(fig, axes, colorbar axes): ``n`` map panels one above the other on a common x axis and a
    colour bar at the right, placed by hand (a constrained layout and a tight bounding box each cost a full extra
    draw: together they doubled the time to write a run's maps). ``data_aspect`` (x extent over z
    extent of equal-aspect maps) sizes the panels so that the maps fill the width."""
    plt = pyplot()
    axes_width_in = 0.76 * width_in
    panel_height_in = 1.6 if not data_aspect else min(3.0, max(0.9, axes_width_in / data_aspect + 0.45))
    height = 0.6 + panel_height_in * n
    fig, axes = plt.subplots(n, 1, figsize=(width_in, height), squeeze=False, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.84, bottom=0.45 / height, top=1 - 0.3 / height, hspace=0.5)
    # the bar and its label (ticks and a two-word label: ~0.1 of the width) inside the figure
    cax = fig.add_axes((0.865, 0.5 - 0.3 * min(1.0, 2.0 / n), 0.02, 0.6 * min(1.0, 2.0 / n)))
    return fig, axes[:, 0], cax


def plot_calibration(states, law, out_dir, mu_points=None):
    """Write fig1_coefficients.png, fig2_stress_history.png and (with mu_points) fig3_mu_i.png; return their paths."""
    out_dir = Path(out_dir)
    paths = [
        str(_fig1(states, law, out_dir / "fig1_coefficients.png")),
        str(_fig2(states, law, out_dir / "fig2_stress_history.png")),
    ]
    if mu_points is not None and law.mu_i is not None and len(mu_points["mu"]):
        paths.append(str(_fig3(mu_points, law.mu_i, out_dir / "fig3_mu_i.png")))
    return paths


def _fig1(states, law, path):
    plt = pyplot()
    strain = np.column_stack([states[c] for c in ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")])
    e_n = np.linalg.norm(strain[:, :3], axis=1)
    e_s = np.linalg.norm(strain[:, 3:], axis=1)
    rho = np.asarray(states["bulk_density_kgm3"])
    loading = np.asarray(states["branch"]) == "loading"
    fig = plt.figure(figsize=(12, 5))
    lo, hi = law.valid_density_range
    rho_grid = np.linspace(lo, hi, 20)
    for panel, (k, e, label, lim) in enumerate(
        (
            (0, e_n, "scalar normal strain $e_n$", law.data["valid_range"]["normal_strain"]),
            (3, e_s, "scalar shear strain $e_s$", law.data["valid_range"]["shear_strain"]),
        )
    ):
        ax = fig.add_subplot(1, 2, panel + 1, projection="3d")
        a = np.asarray(states[f"A{k + 1}"])
        sel = loading & np.isfinite(a) & (e > 0)
        ax.scatter(np.log10(e[sel]), rho[sel], a[sel], s=6, c="k", label="DEM states (solved)")
        eg = np.geomspace(lim[0], lim[1], 30)
        E, R = np.meshgrid(eg, rho_grid)
        coef = law.coefficients(
            E.ravel() if k < 2 else np.full(E.size, 1e-3), E.ravel() if k >= 2 else np.full(E.size, 1e-3), R.ravel()
        )[:, k].reshape(E.shape)
        ax.plot_surface(np.log10(E), R, coef, alpha=0.5, cmap="viridis")
        ax.set_xlabel(f"log10 {label}")
        ax.set_ylabel("bulk density (kg/m$^3$)")
        ax.set_zlabel(f"A{k + 1} ({'Pa' if k < 3 else '-'})", labelpad=14)  # clear of the tick labels
        finite = a[sel]
        if finite.size:
            span = np.percentile(np.abs(finite), 98)
            ax.set_zlim(-0.2 * span, 1.2 * max(span, np.nanmax(coef)))
        ax.set_title(f"A{k + 1}: DEM states and fitted law (loading)")
    fig.tight_layout()
    return save_png(fig, path)


def _law_stress(states, law):
    strain = np.column_stack([states[c] for c in ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")])
    sigma0 = np.column_stack([states[c] for c in ("s0xx_Pa", "s0yy_Pa", "s0zz_Pa", "s0xy_Pa", "s0yz_Pa", "s0zx_Pa")])
    rho = np.asarray(states["bulk_density_kgm3"])
    branch = np.asarray(states["branch"])
    pred = np.empty_like(strain)
    for name in ("loading", "unloading"):
        sel = branch == name
        if np.any(sel):
            pred[sel] = law.stress(strain[sel], rho[sel], name, sigma0[sel])
    return pred


def _fig2(states, law, path):
    """DEM stress (sigma - sigma0) against the law along each run, one panel per normal stress and load
    path (every packing in it; the first packing drawn solid), its relative RMS in the title."""
    from hybridgran.constitutive.fit import relative_rms

    plt = pyplot()
    stress = np.column_stack([states[c] for c in ("sxx_Pa", "syy_Pa", "szz_Pa", "sxy_Pa", "syz_Pa", "szx_Pa")])
    pred = _law_stress(states, law)
    sigmas = sorted(set(np.asarray(states["normal_stress_Pa"]).tolist()))
    case = np.asarray(states["case"]).astype(str)
    paths = ("shear", "lateral")
    fig, axes = plt.subplots(len(sigmas), 2, figsize=(11, 2.9 * len(sigmas)), squeeze=False)
    for r, sigma in enumerate(sigmas):
        for c, run_path in enumerate(paths):
            ax = axes[r, c]
            runs = sorted({k for k in case if k.startswith(f"{run_path}_{sigma:g}Pa_")})
            sel_all = np.isin(case, runs)
            for i, run in enumerate(runs):
                sel = case == run
                t = np.asarray(states["time_s"])[sel]
                for col, label, colour in (
                    (0, "$\\sigma_{xx}$", "C0"),
                    (2, "$\\sigma_{zz}$", "C2"),
                    (5, "$\\tau_{zx}$", "C3"),
                ):
                    style = dict(alpha=1.0 if i == 0 else 0.35, color=colour)
                    ax.plot(t, stress[sel, col], "o", ms=2, label=f"DEM {label}" if i == 0 else None, **style)
                    ax.plot(t, pred[sel, col], "-", lw=1, label=f"law {label}" if i == 0 else None, **style)
            held = bool(np.any(np.asarray(states["heldout"])[sel_all]))
            err_n = relative_rms(pred[sel_all, :3], stress[sel_all, :3]) if sel_all.any() else float("nan")
            err_s = relative_rms(pred[sel_all, 3:], stress[sel_all, 3:]) if sel_all.any() else float("nan")
            ax.set_title(
                f"{run_path}, $\\sigma_N$ = {sigma:g} Pa{' (held out)' if held else ''}: rel. RMS normal "
                f"{err_n:.2f}, shear {err_s:.2f}",
                fontsize=9,
            )
            ax.set_xlabel("time (s)")
            ax.set_ylabel("stress - $\\sigma_0$ (Pa)")
            if r == 0 and c == 0:
                ax.legend(ncol=3, fontsize=7)
    fig.suptitle(
        f"every packing ({', '.join(dict.fromkeys(np.asarray(states['packing']).tolist()))}; the first solid)",
        fontsize=9,
    )
    fig.tight_layout()
    return save_png(fig, path)


def _fig3(points, mu_i, path):
    """mu and packing against the inertial number: the steady DEM points by normal stress, the fitted mu(I)."""
    from hybridgran.constitutive.lawfile import mu_of_inertial, phi_of_inertial

    plt = pyplot()
    inertial = np.asarray(points["inertial_number"], float)
    grid = np.geomspace(min(inertial.min(), 1e-4), max(inertial.max(), 0.2), 100)
    fig, (ax_mu, ax_phi) = plt.subplots(1, 2, figsize=(10, 3.8))
    for k, sigma in enumerate(sorted(set(np.asarray(points["normal_stress_Pa"]).tolist()))):
        sel = np.asarray(points["normal_stress_Pa"]) == sigma
        ax_mu.plot(inertial[sel], np.asarray(points["mu"])[sel], "o", color=f"C{k}", label=f"DEM, {sigma:g} Pa")
        ax_phi.plot(inertial[sel], np.asarray(points["packing_fraction"])[sel], "o", color=f"C{k}")
    ax_mu.plot(
        grid,
        mu_of_inertial(mu_i, grid),
        "k-",
        label=(f"$\\mu_s$={mu_i['mu_s']:.3f}, $\\mu_2$={mu_i['mu_2']:.3f}, $I_0$={mu_i['I0']:.3g}"),
    )
    ax_phi.plot(
        grid, phi_of_inertial(mu_i, grid), "k-", label=f"$\\phi$ = {mu_i['phi_max']:.3f} - {mu_i['b_phi']:.3f} I"
    )
    for ax, label in ((ax_mu, "$\\mu = \\tau_{zx} / \\sigma_{zz}$"), (ax_phi, "packing fraction")):
        ax.set_xscale("log")
        ax.set_xlabel("inertial number I")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)
