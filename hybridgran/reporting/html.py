"""Comparison report of collapse runs (SPH, LAMMPS, LIGGGHTS): ``hybridgran report DIR ... --out OUT``.

Each run directory holds what every collapse engine writes (:mod:`hybridgran.io.runfolder`):
``summary.json`` (engine, scene, counts, times, initial column, deposit measures, provenance),
``profiles.csv`` (time_s, x_m, height_m: the free-surface profile at each output time) and PNG
packing-fraction maps (file names containing "packing"). The report puts the runs side by side:
profiles at common times, the deposit table, the L2 profile difference, the packing maps, the
published experiments and the paper's 25°, and each run's provenance. ``OUT/report.html`` is
self-contained (images as base64 data URIs); the figures and ``report.json`` (the numbers) lie
beside it.

Sidedness and L0 follow the shared writer (:mod:`hybridgran.column.output`): ``initial_width_m``
is L0, the column width (one-sided) or half-width (two-sided), and ``geometry.kind`` says
"one-sided", "two-sided" or "static". Without ``geometry``, a ``sides`` field or the scene name
("one-sided"/"two-sided") decides; failing all, one-sided is assumed and the report says so. A
summary ``aspect_ratio`` that disagrees with initial_height_m / initial_width_m is warned about
(a full width written where the half-width belongs).
"""

import base64
import html
import math
from pathlib import Path

import numpy as np

from hybridgran import __version__
from hybridgran.column.deposit import RUNOUT_HEIGHT_FRACTION
from hybridgran.column.experiments import (
    BALMFORTH_KERSWELL_2005,
    LAJEUNESSE_2005_RUNOUT,
    LUBE_2005_FINAL_HEIGHT,
    LUBE_2005_RUNOUT,
    PAPER_ANGLE_OF_REPOSE_DEG,
    PAPER_ANGLE_SOURCE,
    final_height_scaling,
    runout_scaling,
)
from hybridgran.errors import InputError
from hybridgran.io.figures import pyplot, save_png
from hybridgran.io.files import atomic_path, write_json
from hybridgran.io.runfolder import SUMMARY_SCHEMA, CollapseRun, is_png, load_run

N_PROFILE_TIMES = 4  # panels in the profile figure, the final profile included


# ---------------------------------------------------------------- the profile difference


def profile_difference(x_a, h_a, x_b, h_b, h0):
    """Relative L2 difference of two free-surface profiles over the deposit, normalised by H0.

        err = sqrt( mean_{x in G} (h_a(x) − h_b(x))² ) / H0

    G is the union of both profiles' x points, limited to the deposit: from the smallest x to the
    end of the longer contiguous deposit, i.e. the last point before a profile first falls below
    2 % of H0 scanning outward (the runout rule of ``hybridgran.column.deposit``; grains scattered beyond
    the front do not widen G). Each profile is linearly interpolated onto G; beyond its last point
    h = 0 (no material), before its first point h is held at its first value.

    x_a, h_a: (Ma,); x_b, h_b: (Mb,) in m (x from the wall or centre line). h0: initial column
    height, m. Returns err (dimensionless). A constant offset δ gives δ/H0.
    """
    h0 = float(h0)
    if not (h0 > 0 and math.isfinite(h0)):
        raise ValueError(f"h0 must be finite and > 0, got {h0}")
    xa, ha = _sorted_profile(x_a, h_a, "a")
    xb, hb = _sorted_profile(x_b, h_b, "b")
    x_end = max(_deposit_end(xa, ha, h0), _deposit_end(xb, hb, h0))
    grid = np.union1d(xa, xb)
    grid = grid[grid <= x_end]
    if grid.size == 0:
        grid = np.union1d(xa, xb)
    da = np.interp(grid, xa, ha, right=0.0)
    db = np.interp(grid, xb, hb, right=0.0)
    return float(np.sqrt(np.mean((da - db) ** 2)) / h0)


