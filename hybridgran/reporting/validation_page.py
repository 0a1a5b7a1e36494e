"""``validation.html``: the page of :func:`hybridgran.validation.validate`: profiles at the compared
times, packing maps side by side, the table of every run against the DEM reference, the cost ratio,
the full-resolution estimate and every constant that comes from neither the DEM nor the paper. Built
from the report's pieces (:mod:`hybridgran.reporting.html`, :mod:`hybridgran.reporting.figures`)."""

from pathlib import Path

from hybridgran import __version__
from hybridgran.io.files import atomic_path
from hybridgran.reporting.figures import plot_profiles
from hybridgran.reporting.html import _CSS, _data_uri, _e, _fmt, _packing_html, _table


def _panels(runs, times):
    """Panels at each of ``times`` and at rest: each run's output time nearest the target (its last
    time when it came to rest earlier)."""
    panels = []
    for t in times:
        actual = [float(r.times[-1]) if t >= r.times[-1] else float(r.times[abs(r.times - t).argmin()]) for r in runs]
        panels.append((f"t ≈ {t:g} s", actual))
    panels.append(("at rest (final)", [float(r.times[-1]) for r in runs]))
    return panels


def _profiles_html(result, runs, folder):
    parts = []
    for scene, ref in result["references"].items():
        members = [r for r in runs if r.summary["scene"] == scene]
        finest = str(ref["profiles_from"]["dir"])
        members.sort(key=lambda r: (str(r.path) != finest, r.engine != "sph"))
        png = plot_profiles(
            members, _panels(members, result["profile_times_s"]), Path(folder) / f"profiles_{scene}.png"
        )
        parts.append(f"<h3>{_e(scene)}</h3><img src='{_data_uri(png)}' alt='profiles {_e(scene)}'>")
    return "".join(parts)


def _rows_html(rows):
    header = (
        "engine",
        "scene",
        "law form",
        "d (mm)",
        "spacing (mm)",
        "particles",
        "wall (s)",
        "L∞ (mm)",
        "H∞ (mm)",
        "angle (°)",
        "ΔL/L",
        "Δangle (°)",
        "L2 0.01 s",
        "L2 0.05 s",
        "L2 0.1 s",
        "L2 final",
        "stopped",
    )
    body = [
        (
            r["engine"],
            r["scene"],
            r["law_form"] or "—",
            _fmt(r["grain_diameter_m"], 1e3),
            _fmt(r["spacing_m"], 1e3),
            _fmt(r["n_particles"]),
            _fmt(r["wall_time_s"]),
            _fmt(r["runout_m"], 1e3),
            _fmt(r["final_height_m"], 1e3),
            _fmt(r["angle_of_repose_deg"]),
            _fmt(r["err_runout_rel"], digits=2),
            _fmt(r["err_angle_deg"], digits=2),
            *(
                _fmt(r[k], digits=2)
                for k in ("err_profile_l2_t0.01", "err_profile_l2_t0.05", "err_profile_l2_t0.1", "err_profile_l2_final")
            ),
            (r.get("diagnosis") or "")[:160],
        )
        for r in rows
    ]
    return _table(header, body)


def _reference_html(ref):
    scale = {"runout_m": 1e3, "final_height_m": 1e3, "angle_of_repose_deg": 1.0}
    rows = [(k, _fmt(ref[k], s), _fmt(ref["uncertainty"][k], s), ref["method"][k]) for k, s in scale.items()]
    x = ref["experiments"]
    versus = (
        f"<p>Against experiment (a = {_fmt(x['aspect_ratio'])}): (L∞ − L0)/L0 = {_fmt(x['runout_norm'])} "
        f"(Lube et al. 2005: {_fmt(x['runout_norm_lube2005'])}; Lajeunesse et al. 2005, unconfirmed: "
        f"{_fmt(x['runout_norm_lajeunesse2005'])}), H∞/L0 = {_fmt(x['final_height_norm'])} (Lube 2005: "
        f"{_fmt(x['final_height_norm_lube2005'])}), angle − the paper's 25° = "
        f"{_fmt(x['angle_minus_paper_deg'], digits=2)}°.</p>"
    )
    return versus + (
        f"<p>{_e(ref['scene'])}: finest DEM {_fmt(ref['finest_grain_diameter_m'], 1e3)} mm grains; target "
        f"{_fmt(ref['target_grain_diameter_m'], 1e3)} mm (channel/grain {_fmt(ref['channel_to_grain_ratio'])}); "
        "profiles from the finest run. Lengths in mm.</p>" + _table(("measure", "value", "uncertainty", "how"), rows)
    )


