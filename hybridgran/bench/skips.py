"""What each skip the solvers make buys, and what it costs in the answer.

A skip is measured as runs of the same scene with and without it, alternating (``skip_repeats`` of
each; the fastest of each side counts): ``speedup`` = wall time without the skip over wall time with
it, ``change`` = the errors of the run with the skip against the run without it (the deposit
measures of :mod:`hybridgran.bench.runs`). A skip whose change exceeds
the benchmark's tolerance (``hybridgran.bench.suite.TOLERANCE``) on any measure is flagged
``changes_answer``: it is not a skip but an approximation, and says so in bench.json.

Skips that have no switch (structural ones, or ones not implemented) are listed with the reason; the
removed walls' dummy loops are measured directly as the step time with and without those dummies at
the moment of removal.
"""

import math
import time

import numpy as np

from hybridgran.bench.runs import (
    ERROR_KEYS,
    REPEAT_DISORDER,
    deposit_errors,
    largest_errors,
    perturbed,
    run_collapse_case,
)


def _pair(ctx, name, description, settings_with, settings_without, tolerance, engine="sph", timing="solver"):
    """Runs with and without the skip, alternately ``suite.skip_repeats`` times each; the fastest of each
    side counts (this VM runs the same work up to 3 x slower for minutes), the answer is the first pair's
    (the runs are deterministic). ``timing`` 'solver' compares the solvers' own wall times (physics
    skips), 'process' the whole child processes' (output skips, whose cost is partly in writing files
    after the loop)."""
    s = ctx.suite
    base = s.sph_settings if engine == "sph" else s.dem_settings
    ctx.say(f"skip {name}")
    runs = {"on": [], "off": []}
    for r in range(max(1, s.skip_repeats)):
        for side, settings in (("on", settings_with), ("off", settings_without)):
            label = f"skip_{name}_{side}" + (f"_{r + 1}" if r else "")
            runs[side].append(
                run_collapse_case(
                    label, s.scene, {**base, **settings}, ctx.work / label, engine=engine, timeout_s=s.case_timeout_s
                )
            )
    on, off = runs["on"][0], runs["off"][0]
    errors, reasons = deposit_errors(on, off)
    measured = all(x.ok for side in runs.values() for x in side)
    # the same settings must give the same deposit (every random step is seeded): a check for free
    repeats_identical = all(_same_deposit(side[0], x) for side in runs.values() for x in side[1:]) if measured else None

    def fastest(side, solver):
        walls = [x.summary.get("wall_time_s") if solver else x.wall_time_s for x in runs[side]]
        return min(walls) if measured and all(walls) else None

    row = {
        "skip": name,
        "solver": engine,
        "description": description,
        "measured": measured,
        "timed_repeats": len(runs["on"]),
        "repeats_identical": repeats_identical,
        "wall_time_with_skip_s": fastest("on", False),
        "wall_time_without_skip_s": fastest("off", False),
        "solver_time_with_skip_s": fastest("on", True),
        "solver_time_without_skip_s": fastest("off", True),
        "wall_times_with_skip_s": [x.wall_time_s for x in runs["on"]],
        "wall_times_without_skip_s": [x.wall_time_s for x in runs["off"]],
        "settings_with_skip": settings_with,
        "settings_without_skip": settings_without,
        "status_with": on.status,
        "status_without": off.status,
        **errors,
        "error_reasons": reasons or None,
    }
    for kind, on_s, off_s in (
        ("process", row["wall_time_with_skip_s"], row["wall_time_without_skip_s"]),
        ("solver", row["solver_time_with_skip_s"], row["solver_time_without_skip_s"]),
    ):
        row[f"{kind}_speedup"] = off_s / on_s if on_s and off_s else None
    row["timing"] = timing
    row["speedup"] = row[f"{timing}_speedup"]
    exceeded = [k for k in ERROR_KEYS if errors.get(k) is not None and errors[k] > tolerance[k]]
    row["changes_answer"] = bool(exceeded) if measured else None
    row["exceeds_tolerance"] = exceeded
    failed = [x for side in runs.values() for x in side if not x.ok]
    row["reason"] = "" if measured else "; ".join(f"{x.label}: {x.status} {x.message}" for x in failed)
    return row