def _sorted_profile(x, h, name):
    x = np.asarray(x, dtype=float).ravel()
    h = np.asarray(h, dtype=float).ravel()
    if x.size == 0 or x.size != h.size:
        raise ValueError(f"profile {name}: x and h must be non-empty and of equal length (got {x.size} and {h.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h))):
        raise ValueError(f"profile {name}: x and h must be finite")
    order = np.argsort(x, kind="stable")
    return x[order], h[order]


def _deposit_end(x, h, h0):
    """x of the last point of the contiguous deposit: the point before the first one (scanning
    outward) with h < 2 % of H0; the last x if there is none, the first x if the first is low."""
    low = np.nonzero(h < RUNOUT_HEIGHT_FRACTION * h0)[0]
    if low.size == 0:
        return float(x[-1])
    return float(x[max(int(low[0]) - 1, 0)])


# ---------------------------------------------------------------- analysis


def common_profile_times(runs, n_times=N_PROFILE_TIMES):
    """Profile panels: up to ``n_times - 1`` target times common to all runs plus the final profile.

    Targets are spread over the first run's output times inside the span every run covers; each run
    then shows its nearest output time. Returns a list of (title, [actual time per run]).
    """
    lo = max(float(r.times[0]) for r in runs)
    hi = min(float(r.times[-1]) for r in runs)
    candidates = [t for t in runs[0].times if lo <= t <= hi]
    panels = []
    if candidates and n_times > 1:
        n = min(n_times - 1, len(candidates))
        picks = sorted(set(np.round(np.linspace(0, len(candidates) - 1, n)).astype(int)))
        for i in picks:
            target = float(candidates[i])
            actual = [float(r.times[np.argmin(np.abs(r.times - target))]) for r in runs]
            panels.append((f"t ≈ {target:.3g} s", actual))
    panels.append(("final profile", [float(r.times[-1]) for r in runs]))
    return panels


def pairwise_differences(runs):
    """err for every pair (i < j) of final profiles, normalised by H0 of run i (the reference)."""
    out = []
    for i, a in enumerate(runs):
        for j in range(i + 1, len(runs)):
            b = runs[j]
            (xa, ha), (xb, hb) = a.final_profile, b.final_profile
            out.append(
                {
                    "reference": a.label,
                    "other": b.label,
                    "H0_m": a.H0_m,
                    "error": profile_difference(xa, ha, xb, hb, a.H0_m),
                }
            )
    return out


def experiment_comparison(run):
    """a, measured (L∞−L0)/L0 and H∞/L0, and the Lube et al. (2005) fits at the run's a."""
    a = run.aspect_ratio
    runout_fit, _ = runout_scaling(a)
    height_fit, _ = final_height_scaling(a)
    runout = run.measure("runout_m")
    height = run.measure("final_height_m")
    return {
        "label": run.label,
        "two_sided": run.two_sided,
        "L0_m": run.L0_m,
        "H0_m": run.H0_m,
        "aspect_ratio": a,
        "runout_norm": (runout - run.L0_m) / run.L0_m,
        "runout_norm_lube2005": runout_fit,
        "runout_norm_lajeunesse2005": runout_scaling(a, "lajeunesse2005")[0],
        "final_height_norm": height / run.L0_m,
        "final_height_norm_lube2005": height_fit,
        "angle_of_repose_deg": run.measure("angle_of_repose_deg"),
        "angle_minus_paper_deg": run.measure("angle_of_repose_deg") - PAPER_ANGLE_OF_REPOSE_DEG,
    }


def report_warnings(runs):
    warnings = []
    sides = {r.two_sided for r in runs}
    if len(sides) > 1:
        names = ", ".join(f"{r.label} ({'two' if r.two_sided else 'one'}-sided)" for r in runs)
        warnings.append(
            "One-sided and two-sided runs are mixed: x is measured from the wall in one and "
            f"from the centre line in the other, so their profiles are not the same deposit "
            f"({names}). The profile differences between them are not a like-for-like "
            "comparison."
        )
    for r in runs:
        if r.sidedness_assumed:
            warnings.append(
                f"{r.label}: the summary does not say one- or two-sided (scene {r.summary['scene']!r}); "
                "assumed one-sided."
            )
        geometry = r.summary.get("geometry")
        if isinstance(geometry, dict) and geometry.get("kind") == "static":
            warnings.append(f"{r.label}: no wall was removed (a static bed), not a collapse.")
        a_written = r.summary.get("aspect_ratio")
        if isinstance(a_written, (int, float)) and not math.isclose(a_written, r.aspect_ratio, rel_tol=1e-3):
            warnings.append(
                f"{r.label}: summary aspect_ratio = {a_written:g} but initial_height_m / "
                f"initial_width_m = {r.aspect_ratio:g}; initial_width_m must be L0 (the half-width "
                "for a two-sided collapse)."
            )
        if not r.summary["at_rest"]:
            warnings.append(
                f"{r.label}: not at rest at t_end = {r.summary['t_end_s']:g} s; its final "
                "profile and deposit measures are those of a moving deposit."
            )
        if not r.packing_maps:
            warnings.append(f"{r.label}: no packing-fraction PNG (file name containing 'packing') in {r.path}.")
        for p in r.packing_maps:
            if not is_png(p):
                warnings.append(f"{p}: not a PNG file; left out of the packing maps.")
        for name in ("runout_m", "final_height_m", "angle_of_repose_deg"):
            if r.summary[name] is None:
                warnings.append(f"{r.label}: {name} is null (no value measured).")
    h0 = [r.H0_m for r in runs]
    if max(h0) > 1.05 * min(h0):
        warnings.append(
            "Initial column heights differ by more than 5 % "
            f"({', '.join(f'{r.label}: {1e3 * r.H0_m:.1f} mm' for r in runs)}); "
            "compare the normalised numbers."
        )
    return warnings


# ---------------------------------------------------------------- figures


def plot_profiles(runs, panels, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), sharey=True, squeeze=False)
    ref = runs[0]
    for ax, (title, times) in zip(axes[0], panels):
        ax.plot(
            [0, ref.L0_m * 1e3, ref.L0_m * 1e3],
            [ref.H0_m * 1e3, ref.H0_m * 1e3, 0],
            ":",
            color="0.5",
            label=f"initial column ({ref.label})",
        )
        for k, (run, t) in enumerate(zip(runs, times)):
            x, h = run.profiles[t]
            ax.plot(x * 1e3, h * 1e3, "-", color=f"C{k}", label=f"{run.label} (t = {t:.3g} s)")
        ax.set_title(title)
        ax.set_xlabel("x from wall / centre line (mm)")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("free-surface height h (mm)")
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.14, top=0.92, wspace=0.06)  # tight_layout is slow
    return save_png(fig, path)


