"""The bench's convergence studies: SPH at each (spacing, dt factor), the LAMMPS collapse at each
(grain diameter, dt factor) and the shear cell at other particle counts and Vs; errors against the
most accurate run of each study, and the SPH's against a DEM reference when one is given."""

import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

from hybridgran.bench.context import fill_errors, make_row, skipped
from hybridgran.bench.runs import (
    ERROR_KEYS,
    REPEAT_DISORDER,
    REPEAT_STUDY,
    RunResult,
    collect_result,
    deposit_errors,
    finished_case,
    largest_errors,
    observed_order,
    perturbed,
    record_case,
)
from hybridgran.io.files import read_json


def sph_convergence(ctx):
    """SPH at every (spacing, dt factor); errors vs the finest spacing at the smallest factor."""
    from hybridgran.bench.runs import run_collapse_case

    s = ctx.suite
    results = {}
    for dt in s.dt_factors:
        for dx in s.spacings:
            label = f"sph_dx{dx * 1e3:.3g}mm_dt{dt:g}"
            ctx.say(f"SPH {label}")
            settings = {**s.sph_settings, "sph.spacing_m": dx, "sph.dt_factor": dt}
            results[(dx, dt)] = run_collapse_case(
                label, s.scene, settings, ctx.work / label, timeout_s=s.case_timeout_s, resume=ctx.resume
            )
    ref_key = (min(s.spacings), min(s.dt_factors))
    ref = results[ref_key]
    dem = load_reference(ctx.dem_reference) if ctx.dem_reference else None
    rows = []
    for (dx, dt), res in results.items():
        row = make_row(
            "sph",
            "convergence",
            res,
            dx,
            "m (particle spacing)",
            dt,
            is_default=(math.isclose(dx, s.default_spacing) and math.isclose(dt, s.default_dt_factor)),
            is_reference=(dx, dt) == ref_key,
        )
        fill_errors(row, *deposit_errors(res, ref))
        if (dx, dt) == ref_key:
            for key in ERROR_KEYS:
                row[key] = 0.0
        _dem_errors(row, res, dem, ctx.dem_reference)
        rows.append(row)
    ctx.rows += rows
    orders = convergence_orders(rows, s.dt_factors, min(s.dt_factors))
    spread = reference_spread(
        ctx, ref, {**s.sph_settings, "sph.spacing_m": ref_key[0], "sph.dt_factor": ref_key[1]}, ref_key
    )
    return {
        "reference": ref.label,
        "reference_status": ref.status,
        "observed_order": orders,
        **spread,
        "dem_reference": str(ctx.dem_reference) if ctx.dem_reference else None,
        "dem_reference_status": (dem.status if dem else "not given (--dem-reference DIR)"),
    }


def reference_spread(ctx, ref, settings, ref_key):
    """Run the reference ``reference_repeats`` times from perturbed starts (seeds 1, 2, ...); rows of
    study :data:`REPEAT_STUDY` with their errors against the reference, and the largest of each
    error as ``reference_spread`` (round-off chaos: the floor under the study's errors)."""
    from hybridgran.bench.runs import run_collapse_case

    s = ctx.suite
    rows = []
    for seed in range(1, s.reference_repeats + 1):
        label = f"{ref.label}_repeat{seed}"
        ctx.say(f"SPH {label} (reference from a start perturbed by {REPEAT_DISORDER:g} spacings)")
        res = run_collapse_case(
            label, s.scene, perturbed(settings, seed), ctx.work / label, timeout_s=s.case_timeout_s, resume=ctx.resume
        )
        row = make_row("sph", REPEAT_STUDY, res, ref_key[0], "m (particle spacing)", ref_key[1], seed=seed)
        fill_errors(row, *deposit_errors(res, ref))
        _dem_errors(row, res, None, None)
        rows.append(row)
    ctx.rows += rows
    spread = largest_errors([{k: r[k] for k in ERROR_KEYS} for r in rows])
    ctx.reference_spread = spread
    return {
        "reference_repeats": len(rows),
        "reference_repeat_disorder": REPEAT_DISORDER,
        "reference_spread": spread if rows else None,
    }


def convergence_orders(rows, dt_factors, ref_dt):
    """Observed order of each error measure, per dt factor series (the reference's series excludes it)."""
    out = {}
    for dt in dt_factors:
        series = sorted(
            (r for r in rows if r["dt_factor"] == dt and not r["is_reference"]), key=lambda r: -r["resolution"]
        )
        for key in ERROR_KEYS:
            p, n, why = observed_order([r["resolution"] for r in series], [r[key] for r in series])
            out.setdefault(f"dt_factor={dt:g}", {})[key] = {"order": p, "n_points": n, "reason": why or None}
    return out


def load_reference(folder):
    """A finished collapse output folder (summary.json + profiles.csv) as a :class:`RunResult`."""
    folder = Path(folder)
    if not (folder / "summary.json").is_file():
        return RunResult(str(folder), folder, "failed", 0.0, message=f"{folder}/summary.json missing")
    return collect_result(str(folder), folder, 0, 0.0, "")


