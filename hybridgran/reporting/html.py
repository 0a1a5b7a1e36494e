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
import json
import math
from pathlib import Path

import numpy as np

from hybridgran import __version__
from hybridgran.column.experiments import (
    BALMFORTH_KERSWELL_2005,
    LAJEUNESSE_2005_RUNOUT,
    LUBE_2005_FINAL_HEIGHT,
    LUBE_2005_RUNOUT,
    PAPER_ANGLE_OF_REPOSE_DEG,
    PAPER_ANGLE_SOURCE,
)
from hybridgran.errors import InputError
from hybridgran.io.files import atomic_path, write_json
from hybridgran.io.runfiles import RunFiles
from hybridgran.io.runfolder import SUMMARY_SCHEMA, CollapseRun, is_png, load_run
from hybridgran.reporting.compare import (
    RUN_TO_RUN_SPREAD,
    common_profile_times,
    engine_disagreements,
    experiment_comparison,
    pairwise_differences,
    report_warnings,
)
from hybridgran.reporting.figures import plot_profiles, plot_scalings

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


# what a report writes (the law figures only with a calibration)
REPORT_FILES = ("profiles.png", "scalings.png", "report.json", "report.html", "law_A_surfaces.png", "law_mu_i.png")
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


def _disagreement_html(disagreements):
    if not disagreements:
        return ""
    sph, dem = RUN_TO_RUN_SPREAD["sph"], RUN_TO_RUN_SPREAD["dem"]
    return (
        "<h3>Where the engines disagree</h3><ul>"
        + "".join(f"<li>{_e(d['text'])}</li>" for d in disagreements)
        + "</ul><p>Run-to-run spread: the range of one engine's measure over starts that differ only by "
        f"round-off or the seed (SPH: runout {100 * sph['runout_norm'][1]:g} % of L∞, angle "
        f"{sph['angle_of_repose_deg'][1]:g}°; DEM: runout {dem['runout_norm'][1]:g} L0, angle "
        f"{dem['angle_of_repose_deg'][1]:g}°; docs/measurements.md and tests/test_crosscheck.py); "
        "two runs differ beyond it when their difference exceeds the mean of their ranges.</p>"
    )


def _calibration_html(calibration):
    """The calibration section: the law's A-surfaces, the stress history against it, mu(I), residuals."""
    if calibration is None:
        return ""
    residuals = [
        (branch, part, _fmt(r["rms_Pa"]), _fmt(r["relative_rms"]), _fmt(r["n_states"]))
        for branch, parts in (calibration["law"].data.get("fit_residuals") or {}).items()
        for part, r in parts.items()
    ]
    figures = "".join(
        f'<figure><img src="{_data_uri(path)}" alt="{_e(path.name)}"><figcaption>{_e(caption)}</figcaption></figure>'
        for path, caption in calibration["figures"]
    )
    return (
        '<section id="calibration"><h2>Calibration</h2>'
        f"<p>The law the SPH ran with: {_e(calibration['source'])}.</p>"
        + figures
        + "<p>Fit residuals (RMS of the stress misfit, and relative to the data's RMS):</p>"
        + _table(("branch", "stresses", "RMS (Pa)", "relative", "states"), residuals)
        + "</section>"
    )


def render_html(runs, panels, differences, comparisons, warnings, figures, disagreements=(), calibration=None):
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
    parts.append(_calibration_html(calibration))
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
        "20 % ≤ h ≤ 80 % of the final height.</p>" + _disagreement_html(disagreements) + "</section>"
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
    parts.append(
        '<section id="provenance"><h2>Provenance</h2><details><summary>Every run\'s recorded inputs and versions '
        "(click to open)</summary>" + _provenance_table(runs) + "</details></section>"
    )
    parts.append("</body></html>")
    return "\n".join(parts)


# ---------------------------------------------------------------- front door


def load_calibration(path, out_dir):
    """A calibration folder (``hybridgran calibrate``'s: law.json, fig2_stress_history.png) or a law
    JSON as the report shows it: {law, source, figures: [(png, caption)]}; the A-surfaces and mu(I)
    figures are drawn into ``out_dir`` (:func:`hybridgran.constitutive.lawtools.plot_law`)."""
    from hybridgran.constitutive.lawfile import Law
    from hybridgran.constitutive.lawtools import plot_law

    path = Path(path)
    law = Law.load(path / "law.json" if path.is_dir() else path)
    captions = {
        "law_A_surfaces.png": "A1 over scalar normal strain and bulk density, A4 over scalar shear strain and "
        "bulk density, each branch, over the law's valid range (the paper's Fig. 1)",
        "law_mu_i.png": "mu(I) and phi(I): the DEM points and the fitted curves",
    }
    figures = [(Path(p), captions[Path(p).name]) for p in plot_law(law, out_dir)]
    history = path / "fig2_stress_history.png" if path.is_dir() else None
    if history is not None and is_png(history):
        figures.insert(1, (history, "the DEM stresses against the law along compression, loading and unloading"))
    return {"law": law, "source": str(law.path), "figures": figures}


def build_report(run_dirs, out_dir, calibration=None):
    """Read every run directory (and the calibration folder or law file, when given), write the figures,
    report.json and report.html; return report.html's path. ``out_dir`` may hold an earlier report
    (replaced), not a run's outputs or files no report wrote."""
    run_dirs = [Path(d) for d in run_dirs]
    if not run_dirs:
        raise InputError("report needs at least one run directory")
    files = RunFiles.take(out_dir, "report", REPORT_FILES, overwrite=True, legacy=_earlier_report)
    runs = _unique_labels([load_run(d) for d in run_dirs])
    panels = common_profile_times(runs)
    differences = pairwise_differences(runs)
    comparisons = [experiment_comparison(r) for r in runs]
    disagreements = engine_disagreements(runs, comparisons)
    if calibration is not None:
        for name in ("law_A_surfaces.png", "law_mu_i.png"):
            files.claim(name)
        calibration = load_calibration(calibration, files.path)
    warnings = report_warnings(runs)
    figures = {
        "profiles": plot_profiles(runs, panels, files.claim("profiles.png")),
        "scalings": plot_scalings(runs, comparisons, files.claim("scalings.png")),
    }
    write_json(
        files.claim("report.json"),
        {
            "runs": [{"label": r.label, "path": str(r.path), "engine": r.engine} for r in runs],
            "profile_panels": [{"title": t, "times_s": ts} for t, ts in panels],
            "profile_differences": differences,
            "experiments": comparisons,
            "engine_disagreements": disagreements,
            "calibration": None if calibration is None else calibration["source"],
            "warnings": warnings,
            "paper_angle_of_repose_deg": PAPER_ANGLE_OF_REPOSE_DEG,
        },
    )
    path = files.claim("report.html")
    with atomic_path(path) as tmp:
        text = render_html(runs, panels, differences, comparisons, warnings, figures, disagreements, calibration)
        tmp.write_text(text, encoding="utf-8")
    return path


def _earlier_report(path):
    """Whether ``path`` holds a report made before run manifests (its report.json has profile panels)."""
    try:
        return "profile_panels" in json.loads((path / "report.json").read_text())
    except (OSError, ValueError, TypeError):
        return False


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