def baseline_spread(ctx, dx):
    """Round-off chaos at the skips' own settings: the baseline (the suite's SPH settings at the default
    spacing and time step) and the same from ``skip_spread_repeats`` starts perturbed by REPEAT_DISORDER
    spacings; per measure, the largest error of a perturbed run against the unperturbed one (None when
    a run failed). The finest run's spread (the SPH study's) can be smaller than the default's."""
    s = ctx.suite
    settings = {**s.sph_settings, **dx}
    ctx.say(f"skips' baseline and {s.skip_spread_repeats} starts perturbed by {REPEAT_DISORDER:g} spacings")
    base = run_collapse_case("skip_baseline", s.scene, settings, ctx.work / "skip_baseline", timeout_s=s.case_timeout_s)
    errors = []
    for seed in range(1, s.skip_spread_repeats + 1):
        label = f"skip_baseline_repeat{seed}"
        res = run_collapse_case(label, s.scene, perturbed(settings, seed), ctx.work / label, timeout_s=s.case_timeout_s)
        errors.append(deposit_errors(res, base)[0])
    return {
        "repeats": len(errors),
        "disorder_spacings": REPEAT_DISORDER,
        "spread": largest_errors(errors),
        "errors": errors,
    }


def _same_deposit(a, b):
    """Whether two finished runs left the same deposit: runout, height, angle and final profile."""
    keys = ("runout_m", "final_height_m", "angle_of_repose_deg")
    if any(a.value(k) != b.value(k) for k in keys) or (a.profile is None) != (b.profile is None):
        return False
    return a.profile is None or all(np.array_equal(u, v) for u, v in zip(a.profile, b.profile))


def _wall_loops(ctx):
    """Step time with the dummies of the removed walls still in the loops vs deleted, at t = 0: single
    steps from the same state (a fresh copy each, so the table stays valid and both sides do the same
    work but for those dummies; evolving the two states instead would time different dynamics, the
    bed held by the dummies against the bed collapsing)."""
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import Run
    from hybridgran.sph.state import initial_particles, remove_walls, reorder

    s = ctx.suite
    sc = load_scene(s.scene, {**s.sph_settings, "sph.spacing_m": s.default_spacing})
    run = Run(sc, out_dir=None, progress=False)
    st = run.stepper
    n = 50

    def step_time(p, repeats=n):
        p = st.neighbours(p, force=True)
        dt = st.time_step(p)
        same = np.arange(p.nf)
        best = math.inf
        for _ in range(repeats):
            q = reorder(p, same)  # a copy: the step advances it in place
            start = time.perf_counter()
            st.step(q, dt)
            best = min(best, time.perf_counter() - start)
        return best, len(p.pos) - p.nf

    def states():
        return initial_particles(run.setup), remove_walls(initial_particles(run.setup), sc.removed_walls)

    for p in states():
        step_time(p, 5)  # load the kernels before timing
    t_all, t_removed = [], []
    full, removed = states()
    for _ in range(3):  # interleaved, fastest of all
        t, n_all = step_time(full)
        t_all.append(t)
        t, n_removed = step_time(removed)
        t_removed.append(t)
    t_all, t_removed = min(t_all), min(t_removed)
    return {
        "skip": "no_wall_loops_after_removal",
        "solver": "sph",
        "measured": True,
        "description": "the dummies of removed walls are deleted (remove_walls), so no kernel loops over them",
        "wall_time_with_skip_s": t_removed * n,
        "wall_time_without_skip_s": t_all * n,
        "step_time_with_skip_s": t_removed,
        "step_time_without_skip_s": t_all,
        "dummies_with_skip": n_removed,
        "dummies_without_skip": n_all,
        "speedup": t_all / t_removed if t_removed > 0 else None,
        **{k: 0.0 for k in ERROR_KEYS},
        "changes_answer": False,
        "exceeds_tolerance": [],
        "reason": "change is zero by construction: a removed wall's dummies exert nothing; the fastest of "
        f"3 x {n} single steps from the bed at the moment of removal",
    }


def _not_measurable(name, solver, reason):
    return {
        "skip": name,
        "solver": solver,
        "measured": False,
        "speedup": None,
        **{k: None for k in ERROR_KEYS},
        "changes_answer": None,
        "exceeds_tolerance": [],
        "reason": reason,
    }