def _dem_errors(row, res, dem, where):
    keys = [k + "_dem" for k in ERROR_KEYS]
    if dem is None:
        for key in keys:
            row[key] = None
        row.setdefault("error_reasons", {}).update({k: "no DEM reference (--dem-reference DIR)" for k in keys})
        return
    mismatch = _scene_mismatch(res, dem)
    if mismatch:
        for key in keys:
            row[key] = None
        row.setdefault("error_reasons", {}).update({k: mismatch for k in keys})
        return
    fill_errors(row, *deposit_errors(res, dem, suffix="_dem"))


def _scene_mismatch(run, ref):
    if not run.ok or not ref.ok:
        return ""
    for key in ("initial_width_m", "initial_height_m"):
        a, b = run.value(key), ref.value(key)
        if a and b and abs(a - b) > 0.1 * b:
            return f"DEM reference is another scene ({key} {b:.4g} m vs {a:.4g} m)"
    return ""


# ---- DEM convergence -------------------------------------------------------------------------------------
def dem_convergence(ctx):
    """LAMMPS collapse at each (grain diameter, dt factor); errors vs the finest grains at the default factor."""
    from hybridgran import engines
    from hybridgran.bench.runs import run_collapse_case

    s = ctx.suite
    if not s.dem_grid:
        return skipped("not in this suite")
    if not engines.get("lammps").available():
        return skipped("LAMMPS (lmp launcher) not installed")
    results = {}
    for d, dt in s.dem_grid:
        label = f"dem_d{d * 1e3:.3g}mm_dt{dt:g}"
        ctx.say(f"DEM {label}")
        settings = {**s.dem_settings, "dem.grain_diameter_m": d, "dem.dt_factor": dt}
        results[(d, dt)] = run_collapse_case(
            label, s.scene, settings, ctx.work / label, engine="lammps", timeout_s=s.case_timeout_s, resume=ctx.resume
        )
    finest = min(d for d, _ in s.dem_grid)
    ref_dt = (
        s.dem_default[1] if (finest, s.dem_default[1]) in results else min(dt for d, dt in s.dem_grid if d == finest)
    )
    ref_key = (finest, ref_dt)
    ref = results[ref_key]
    rows = []
    for (d, dt), res in results.items():
        row = make_row(
            "dem",
            "convergence",
            res,
            d,
            "m (grain diameter)",
            dt,
            is_default=(d, dt) == tuple(s.dem_default),
            is_reference=(d, dt) == ref_key,
            grain_diameter_m=res.value("grain_diameter_m") or d,
        )
        fill_errors(row, *deposit_errors(res, ref))
        if (d, dt) == ref_key:
            for key in ERROR_KEYS:
                row[key] = 0.0
        row.setdefault("error_reasons", {}).update(
            {k + "_dem": "a DEM run: its errors are against the finest DEM run (err_*)" for k in ERROR_KEYS}
        )
        rows.append(row)
    ctx.rows += rows
    series_dt = [dt for dt in {dt for _, dt in s.dem_grid}]
    orders = {}
    for dt in series_dt:
        series = sorted(
            (r for r in rows if r["dt_factor"] == dt and not r["is_reference"]), key=lambda r: -r["resolution"]
        )
        for key in ERROR_KEYS:
            p, n, why = observed_order([r["resolution"] for r in series], [r[key] for r in series])
            orders.setdefault(f"dt_factor={dt:g}", {})[key] = {"order": p, "n_points": n, "reason": why or None}
    if ctx.dem_reference is None and ref.ok:
        ctx.dem_reference_run = ref
    return {"reference": ref.label, "reference_status": ref.status, "observed_order": orders, "engine": "lammps"}


# ---- shear cell -----------------------------------------------------------------------------------
# the convergence study's cell: one packing sheared at one normal stress (the paper's 500 Pa reference)
SHEAR_STUDY = {
    "normal_stresses_Pa": (500.0,),
    "heldout_stress_Pa": None,
    "packings": ("settled",),
    "paths": ("shear",),
    "steady_inertial_numbers": (),
}
PAPER_VS_MPS = 1e-3  # the paper's Vs


