"""What each skip the solvers make buys, and what it costs in the answer.

A skip is measured as a pair of runs of the same scene, with and without it: ``speedup`` = wall time
without the skip over wall time with it, ``change`` = the errors of the run with the skip against the
run without it (the deposit measures of :mod:`hybridgran.bench_runs`). A skip whose change exceeds
the benchmark's tolerance (``hybridgran.bench.TOLERANCE``) on any measure is flagged
``changes_answer``: it is not a skip but an approximation, and says so in bench.json.

Skips that have no switch (structural ones, or ones not implemented) are listed with the reason; the
removed walls' dummy loops are measured directly as the step time with and without those dummies at
the moment of removal.
"""
import math
import time

from hybridgran.bench_runs import ERROR_KEYS, deposit_errors, run_collapse_case


def _pair(ctx, name, description, settings_with, settings_without, tolerance, engine="sph", timing="solver"):
    """Two runs; ``timing`` 'solver' compares the solvers' own wall times (physics skips), 'process' the
    whole child processes' (output skips, whose cost is partly in writing files after the loop)."""
    s = ctx.suite
    base = s.sph_settings if engine == "sph" else s.dem_settings
    with_dir, without_dir = ctx.work / f"skip_{name}_on", ctx.work / f"skip_{name}_off"
    ctx.say(f"skip {name}")
    on = run_collapse_case(f"skip_{name}_on", s.scene, {**base, **settings_with}, with_dir, engine=engine,
                           timeout_s=s.case_timeout_s)
    off = run_collapse_case(f"skip_{name}_off", s.scene, {**base, **settings_without}, without_dir, engine=engine,
                            timeout_s=s.case_timeout_s)
    errors, reasons = deposit_errors(on, off)
    row = {"skip": name, "solver": engine, "description": description, "measured": on.ok and off.ok,
           "wall_time_with_skip_s": on.wall_time_s, "wall_time_without_skip_s": off.wall_time_s,
           "solver_time_with_skip_s": on.summary.get("wall_time_s"),
           "solver_time_without_skip_s": off.summary.get("wall_time_s"),
           "settings_with_skip": settings_with, "settings_without_skip": settings_without,
           "status_with": on.status, "status_without": off.status, **errors, "error_reasons": reasons or None}
    row["process_speedup"] = off.wall_time_s / on.wall_time_s if on.ok and off.ok and on.wall_time_s > 0 else None
    solver_on, solver_off = row["solver_time_with_skip_s"], row["solver_time_without_skip_s"]
    row["solver_speedup"] = solver_off / solver_on if on.ok and off.ok and solver_on and solver_off else None
    row["timing"] = timing
    row["speedup"] = row["solver_speedup"] if timing == "solver" else row["process_speedup"]
    exceeded = [k for k in ERROR_KEYS if errors.get(k) is not None and errors[k] > tolerance[k]]
    row["changes_answer"] = bool(exceeded) if row["measured"] else None
    row["exceeds_tolerance"] = exceeded
    row["reason"] = "" if row["measured"] else f"with: {on.status} {on.message}; without: {off.status} {off.message}"
    return row


def _wall_loops(ctx):
    """Step time with the dummies of the removed walls still in the loops vs deleted, at t = 0."""
    from hybridgran.scene import load_scene
    from hybridgran.sph.solver import Run, initial_particles, remove_walls

    s = ctx.suite
    sc = load_scene(s.scene, {**s.sph_settings, "sph.spacing_m": s.default_spacing})
    run = Run(sc, out_dir=None, progress=False)
    st = run.stepper
    n = 50

    def timed(p, repeats=n):
        p = st.neighbours(p, force=True)
        start = time.perf_counter()
        for _ in range(repeats):
            p = st.step(p, st.time_step(p))
        return (time.perf_counter() - start) / max(1, repeats), len(p.pos) - p.nf

    def states():
        return initial_particles(run.setup), remove_walls(initial_particles(run.setup), sc.removed_walls)

    for p in states():
        timed(p, 5)  # load the kernels before timing
    t_all, t_removed = [], []
    for _ in range(3):  # interleaved, best of three
        full, removed = states()
        t, n_all = timed(full)
        t_all.append(t)
        t, n_removed = timed(removed)
        t_removed.append(t)
    t_all, t_removed = min(t_all), min(t_removed)
    return {"skip": "no_wall_loops_after_removal", "solver": "sph", "measured": True,
            "description": "the dummies of removed walls are deleted (remove_walls), so no kernel loops over them",
            "wall_time_with_skip_s": t_removed * n, "wall_time_without_skip_s": t_all * n,
            "step_time_with_skip_s": t_removed, "step_time_without_skip_s": t_all,
            "dummies_with_skip": n_removed, "dummies_without_skip": n_all,
            "speedup": t_all / t_removed if t_removed > 0 else None,
            **{k: 0.0 for k in ERROR_KEYS}, "changes_answer": False, "exceeds_tolerance": [],
            "reason": "change is zero by construction: a removed wall's dummies exert nothing; timed over "
                      f"{n} steps of the bed at the moment of removal"}