def plot_scalings(runs, comparisons, path):
    plt = pyplot()
    a_runs = [c["aspect_ratio"] for c in comparisons]
    a = np.geomspace(min(0.2, 0.5 * min(a_runs)), max(5.0, 2.0 * max(a_runs)), 400)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, law, style in (
        (ax1, LUBE_2005_RUNOUT, "-"),
        (ax1, LAJEUNESSE_2005_RUNOUT, "--"),
        (ax2, LUBE_2005_FINAL_HEIGHT, "-"),
    ):
        label = law.short + ("" if law.confirmed else " (unconfirmed)")
        for k, branch in enumerate((a < law.a_break, a >= law.a_break)):  # the fits jump at a_break
            ax.plot(
                a[branch],
                law(a[branch]),
                style,
                color="k" if law.confirmed else "0.45",
                label=label if k == 0 else None,
            )
    for k, c in enumerate(comparisons):
        marker = "s" if c["two_sided"] else "o"
        ax1.plot(c["aspect_ratio"], c["runout_norm"], marker, color=f"C{k}", label=c["label"])
        ax2.plot(c["aspect_ratio"], c["final_height_norm"], marker, color=f"C{k}", label=c["label"])
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for ax, ylabel in ((ax1, "(L∞ − L0)/L0"), (ax2, "H∞/L0")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("a = H0/L0")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax1.set_title("runout")
    ax2.set_title("final height")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.13, top=0.92, wspace=0.25)
    return save_png(fig, path)


# ---------------------------------------------------------------- HTML


def _e(value):
    return html.escape(str(value))


def _fmt(value, scale=1.0, digits=3):
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)) and scale == 1.0:
        return f"{value:d}"
    value = float(value) * scale
    return "—" if not math.isfinite(value) else f"{value:.{digits}g}"


def _data_uri(path):
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _table(header, rows):
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _flatten(d, prefix=""):
    out = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        elif isinstance(value, list):
            out[name] = ", ".join(str(v) for v in value)
        else:
            out[name] = value
    return out


_DEPOSIT_HEADER = (
    "run",
    "sides",
    "runout L∞ (mm)",
    "final height H∞ (mm)",
    "angle of repose (°)",
    "at rest",
    "particles",
    "steps",
    "t_end (s)",
    "wall time (s)",
    "grain diameter (mm)",
)
_NOT_PROVENANCE = set(SUMMARY_SCHEMA) - {"engine", "scene", "n_particles"}