def _cost_html(cost, full):
    parts = []
    if cost:
        parts.append(
            f"<p><b>DEM / SPH time to rest: {_fmt(cost['ratio'])} ×</b> ({_e(cost['scene'])}; DEM "
            f"{_fmt(cost['dem_grain_diameter_m'], 1e3)} mm grains, {_fmt(cost['dem_n_particles'])} grains, "
            f"{_fmt(cost['dem_wall_time_s'])} s; SPH form {_e(cost['law_form'])}, {_fmt(cost['sph_wall_time_s'])} s). "
            f"{_e(cost['definition'])}.</p>"
            + _table(
                ("run", "ΔL/L", "Δangle (°)", "L2 final (H0)"),
                [
                    (name, *(_fmt(e[k], digits=2) for k in ("err_runout_rel", "err_angle_deg", "err_profile_l2_final")))
                    for name, e in (("DEM at that size", cost["dem_errors"]), ("SPH", cost["sph_errors"]))
                ],
            )
        )
    if full:
        hours = ", ".join(f"{_fmt(h)} h on {n} cores" for n, h in full["wall_hours"].items())
        parts.append(
            f"<p>Full resolution ({_fmt(full['grain_diameter_m'] * 1e6)} µm grains, {_e(full['scene'])}): about "
            f"{_fmt(full['grains'])} grains and {_fmt(full['steps'])} steps: "
            f"<b>{_fmt(full['core_hours'])} core-hours</b> "
            f"({hours}), from {_fmt(full['core_s_per_grain_step'])} core-s per grain-step measured here (range "
            f"{_fmt(full['core_s_per_grain_step_range'][0])}–{_fmt(full['core_s_per_grain_step_range'][1])} over "
            f"the series). {_e(full['assumptions'])}</p>"
        )
    return "".join(parts)


def _targets_html(targets):
    lines = [
        f"<li>{_e(t['scene'])}, {_e(t['law_form'])}: meets {_e(', '.join(t['met']) or 'none')}; misses "
        f"{_e(', '.join(t['missed']) or 'none')}</li>"
        for t in targets
    ]
    return "<ul>" + "".join(lines) + "</ul>"


def _pending_html(pending):
    if not pending:
        return ""
    return f"<p><b>Partial</b>: {len(pending)} case(s) still to run ({_e(', '.join(pending))}).</p>"


def write_page(path, result, runs):
    """Write validation.html for ``result`` (the validation dict) and its runs (CollapseRun, case order)."""
    path = Path(path)
    constants = [(c["name"], str(c["value"]), c["source"]) for c in result["stated_constants"]]
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>hybridgran validation</title><style>{_CSS}</style>"
        f"</head><body><h1>Validation: SPH law forms against the DEM ({_e(result['preset'])})</h1>",
        f"<p>hybridgran {_e(__version__)}; law forms {_e(', '.join(result['law_forms']))}; cases run by "
        f"{_e(result['scheduler'])}.{' ' + _e(result['timing_note']) if result['timing_note'] else ''}</p>",
        _pending_html(result.get("pending") or []),
        "<section id='reference'><h2>DEM reference</h2>"
        + "".join(_reference_html(ref) for ref in result["references"].values())
        + "</section>",
        "<section id='profiles'><h2>Free-surface profiles</h2><p>The reference's finest DEM run first; each "
        "panel shows each run's output time nearest the target.</p>"
        + _profiles_html(result, runs, path.parent)
        + "</section>",
        "<section id='packing-maps'><h2>Packing-fraction maps</h2>" + _packing_html(runs) + "</section>",
        "<section id='table'><h2>Every run against the reference</h2>"
        + _rows_html(result["rows"])
        + "<p>ΔL/L = (L∞ − L∞,ref)/L∞,ref; Δangle = angle − angle_ref; L2: the profile difference in units "
        "of the reference's H0 (hybridgran/reporting/compare.py).</p><p>Targets:</p>"
        + _targets_html(result["targets"])
        + "</section>",
        "<section id='cost'><h2>Cost</h2>"
        + _cost_html(result["cost_ratio"], result["full_resolution_cost"])
        + "</section>",
        "<section id='constants'><h2>Constants from neither the DEM nor the paper</h2>"
        + _table(("constant", "value", "source"), constants)
        + "</section></body></html>",
    ]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")
    return path