def measure_skips(ctx, tolerance):
    """All skips of the suite's scene; returns {'rows': [...], 'flagged': [...], 'tolerance': ...}."""
    from hybridgran.config.scene import SCHEMA

    s = ctx.suite
    dx = {"sph.spacing_m": s.default_spacing, "sph.dt_factor": s.default_dt_factor}
    baseline = baseline_spread(ctx, dx) if s.skip_spread_repeats > 0 else None
    interval = s.sph_settings.get("sph.output_interval_s", 0.01)
    # the output skips run both sides to t_end: the output times clip the time step, so a run with more
    # outputs takes another path to rest and would otherwise simulate a different span
    out = {**dx, "sph.stop_at_rest": False}
    rows = [
        _pair(
            ctx,
            "kinetic_stress_off",
            "no kinetic-theory collisional stress (quasi-static scenes)",
            {**dx, "physics.kinetic_stress": False},
            {**dx, "physics.kinetic_stress": True},
            tolerance,
        ),
        _pair(
            ctx,
            "output_thinning",
            f"outputs every {interval:g} s instead of every {interval / 10:g} s (both to t_end)",
            {**out, "sph.output_interval_s": interval},
            {**out, "sph.output_interval_s": interval / 10},
            tolerance,
            timing="process",
        ),
        _pair(
            ctx,
            "no_vtu_figures",
            "no VTU series and no figures (deposit numbers and profiles only; both to t_end)",
            {**out, "output.vtu": False, "output.figures": False},
            {**out, "output.vtu": True, "output.figures": True},
            tolerance,
            timing="process",
        ),
        _pair(
            ctx,
            "output_fields_none",
            "per-particle fields not asked for are not gathered (both to t_end)",
            {**out, "output.fields": [], "output.vtu": True},
            {**out, "output.vtu": True},
            tolerance,
            timing="process",
        ),
    ]
    try:
        rows.append(_wall_loops(ctx))
    except Exception as exc:  # noqa: BLE001 - a row with the reason
        rows.append(_not_measurable("no_wall_loops_after_removal", "sph", f"{type(exc).__name__}: {exc}"))
    dims = SCHEMA["physics.dimension"].choices or ()
    if 3 in dims and 2 in dims:
        rows.append(
            _pair(
                ctx,
                "dimension_2d",
                "2-D plane-strain kernels instead of quasi-3-D",
                {**dx, "physics.dimension": 2},
                {**dx, "physics.dimension": 3},
                tolerance,
            )
        )
    else:
        rows.append(
            _not_measurable(
                "dimension_2d",
                "sph",
                f"quasi-3-D kernels not implemented (physics.dimension accepts {list(dims)}): nothing to compare",
            )
        )
    v_sleep = SCHEMA["sph.sleep_speed_mps"].default
    rows.append(
        _pair(
            ctx,
            "sleeping_settled_regions",
            f"particles slower than {v_sleep * 1e3:g} mm/s for "
            f"{SCHEMA['sph.sleep_after_s'].default:g} s with no faster neighbour sleep (sph.sleep_speed_mps)",
            {**dx, "sph.sleep_speed_mps": v_sleep},
            {**dx, "sph.sleep_speed_mps": 0.0},
            tolerance,
        )
    )
    rows.append(
        _not_measurable(
            "dem_contacts_in_cell_only",
            "lammps",
            "not implemented: lammps_inputs/shear_cell.in dumps every contact (compute "
            "pair/local over all); the post-processor weights contacts by the cell itself",
        )
    )
    from hybridgran import engines

    if s.dem_grid and engines.get("lammps").available():
        d, dt = s.dem_default
        dem = {"dem.grain_diameter_m": d, "dem.dt_factor": dt}
        out_dt = s.dem_settings.get("dem.output_interval_s", 0.01)
        rows.append(
            _pair(
                ctx,
                "dem_output_thinning",
                f"DEM dumps every {out_dt:g} s instead of {out_dt / 5:g} s",
                {**dem, "dem.output_interval_s": out_dt},
                {**dem, "dem.output_interval_s": out_dt / 5},
                tolerance,
                engine="lammps",
                timing="process",
            )
        )
    own = (baseline or {}).get("spread") or {}
    if all(own.get(k) is not None for k in ERROR_KEYS):
        spread, source = own, "the skips' baseline from perturbed starts"
    else:
        spread, source = ctx.reference_spread or {}, "the finest run from perturbed starts (the SPH study's)"
    mark_within_spread(rows, spread)
    flagged = [r["skip"] for r in rows if r.get("changes_answer")]
    return {
        "rows": rows,
        "flagged": flagged,
        "tolerance": tolerance,
        "baseline_spread": baseline,
        "spread": spread or None,
        "spread_source": source if spread else None,
        "rule": "a skip whose change exceeds the tolerance on any measure is flagged (changes_answer); "
        "within_reference_spread: every such change no larger than round-off alone gives",
    }


def mark_within_spread(rows, spread):
    """``within_reference_spread`` on each SPH skip that changes the answer: True when every measure
    beyond the tolerance is no larger than what round-off alone does to the deposit (``spread``: the
    skips' own baseline's, else the sph_convergence section's finest run's), so the change cannot be
    told from it."""
    if not all(spread.get(k) is not None for k in ERROR_KEYS):
        return
    for r in rows:
        if r.get("changes_answer") and r["solver"] == "sph":
            r["within_reference_spread"] = all(r[k] <= spread[k] for k in r["exceeds_tolerance"])


def finite_or_none(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None