def shear_convergence(ctx):
    """The shear cell at other particle counts and Vs (one packing, 'settled', per run): the change of
    the fitted A's and of the steady tau/P against the most accurate run of the same study: for the Vs
    study (the paper preset's grain count) the slowest Vs, for the particle-count study (the fastest
    Vs of the grid) the most grains. Also the Python overhead of each calibration over its LAMMPS time."""
    from hybridgran import engines
    from hybridgran.dem.calibration import calibrate
    from hybridgran.dem.shearcell import PRESETS

    s = ctx.suite
    if not s.shear_grid:
        return skipped("not in this suite")
    if not engines.get("lammps").available():
        return skipped("LAMMPS (lmp launcher) not installed")
    runs, reused = {}, set()
    for grid_point in s.shear_grid:
        overrides = {**SHEAR_STUDY, **grid_point}
        cfg = replace(PRESETS["paper"], **overrides)
        label = f"shear_n{cfg.natoms}_vs{cfg.velocity_mps * 1e3:g}mmps"
        command = ["calibrate", "paper", "settled", json.dumps(grid_point, sort_keys=True)]
        done = finished_case(ctx.work / label, command) if ctx.resume else None
        if done is not None and (ctx.work / label / "law.json").is_file():
            ctx.say(f"shear cell {label}: finished by an earlier bench (--resume)")
            runs[label] = (cfg, read_json(ctx.work / label / "summary.json"), done["wall_time_s"], "")
            reused.add(label)
            continue
        ctx.say(f"shear cell {label}")
        start = time.perf_counter()
        try:
            summary = calibrate(
                "paper",
                ("settled",),
                ctx.work / label,
                jobs=1,
                nprocs=min(2, os.cpu_count() or 1),
                progress=False,
                overrides=overrides,
            )
            runs[label] = (cfg, summary, time.perf_counter() - start, "")
            record_case(ctx.work / label, command, 0, runs[label][2])
        except Exception as exc:  # noqa: BLE001 - one failed calibration is a row, not the end of the bench
            runs[label] = (cfg, None, time.perf_counter() - start, f"{type(exc).__name__}: {exc}")
    n_paper = PRESETS["paper"].natoms
    v_fast = max(cfg.velocity_mps for cfg, *_ in runs.values())
    studies = {
        "Vs": ({k: v for k, v in runs.items() if v[0].natoms == n_paper}, lambda cfg: cfg.velocity_mps, min),
        "particle count": ({k: v for k, v in runs.items() if v[0].velocity_mps == v_fast}, lambda cfg: cfg.natoms, max),
    }
    rows, refs = [], {}
    for study, (members, key, pick) in studies.items():
        if len(members) < 2:
            continue
        ref_label = pick(members, key=lambda k: key(members[k][0]))
        refs[study] = ref_label
        ref_summary = members[ref_label][1]
        for label, (cfg, summary, wall, why) in members.items():
            res = RunResult(
                label, ctx.work / label, "ok" if summary else "failed", wall, message=why, resumed=label in reused
            )
            row = make_row(
                "shearcell",
                f"shear cell {study}",
                res,
                key(cfg),
                "m/s (Vs)" if study == "Vs" else "grains",
                cfg.dt_factor,
                is_default=label == f"shear_n{n_paper}_vs{PAPER_VS_MPS * 1e3:g}mmps",
                is_reference=label == ref_label,
                velocity_mps=cfg.velocity_mps,
                n_particles=cfg.natoms,
            )
            not_collapse = "a shear cell has no deposit"
            row["error_reasons"] = {k: not_collapse for k in ERROR_KEYS + tuple(k + "_dem" for k in ERROR_KEYS)}
            if summary:
                row["lammps_time_s"] = summary.get("lammps_time_s")
                row["python_overhead_rel"] = (
                    (summary["wall_time_s"] - summary["lammps_time_s"]) / summary["lammps_time_s"]
                    if summary.get("lammps_time_s")
                    else None
                )
            if summary and ref_summary:
                row.update(law_change(ctx.work / ref_label / "law.json", ctx.work / label / "law.json"))
                tp = _tau_over_p(summary)
                tp_ref = _tau_over_p(ref_summary)
                row["tau_over_p"] = tp
                row["err_tau_over_p_rel"] = abs(tp - tp_ref) / abs(tp_ref) if tp_ref else None
            else:
                row["err_tau_over_p_rel"] = None
                row["error_reasons"]["err_tau_over_p_rel"] = why or "reference failed"
            rows.append(row)
    ctx.rows += rows
    return {
        "references": refs,
        "packing": "settled",
        "preset": "paper, with the overrides of each row",
        "runs": {
            k: {
                "natoms": v[0].natoms,
                "velocity_mps": v[0].velocity_mps,
                "wall_time_s": v[2],
                "status": "ok" if v[1] else "failed",
                "reason": v[3] or None,
            }
            for k, v in runs.items()
        },
    }


def _tau_over_p(summary):
    (case,) = (v for k, v in summary["cases"].items() if k.startswith("shear_"))
    return case["late_loading_tau_over_P"]


def law_change(ref_path, path, n=40):
    """Median relative change of A1..A6 (loading branch) between two laws over the reference law's valid
    strain range (log-spaced) at the middle of its valid density range: {'err_A1_rel': ..., ...}."""
    import numpy as np

    from hybridgran.constitutive.lawfile import Law

    ref, law = Law.load(ref_path), Law.load(path)
    valid = ref.data["valid_range"]
    e_n = np.geomspace(*valid["normal_strain"], n)
    e_s = np.geomspace(*valid["shear_strain"], n)
    rho = np.full(n, float(np.mean(valid["bulk_density_kgm3"])))
    a_ref, a = ref.coefficients(e_n, e_s, rho), law.coefficients(e_n, e_s, rho)
    out = {}
    for k in range(6):
        scale = np.abs(a_ref[:, k])
        good = scale > 1e-12 * max(1.0, float(scale.max()))
        out[f"err_A{k + 1}_rel"] = (
            float(np.median(np.abs(a[good, k] - a_ref[good, k]) / scale[good])) if good.any() else None
        )
    return out