def _not_measurable(name, solver, reason):
    return {"skip": name, "solver": solver, "measured": False, "speedup": None,
            **{k: None for k in ERROR_KEYS}, "changes_answer": None, "exceeds_tolerance": [], "reason": reason}


def measure_skips(ctx, tolerance):
    """All skips of the suite's scene; returns {'rows': [...], 'flagged': [...], 'tolerance': ...}."""
    from hybridgran.scene import SCHEMA

    s = ctx.suite
    dx = {"sph.spacing_m": s.default_spacing, "sph.dt_factor": s.default_dt_factor}
    interval = s.sph_settings.get("sph.output_interval_s", 0.01)
    rows = [
        _pair(ctx, "kinetic_stress_off", "no kinetic-theory collisional stress (quasi-static scenes)",
              {**dx, "physics.kinetic_stress": False}, {**dx, "physics.kinetic_stress": True}, tolerance),
        _pair(ctx, "output_thinning", f"outputs every {interval:g} s instead of every {interval / 10:g} s",
              {**dx, "sph.output_interval_s": interval}, {**dx, "sph.output_interval_s": interval / 10}, tolerance,
              timing="process"),
        _pair(ctx, "no_vtu_figures", "no VTU series and no figures (deposit numbers and profiles only)",
              {**dx, "output.vtu": False, "output.figures": False},
              {**dx, "output.vtu": True, "output.figures": True}, tolerance, timing="process"),
        _pair(ctx, "output_fields_none", "per-particle fields not asked for are not gathered",
              {**dx, "output.fields": [], "output.vtu": True}, {**dx, "output.vtu": True}, tolerance,
              timing="process"),
    ]
    try:
        rows.append(_wall_loops(ctx))
    except Exception as exc:  # noqa: BLE001 - a row with the reason
        rows.append(_not_measurable("no_wall_loops_after_removal", "sph", f"{type(exc).__name__}: {exc}"))
    dims = SCHEMA["physics.dimension"].choices or ()
    if 3 in dims and 2 in dims:
        rows.append(_pair(ctx, "dimension_2d", "2-D plane-strain kernels instead of quasi-3-D",
                          {**dx, "physics.dimension": 2}, {**dx, "physics.dimension": 3}, tolerance))
    else:
        rows.append(_not_measurable("dimension_2d", "sph", f"quasi-3-D kernels not implemented "
                                    f"(physics.dimension accepts {list(dims)}): nothing to compare"))
    v_sleep = SCHEMA["sph.sleep_speed_mps"].default
    rows.append(_pair(ctx, "sleeping_settled_regions", f"particles slower than {v_sleep * 1e3:g} mm/s for "
                      f"{SCHEMA['sph.sleep_after_s'].default:g} s with no faster neighbour sleep (sph.sleep_speed_mps)",
                      {**dx, "sph.sleep_speed_mps": v_sleep}, {**dx, "sph.sleep_speed_mps": 0.0}, tolerance))
    rows.append(_not_measurable("dem_contacts_in_cell_only", "lammps",
                                "not implemented: lammps_inputs/shear_cell.in dumps every contact (compute "
                                "pair/local over all); the post-processor weights contacts by the cell itself"))
    from hybridgran.engines.lammps import lammps_available

    if s.dem_grid and lammps_available():
        d, dt = s.dem_default
        dem = {"dem.grain_diameter_m": d, "dem.dt_factor": dt}
        out_dt = s.dem_settings.get("dem.output_interval_s", 0.01)
        rows.append(_pair(ctx, "dem_output_thinning", f"DEM dumps every {out_dt:g} s instead of {out_dt / 5:g} s",
                          {**dem, "dem.output_interval_s": out_dt}, {**dem, "dem.output_interval_s": out_dt / 5},
                          tolerance, engine="lammps", timing="process"))
    mark_within_spread(rows, ctx.reference_spread or {})
    flagged = [r["skip"] for r in rows if r.get("changes_answer")]
    return {"rows": rows, "flagged": flagged, "tolerance": tolerance,
            "rule": "a skip whose change exceeds the tolerance on any measure is flagged (changes_answer)"}


def mark_within_spread(rows, spread):
    """``within_reference_spread`` on each SPH skip that changes the answer: True when every measure
    beyond the tolerance is no larger than what round-off alone does to the finest run (``spread``,
    the sph_convergence section's ``reference_spread``), so the change cannot be told from it."""
    if not all(spread.get(k) is not None for k in ERROR_KEYS):
        return
    for r in rows:
        if r.get("changes_answer") and r["solver"] == "sph":
            r["within_reference_spread"] = all(r[k] <= spread[k] for k in r["exceeds_tolerance"])


def finite_or_none(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None