def _deposit_rows(runs):
    return [
        (
            r.label,
            "two-sided" if r.two_sided else "one-sided",
            _fmt(r.measure("runout_m"), 1e3),
            _fmt(r.measure("final_height_m"), 1e3),
            _fmt(r.measure("angle_of_repose_deg")),
            _fmt(r.summary["at_rest"]),
            _fmt(r.summary["n_particles"]),
            _fmt(r.summary["n_steps"]),
            _fmt(r.summary["t_end_s"]),
            _fmt(r.summary["wall_time_s"]),
            _fmt(r.summary.get("grain_diameter_m"), 1e3),
        )
        for r in runs
    ]


def _provenance_table(runs):
    flat = [_flatten({k: v for k, v in r.summary.items() if k not in _NOT_PROVENANCE}) for r in runs]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    rows = [
        (
            k,
            *[
                _fmt(f[k], digits=6) if isinstance(f.get(k), (int, float)) else (f.get(k) if k in f else "—")
                for f in flat
            ],
        )
        for k in keys
    ]
    rows.insert(0, ("directory", *[str(r.path) for r in runs]))
    return _table(("field", *[r.label for r in runs]), rows)


def _packing_html(runs):
    cols = []
    for r in runs:
        figs = "".join(
            f'<figure><img src="{_data_uri(p)}" alt="{_e(p.name)}"><figcaption>{_e(p.name)}</figcaption></figure>'
            for p in r.packing_maps
            if is_png(p)
        )
        cols.append(f'<div class="run-column"><h3>{_e(r.label)}</h3>{figs or "<p>no packing maps</p>"}</div>')
    return f'<div class="side-by-side">{"".join(cols)}</div>'


_CSS = """body{font-family:sans-serif;max-width:1300px;margin:auto;padding:1em;color:#222}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.25em .6em;text-align:left}
th{background:#eee}.warning{background:#fff3cd;border:1px solid #e0b800;padding:.5em 1em}
.side-by-side{display:flex;gap:1em;align-items:flex-start}.run-column{flex:1;min-width:0}
img{max-width:100%}figure{margin:.3em 0}figcaption{font-size:.8em;color:#555}code{background:#f4f4f4}"""


def render_html(runs, panels, differences, comparisons, warnings, figures):
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>hybridgran collapse report</title>"
        f"<style>{_CSS}</style></head><body><h1>Granular collapse: comparison of {len(runs)} run(s)</h1>",
        f"<p>hybridgran {_e(__version__)}. Runs: {_e(', '.join(r.label for r in runs))}.</p>",
    ]
    if warnings:
        parts.append(
            '<section id="warnings" class="warning"><h2>Warnings</h2><ul>'
            + "".join(f"<li>{_e(w)}</li>" for w in warnings)
            + "</ul></section>"
        )
    parts.append(
        '<section id="profiles"><h2>Free-surface profiles</h2>'
        "<p>Each panel overlays every run at the output time nearest a common target time; the "
        "legend gives each run's actual time. The last panel is each run's final profile. "
        "x from the fixed wall (one-sided) or the centre line (two-sided).</p>"
        f'<img src="{_data_uri(figures["profiles"])}" alt="profiles"></section>'
    )
    parts.append(
        '<section id="deposit-table"><h2>Deposit and run</h2>'
        + _table(_DEPOSIT_HEADER, _deposit_rows(runs))
        + "<p>Definitions (shared by all engines): runout = first x where h &lt; 2 % of H0 scanning "
        "outward; final height = max h at rest; angle = least-squares slope of the profile where "
        "20 % ≤ h ≤ 80 % of the final height.</p></section>"
    )
    diff_rows = [
        (d["reference"], d["other"], _fmt(1e3 * d["H0_m"]), _fmt(d["error"]), _fmt(100 * d["error"]))
        for d in differences
    ]
    parts.append(
        '<section id="profile-difference"><h2>Relative profile difference</h2>'
        "<p><code>err = sqrt(mean over G of (h_a(x) − h_b(x))²) / H0</code> on the final profiles, "
        "G being the union of both profiles' x points from the smallest x to the end of the longer "
        "contiguous deposit (the last point before h first falls below 2 % of H0, scanning outward; "
        "scattered grains beyond the front do not count); each profile is interpolated linearly onto "
        "G and is zero beyond its last point. H0 is the reference run's initial height.</p>"
        + (
            _table(("reference", "other", "H0 (mm)", "err", "err (%)"), diff_rows)
            if diff_rows
            else "<p>Only one run: no difference to compute.</p>"
        )
        + "</section>"
    )
    parts.append('<section id="packing-maps"><h2>Packing-fraction maps</h2>' + _packing_html(runs) + "</section>")
    exp_rows = [
        (
            c["label"],
            _fmt(1e3 * c["L0_m"]),
            _fmt(c["aspect_ratio"]),
            _fmt(c["runout_norm"]),
            _fmt(c["runout_norm_lube2005"]),
            _fmt(c["runout_norm_lajeunesse2005"]),
            _fmt(c["final_height_norm"]),
            _fmt(c["final_height_norm_lube2005"]),
            _fmt(c["angle_of_repose_deg"]),
            _fmt(c["angle_minus_paper_deg"], digits=2),
        )
        for c in comparisons
    ]
    bk = BALMFORTH_KERSWELL_2005
    refs = [
        LUBE_2005_RUNOUT.source,
        LUBE_2005_FINAL_HEIGHT.source,
        LAJEUNESSE_2005_RUNOUT.source,
        f"{bk['citation']}: runout exponent n = 0.9 ± 0.1 (wide channel), 0.65 ± 0.05 (narrow slot); "
        f"final height exponent m = 0.4 (wide), 0.5 (narrow); {bk['note']}",
        "Lajeunesse, Mangeney-Castelnau & Vilotte (2004) Phys. Fluids 16, 2371: axisymmetric spreading "
        "from a cylinder (R0 = radius); not comparable with a planar collapse, so not used.",
        PAPER_ANGLE_SOURCE,
    ]
    parts.append(
        '<section id="experiments"><h2>Experiments and the paper\'s 25°</h2>'
        f"<p>The paper's angle of repose: <b>{PAPER_ANGLE_OF_REPOSE_DEG:g}°</b> (computed and measured). "
        "a = H0/L0 with L0 the column width (one-sided) or half-width (two-sided); L∞ the runout "
        "from the wall or centre line.</p>"
        + _table(
            (
                "run",
                "L0 (mm)",
                "a",
                "(L∞−L0)/L0 measured",
                "Lube 2005",
                "Lajeunesse 2005*",
                "H∞/L0 measured",
                "Lube 2005" + ("" if LUBE_2005_FINAL_HEIGHT.confirmed else "*"),
                "angle (°)",
                "angle − 25°",
            ),
            exp_rows,
        )
        + f'<img src="{_data_uri(figures["scalings"])}" alt="scalings">'
        + "<p>References (* quoted via a secondary source, not confirmed against the paper):</p><ul>"
        + "".join(f"<li>{_e(s)}</li>" for s in refs)
        + "</ul></section>"
    )
    parts.append('<section id="provenance"><h2>Provenance</h2>' + _provenance_table(runs) + "</section>")
    parts.append("</body></html>")
    return "\n".join(parts)


# ---------------------------------------------------------------- front door


def build_report(run_dirs, out_dir):
    """Read every run directory, write the figures, report.json and report.html; return report.html's path."""
    run_dirs = [Path(d) for d in run_dirs]
    if not run_dirs:
        raise InputError("report needs at least one run directory")
    runs = _unique_labels([load_run(d) for d in run_dirs])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    panels = common_profile_times(runs)
    differences = pairwise_differences(runs)
    comparisons = [experiment_comparison(r) for r in runs]
    warnings = report_warnings(runs)
    figures = {
        "profiles": plot_profiles(runs, panels, out_dir / "profiles.png"),
        "scalings": plot_scalings(runs, comparisons, out_dir / "scalings.png"),
    }
    write_json(
        out_dir / "report.json",
        {
            "runs": [{"label": r.label, "path": str(r.path), "engine": r.engine} for r in runs],
            "profile_panels": [{"title": t, "times_s": ts} for t, ts in panels],
            "profile_differences": differences,
            "experiments": comparisons,
            "warnings": warnings,
            "paper_angle_of_repose_deg": PAPER_ANGLE_OF_REPOSE_DEG,
        },
    )
    path = out_dir / "report.html"
    with atomic_path(path) as tmp:
        tmp.write_text(render_html(runs, panels, differences, comparisons, warnings, figures), encoding="utf-8")
    return path


def _unique_labels(runs):
    seen = {}
    out = []
    for r in runs:
        n = seen.get(r.label, 0)
        seen[r.label] = n + 1
        out.append(
            r
            if n == 0
            else CollapseRun(
                r.path,
                f"{r.label} #{n + 1}",
                r.summary,
                r.profiles,
                r.packing_maps,
                r.two_sided,
                r.sidedness_assumed,
                r.L0_m,
            )
        )
    return out
