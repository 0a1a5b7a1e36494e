"""``hybridgran bench``: run time against error, throughput near the limit, memory, numerical
stability and the cost and effect of each skip, for the SPH solver, the DEM cross-check and the
shear-cell calibration. Writes ``DIR/bench.json`` (rows + sections + machine metadata), CSV tables,
plots and ``DIR/README_table.md``.

Suites (what each runs is :data:`SUITES`; the sizes are chosen for a quiet 2-core machine):

* ``smoke``: the smallest version of every section (a minute or two; for development);
* ``quick``: a miniature of the paper bed (20 x 15 mm) at 4 resolutions x 2 safety factors, the SPH
  throughput on the paper scene, a small stability sweep, the skips, the post-processor's memory, a
  tiny DEM grain-size study and the DEM overhead: about 3 minutes (the test suite runs it once);
* ``full``: the paper bed at 5 resolutions x 2 safety factors, the DEM grain size and time step, the
  shear cell's particle count and Vs, SPH memory at 1e5 and 1e6 particles, the PySPH peer and the
  whole stability sweep (long runs, disordered starts; ~100 cases on the 20 x 15 mm miniature bed): one
  to two hours on 2 cores, run from ``workflows/bench.py``.

Errors are against the finest run of the same study (self-convergence, with the observed order) and,
given ``--dem-reference DIR`` (a ``hybridgran crosscheck`` output of the same scene), against the DEM.
Numbers that cannot be computed are ``null`` with a ``reason`` beside them, never NaN. A row's
``wall_time_s`` is the run's own wall time as its summary.json reports it (settling included, process
start and JIT loading not), ``process_wall_time_s`` the whole child process. Timings are only
meaningful on a quiet machine: ``metadata.machine.load_average`` records how quiet it was.
"""
import argparse
import datetime
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from hybridgran.bench.runs import (ERROR_KEYS, REPEAT_DISORDER, REPEAT_STUDY, RunResult, collect_result, deposit_errors,
                                   finished_case, largest_errors, observed_order, perturbed, record_case)
from hybridgran.bench.stability import StabilityGrid
from hybridgran.errors import InputError
from hybridgran.io.files import read_json, write_json
from hybridgran.config.scene import SCHEMA

FORMAT = "hybridgran-bench"
VERSION = 1
ROW_FIELDS = ("solver", "study", "label", "resolution", "resolution_unit", "dt_factor", "wall_time_s",
              "process_wall_time_s",
              "n_particles", "n_steps", *ERROR_KEYS, "err_runout_rel_dem", "err_height_rel_dem",
              "err_angle_deg_dem", "err_profile_l2_dem", "runout_m", "final_height_m", "angle_of_repose_deg",
              "is_default", "is_reference", "status", "reason", "resumed")
# the scenes' time-step factor (hybridgran.config.scene): the default the studies mark and sweep around
DEFAULT_DT_FACTOR = SCHEMA["sph.dt_factor"].default
# What counts as "the same answer" for a skip (and the resolution of the benchmark's comparisons).
TOLERANCE = {"err_runout_rel": 0.02, "err_height_rel": 0.02, "err_angle_deg": 1.0, "err_profile_l2": 0.01}

# The resolution, time-step and stability sweeps run the 2-D form (side-wall drag): their coarse
# spacings are wider than three particle layers across the 5 mm channel allow in quasi-3-D. The
# throughput rows run the scene as it is (the built-in scenes are quasi-3-D).
PLANE = {"physics.dimension": 2}
MINI_BED = {**PLANE, "column.width_m": 0.02, "column.height_m": 0.015, "domain.length_m": 0.08,
            "physics.settle_time_s": 0.03, "sph.t_end_s": 0.2, "sph.output_interval_s": 0.02}
QUIET = {"output.vtu": False, "output.figures": False, "sph.checkpoint_every": 0}
TINY_DEM = {"column.width_m": 0.012, "column.height_m": 0.012, "domain.length_m": 0.05, "dem.t_end_s": 0.3,
            "output.vtu": False, "output.figures": False}


@dataclass(frozen=True)
class Suite:
    """Everything a suite runs. Spacings in m (coarse to fine), grain diameters in m."""
    name: str
    description: str
    scene: str = "one-sided"
    sph_settings: dict = field(default_factory=dict)     # on top of the scene for every SPH case
    spacings: tuple = ()
    dt_factors: tuple = (DEFAULT_DT_FACTOR, DEFAULT_DT_FACTOR / 2)
    default_spacing: float = 1.23e-3
    default_dt_factor: float = DEFAULT_DT_FACTOR
    reference_repeats: int = 2                            # the finest SPH run again from perturbed starts
    throughput_settings: dict = field(default_factory=dict)
    throughput_steps: int = 100
    throughput_spacings: tuple = (1.23e-3,)
    memory_counts: tuple = ()
    postprocess_frames: tuple = (5, 40)
    postprocess_atoms: int = 300
    stability: StabilityGrid = None
    stability_settings: dict = field(default_factory=dict)
    skips: bool = True
    skip_repeats: int = 2                                 # alternating timed runs with / without each skip
    skip_spread_repeats: int = 4                          # the skips' baseline again from perturbed starts
    dem_settings: dict = field(default_factory=dict)
    dem_grid: tuple = ()                                  # (grain diameter, dt factor), coarse to fine
    dem_default: tuple = (SCHEMA["dem.grain_diameter_m"].default, SCHEMA["dem.dt_factor"].default)  # the scenes'
    dem_overhead: bool = True
    shear_grid: tuple = ()                                # ({ShearPreset overrides}, ...) ; reference first
    peer: bool = False
    case_timeout_s: float = 300.0


SUITES = {
    "smoke": Suite(
        "smoke", "every section at its smallest (development check)",
        sph_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.04, "physics.settle_time_s": 0.01},
        spacings=(3.0e-3, 2.5e-3, 2.0e-3, 1.5e-3), default_spacing=2.0e-3,
        throughput_settings={**QUIET, **PLANE, "sph.spacing_m": 4e-3, "physics.settle_time_s": 0.005},
        throughput_steps=20,
        throughput_spacings=(4e-3,), memory_counts=(2000,), postprocess_frames=(3, 12), postprocess_atoms=100,
        stability=StabilityGrid(dt_factors=(DEFAULT_DT_FACTOR, 3.0), spacings=(2.5e-3,), aspect_ratios=(2.0,), timeout_s=120),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.03, "physics.settle_time_s": 0.01},
        dem_settings={**TINY_DEM, "dem.t_end_s": 0.1}, dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.2)),
        reference_repeats=1, skip_repeats=1, skip_spread_repeats=1, case_timeout_s=180),
    "quick": Suite(
        "quick", "miniature paper bed (20 x 15 mm): 4 resolutions x 2 safety factors, throughput on the paper "
                 "scene, a small stability sweep, skips, post-processor memory, tiny DEM study and overhead",
        sph_settings={**MINI_BED, **QUIET},
        spacings=(2.5e-3, 1.9e-3, 1.4e-3, 1.0e-3), default_spacing=1.4e-3,
        throughput_settings={**QUIET, "physics.settle_time_s": 0.01}, throughput_steps=100,
        throughput_spacings=(1.23e-3,), memory_counts=(20000,), postprocess_frames=(5, 50), postprocess_atoms=300,
        stability=StabilityGrid(dt_factors=(DEFAULT_DT_FACTOR, 3.0, 30.0), spacings=(2.5e-3,), aspect_ratios=(0.5, 3.0),
                                packings=(0.55,), stiffness=(4.0,), timeout_s=120),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.08, "physics.settle_time_s": 0.02},
        dem_settings=TINY_DEM, dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.4), (1.5e-3, 0.2), (1.2e-3, 0.2)),
        skip_repeats=3, skip_spread_repeats=2, case_timeout_s=300),
    "full": Suite(
        "full", "paper bed at 5 resolutions x 2 safety factors, DEM grain size and time step, shear-cell "
                "particle count and Vs, SPH memory at 1e5 and 1e6 particles, PySPH peer, full stability sweep",
        sph_settings={**QUIET, **PLANE, "sph.t_end_s": 1.0},
        spacings=(2.46e-3, 1.74e-3, 1.23e-3, 0.87e-3, 0.615e-3), default_spacing=1.23e-3,
        throughput_settings={**QUIET, "physics.settle_time_s": 0.02}, throughput_steps=500,
        throughput_spacings=(1.23e-3, 0.615e-3), memory_counts=(100_000, 1_000_000), postprocess_frames=(20, 400),
        postprocess_atoms=2000,
        stability=StabilityGrid(dt_factors=(0.375, 0.75, 1.5, 2.0, 3.0, 4.0), spacings=(4e-3, 2.5e-3, 1.6e-3, 1.0e-3),
                                aspect_ratios=(0.5, 1.0, 2.0, 3.0, 4.0), packings=(0.52, 0.57, 0.62),
                                stiffness=(0.25, 4.0, 16.0), default_spacing=1.6e-3, long_factor=10.0, disorder=0.3,
                                timeout_s=600),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.3},
        dem_settings={"output.vtu": False, "output.figures": False},
        dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.4), (1.5e-3, 0.2), (1.5e-3, 0.1), (1.2e-3, 0.2), (1.0e-3, 0.2)),
        shear_grid=({"velocity_mps": 0.001}, {"velocity_mps": 0.003}, {"velocity_mps": 0.01},
                    {"velocity_mps": 0.01, "natoms": 3000}, {"velocity_mps": 0.01, "natoms": 6000}),
        peer=True, case_timeout_s=3600),
}


# ---- metadata ----------------------------------------------------------------------------------------
def machine_info():
    """CPU count and model (/proc/cpuinfo), memory, platform and the load average when asked."""
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem = int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {"cpu_count": os.cpu_count(), "cpu_model": model or platform.processor() or None,
            "memory_total_bytes": mem, "platform": platform.platform(), "hostname": platform.node(),
            "python": platform.python_version(), "load_average": load}


def versions():
    out = {"python": platform.python_version()}
    for name in ("hybridgran", "numpy", "scipy", "numba", "matplotlib", "meshio", "lammps", "dask", "distributed",
                 "pysph"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    try:
        from hybridgran import engines

        out["liggghts"] = engines.get("liggghts").version()
    except Exception:  # noqa: BLE001 - a version string is optional provenance
        out["liggghts"] = None
    try:
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                           cwd=Path(__file__).parent, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


# ---- rows ------------------------------------------------------------------------------------------
def make_row(solver, study, result, resolution, unit, dt_factor, *, is_default=False, is_reference=False, **extra):
    """A bench.json row (all of :data:`ROW_FIELDS`, None where unknown) from a :class:`RunResult`."""
    row = {k: None for k in ROW_FIELDS}
    solver_wall = result.value("wall_time_s")
    row.update(solver=solver, study=study, label=result.label, resolution=resolution, resolution_unit=unit,
               dt_factor=dt_factor, wall_time_s=solver_wall if solver_wall is not None else result.wall_time_s,
               process_wall_time_s=result.wall_time_s, n_particles=result.value("n_particles"),
               n_steps=result.value("n_steps"), runout_m=result.value("runout_m"),
               final_height_m=result.value("final_height_m"), angle_of_repose_deg=result.value("angle_of_repose_deg"),
               is_default=bool(is_default), is_reference=bool(is_reference), status=result.status,
               reason=result.message or "", resumed=result.resumed)
    row.update(extra)
    return row


def _fill_errors(row, errors, reasons):
    row.update(errors)
    if reasons:
        row["error_reasons"] = reasons


class Context:
    """What the sections share: the suite, the output folder, the rows and the section records."""

    def __init__(self, suite, out_dir, dem_reference=None, peer=None, workers=2, scheduler=None, progress=True,
                 resume=False):
        self.suite = suite
        self.resume = resume      # reuse the convergence studies' cases finished by an earlier bench
        self.out = Path(out_dir)
        self.work = self.out / "runs"
        self.dem_reference = Path(dem_reference) if dem_reference else None
        self.peer = suite.peer if peer is None else peer
        self.workers = workers
        self.scheduler = scheduler
        self.progress = progress
        self.rows = []
        self.reference_spread = None   # the SPH study's, once it has run (bench_skips.mark_within_spread)
        self.sections = {}
        self.figures = []

    def say(self, text):
        if self.progress:
            print(f"[bench {self.suite.name}] {text}", file=sys.stderr, flush=True)


# ---- SPH convergence -----------------------------------------------------------------------------------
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
            results[(dx, dt)] = run_collapse_case(label, s.scene, settings, ctx.work / label,
                                                  timeout_s=s.case_timeout_s, resume=ctx.resume)
    ref_key = (min(s.spacings), min(s.dt_factors))
    ref = results[ref_key]
    dem = load_reference(ctx.dem_reference) if ctx.dem_reference else None
    rows = []
    for (dx, dt), res in results.items():
        row = make_row("sph", "convergence", res, dx, "m (particle spacing)", dt,
                       is_default=(math.isclose(dx, s.default_spacing) and math.isclose(dt, s.default_dt_factor)),
                       is_reference=(dx, dt) == ref_key)
        _fill_errors(row, *deposit_errors(res, ref))
        if (dx, dt) == ref_key:
            for key in ERROR_KEYS:
                row[key] = 0.0
        _dem_errors(row, res, dem, ctx.dem_reference)
        rows.append(row)
    ctx.rows += rows
    orders = convergence_orders(rows, s.dt_factors, min(s.dt_factors))
    spread = reference_spread(ctx, ref, {**s.sph_settings, "sph.spacing_m": ref_key[0], "sph.dt_factor": ref_key[1]},
                              ref_key)
    return {"reference": ref.label, "reference_status": ref.status, "observed_order": orders, **spread,
            "dem_reference": str(ctx.dem_reference) if ctx.dem_reference else None,
            "dem_reference_status": (dem.status if dem else "not given (--dem-reference DIR)")}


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
        res = run_collapse_case(label, s.scene, perturbed(settings, seed), ctx.work / label, timeout_s=s.case_timeout_s,
                                resume=ctx.resume)
        row = make_row("sph", REPEAT_STUDY, res, ref_key[0], "m (particle spacing)", ref_key[1], seed=seed)
        _fill_errors(row, *deposit_errors(res, ref))
        _dem_errors(row, res, None, None)
        rows.append(row)
    ctx.rows += rows
    spread = largest_errors([{k: r[k] for k in ERROR_KEYS} for r in rows])
    ctx.reference_spread = spread
    return {"reference_repeats": len(rows), "reference_repeat_disorder": REPEAT_DISORDER,
            "reference_spread": spread if rows else None}


def convergence_orders(rows, dt_factors, ref_dt):
    """Observed order of each error measure, per dt factor series (the reference's series excludes it)."""
    out = {}
    for dt in dt_factors:
        series = sorted((r for r in rows if r["dt_factor"] == dt and not r["is_reference"]),
                        key=lambda r: -r["resolution"])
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
    _fill_errors(row, *deposit_errors(res, dem, suffix="_dem"))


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
        return _skipped("not in this suite")
    if not engines.get("lammps").available():
        return _skipped("LAMMPS (lmp launcher) not installed")
    results = {}
    for d, dt in s.dem_grid:
        label = f"dem_d{d * 1e3:.3g}mm_dt{dt:g}"
        ctx.say(f"DEM {label}")
        settings = {**s.dem_settings, "dem.grain_diameter_m": d, "dem.dt_factor": dt}
        results[(d, dt)] = run_collapse_case(label, s.scene, settings, ctx.work / label, engine="lammps",
                                             timeout_s=s.case_timeout_s, resume=ctx.resume)
    finest = min(d for d, _ in s.dem_grid)
    ref_dt = s.dem_default[1] if (finest, s.dem_default[1]) in results else min(dt for d, dt in s.dem_grid if d == finest)
    ref_key = (finest, ref_dt)
    ref = results[ref_key]
    rows = []
    for (d, dt), res in results.items():
        row = make_row("dem", "convergence", res, d, "m (grain diameter)", dt,
                       is_default=(d, dt) == tuple(s.dem_default), is_reference=(d, dt) == ref_key,
                       grain_diameter_m=res.value("grain_diameter_m") or d)
        _fill_errors(row, *deposit_errors(res, ref))
        if (d, dt) == ref_key:
            for key in ERROR_KEYS:
                row[key] = 0.0
        row.setdefault("error_reasons", {}).update(
            {k + "_dem": "a DEM run: its errors are against the finest DEM run (err_*)" for k in ERROR_KEYS})
        rows.append(row)
    ctx.rows += rows
    series_dt = [dt for dt in {dt for _, dt in s.dem_grid}]
    orders = {}
    for dt in series_dt:
        series = sorted((r for r in rows if r["dt_factor"] == dt and not r["is_reference"]), key=lambda r: -r["resolution"])
        for key in ERROR_KEYS:
            p, n, why = observed_order([r["resolution"] for r in series], [r[key] for r in series])
            orders.setdefault(f"dt_factor={dt:g}", {})[key] = {"order": p, "n_points": n, "reason": why or None}
    if ctx.dem_reference is None and ref.ok:
        ctx.dem_reference_run = ref
    return {"reference": ref.label, "reference_status": ref.status, "observed_order": orders,
            "engine": "lammps"}


# ---- shear cell -----------------------------------------------------------------------------------
def shear_convergence(ctx):
    """The shear cell at other particle counts and Vs (one packing, 'settled', per run): the change of
    the fitted A's and of the steady tau/P against the most accurate run of the same study: for the Vs
    study (the paper preset's grain count) the slowest Vs, for the particle-count study (the fastest
    Vs of the grid) the most grains. Also the Python overhead of each calibration over its LAMMPS time."""
    from hybridgran import engines
    from hybridgran.dem.shearcell import PRESETS, calibrate

    s = ctx.suite
    if not s.shear_grid:
        return _skipped("not in this suite")
    if not engines.get("lammps").available():
        return _skipped("LAMMPS (lmp launcher) not installed")
    runs, reused = {}, set()
    for overrides in s.shear_grid:
        cfg = replace(PRESETS["paper"], **overrides)
        label = f"shear_n{cfg.natoms}_vs{cfg.velocity_mps * 1e3:g}mmps"
        command = ["calibrate", "paper", "settled", json.dumps(overrides, sort_keys=True)]
        done = finished_case(ctx.work / label, command) if ctx.resume else None
        if done is not None and (ctx.work / label / "law.json").is_file():
            ctx.say(f"shear cell {label}: finished by an earlier bench (--resume)")
            runs[label] = (cfg, read_json(ctx.work / label / "summary.json"), done["wall_time_s"], "")
            reused.add(label)
            continue
        ctx.say(f"shear cell {label}")
        start = time.perf_counter()
        try:
            summary = calibrate("paper", ("settled",), ctx.work / label, jobs=1, nprocs=min(2, os.cpu_count() or 1),
                                progress=False, overrides=overrides)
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
            res = RunResult(label, ctx.work / label, "ok" if summary else "failed", wall, message=why,
                            resumed=label in reused)
            row = make_row("shearcell", f"shear cell {study}", res, key(cfg),
                           "m/s (Vs)" if study == "Vs" else "grains", cfg.dt_factor,
                           is_default=label == f"shear_n{n_paper}_vs{PRESETS['paper'].velocity_mps * 1e3:g}mmps",
                           is_reference=label == ref_label, velocity_mps=cfg.velocity_mps, n_particles=cfg.natoms)
            not_collapse = "a shear cell has no deposit"
            row["error_reasons"] = {k: not_collapse for k in ERROR_KEYS + tuple(k + "_dem" for k in ERROR_KEYS)}
            if summary:
                row["lammps_time_s"] = summary.get("lammps_time_s")
                row["python_overhead_rel"] = ((summary["wall_time_s"] - summary["lammps_time_s"]) / summary["lammps_time_s"]
                                              if summary.get("lammps_time_s") else None)
            if summary and ref_summary:
                row.update(law_change(ctx.work / ref_label / "law.json", ctx.work / label / "law.json"))
                tp = summary["packings"]["settled"]["steady_tau_over_P"]
                tp_ref = ref_summary["packings"]["settled"]["steady_tau_over_P"]
                row["tau_over_p"] = tp
                row["err_tau_over_p_rel"] = abs(tp - tp_ref) / abs(tp_ref) if tp_ref else None
            else:
                row["err_tau_over_p_rel"] = None
                row["error_reasons"]["err_tau_over_p_rel"] = why or "reference failed"
            rows.append(row)
    ctx.rows += rows
    return {"references": refs, "packing": "settled", "preset": "paper, with the overrides of each row",
            "runs": {k: {"natoms": v[0].natoms, "velocity_mps": v[0].velocity_mps, "wall_time_s": v[2],
                         "status": "ok" if v[1] else "failed", "reason": v[3] or None} for k, v in runs.items()}}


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
        out[f"err_A{k + 1}_rel"] = float(np.median(np.abs(a[good, k] - a_ref[good, k]) / scale[good])) if good.any() else None
    return out


# ---- throughput, peer, memory ---------------------------------------------------------------------------
def throughput(ctx):
    from hybridgran.bench.perf import sph_throughput

    s = ctx.suite
    out = {"sizes": []}
    for dx in s.throughput_spacings:
        ctx.say(f"SPH throughput at spacing {dx * 1e3:g} mm")
        out["sizes"].append(sph_throughput(s.scene, {**s.throughput_settings, "sph.spacing_m": dx},
                                           n_steps=s.throughput_steps))
    first = out["sizes"][0]
    out["best"] = first.get("best")
    if ctx.peer:
        from hybridgran.bench.peer import pysph_dam_break

        ctx.say("PySPH peer")
        out["peer"] = pysph_dam_break(ctx.work / "pysph", quick=ctx.suite.name != "full")
        one = [r for r in first["rows"] if r["order"] == "cell-sorted" and r["threads"] == 1]
        ours = one[0]["pair_interactions_per_s"] if one else None
        theirs = out["peer"].get("pair_interactions_per_s") if out["peer"].get("status") == "ok" else None
        out["ours_over_pysph"] = ours / theirs if ours and theirs else None
        out["ours_over_pysph_target"] = 1.5
        out["ours_over_pysph_definition"] = "our pair interactions/s at 1 thread over PySPH's (serial), same run"
    else:
        out["peer"] = {"status": "skipped", "reason": "pysph: not run in this suite (--peer runs it)"}
        out["ours_over_pysph"] = None
    return out


def memory(ctx):
    from hybridgran.bench.perf import MIN_3D_PARTICLES, postprocess_memory, sph_memory

    s = ctx.suite
    out = {}
    if s.memory_counts:
        ctx.say(f"SPH memory at {', '.join(f'{n:g}' for n in s.memory_counts)} particles")
        out["sph"] = sph_memory(s.scene, {**QUIET, **PLANE}, s.memory_counts, ctx.work, timeout_s=s.case_timeout_s)
        counts_3d = [n for n in s.memory_counts if n >= MIN_3D_PARTICLES]
        out["sph_3d"] = sph_memory(s.scene, QUIET, counts_3d, ctx.work, timeout_s=s.case_timeout_s)
    ctx.say("post-processor memory")
    out["postprocess"] = postprocess_memory(ctx.work / "postprocess_memory", s.postprocess_frames,
                                            s.postprocess_atoms, timeout_s=s.case_timeout_s)
    return out


def dem_overhead(ctx):
    from hybridgran.bench.perf import dem_overhead as measure

    s = ctx.suite
    if not s.dem_overhead:
        return _skipped("not in this suite")
    ctx.say("DEM overhead (hybridgran crosscheck vs bare lmp -in)")
    if s.name == "full":
        # what `hybridgran run` cross-checks: the quick preset (the half-size paper bed, 1.5 mm grains,
        # ~1,700 grains) with the default outputs (VTU series and figures)
        return {**measure(s.scene, {}, ctx.work / "dem_overhead", preset="quick", timeout_s=s.case_timeout_s,
                          repeats=3), "representative": True}
    # smaller suites: the tiny DEM bed (a few hundred grains, outputs off), where the fixed start-up dominates
    settings = {**s.dem_settings, "dem.grain_diameter_m": s.dem_default[0], "dem.dt_factor": s.dem_default[1]}
    return {**measure(s.scene, settings, ctx.work / "dem_overhead", preset="full", timeout_s=s.case_timeout_s),
            "representative": False}


# ---- stability and skips ----------------------------------------------------------------------------------
def stability(ctx):
    from hybridgran.bench.stability import build_cases, map_cases, summarise
    from hybridgran.config.scene import load_scene

    s = ctx.suite
    base = load_scene(s.scene, s.stability_settings)
    grid = s.stability
    if grid.default_spacing is None:
        grid = replace(grid, default_spacing=grid.spacings[0])
    cases = build_cases(grid, s.stability_settings, base.width_m, base.height_m)
    ctx.say(f"stability sweep: {len(cases)} cases")
    rows, scheduler = map_cases(cases, s.scene, ctx.work / "stability", workers=ctx.workers,
                                scheduler=ctx.scheduler)
    ctx.stability_rows = rows
    out = summarise(rows, s.default_dt_factor)
    out["scheduler"] = scheduler
    out["grid"] = asdict(grid)
    return out


def skips(ctx):
    from hybridgran.bench.skips import measure_skips

    if not ctx.suite.skips:
        return _skipped("not in this suite")
    ctx.say("skips")
    # the smaller suites time the skips on the miniature bed, where a process's start-up dominates
    return {**measure_skips(ctx, TOLERANCE), "representative": ctx.suite.name == "full"}


SECTIONS = {
    "sph_convergence": sph_convergence,
    "dem_convergence": dem_convergence,
    "shear_convergence": shear_convergence,
    "throughput": throughput,
    "memory": memory,
    "dem_overhead": dem_overhead,
    "stability": stability,
    "skips": skips,
}


def warm_up(ctx):
    """Tiny SPH runs (kinetic stress on and off) that compile the Numba kernels into their on-disk cache
    before anything is timed: in a fresh checkout the first run of each kernel variant would otherwise
    carry its compile time. Returns the wall times (the cost of JIT compilation, or of loading the cache)."""
    from hybridgran.bench.runs import run_collapse_case

    out = {}
    tiny = {**MINI_BED, **QUIET, "sph.spacing_m": 4e-3, "sph.t_end_s": 0.01, "sph.output_interval_s": 0.01,
            "physics.settle_time_s": 0.005}
    for kinetic in (True, False):
        label = f"warmup_kinetic_{'on' if kinetic else 'off'}"
        res = run_collapse_case(label, ctx.suite.scene, {**tiny, "physics.kinetic_stress": kinetic},
                                ctx.work / label, timeout_s=ctx.suite.case_timeout_s)
        out[label] = {"wall_time_s": res.wall_time_s, "status": res.status, "reason": res.message or None}
    return out


SPH_SECTIONS = ("sph_convergence", "throughput", "memory", "stability", "skips")


def _skipped(reason):
    return {"status": "skipped", "reason": reason}


# ---- the run ----------------------------------------------------------------------------------------
def run_bench(suite="quick", out_dir="bench", *, dem_reference=None, peer=None, only=None, workers=2,
              scheduler=None, progress=True, command=None, resume=False):
    """Run a suite's sections (all, or those in ``only``) and write the outputs; returns bench.json's dict.
    ``resume``: the convergence studies (SPH, DEM, shear cell) reuse the cases an earlier bench into
    the same folder finished with the same settings (:func:`hybridgran.bench.runs.run_collapse_case`).

    A section that raises is recorded as ``failed`` with its traceback's last line; the others still run."""
    if suite not in SUITES:
        raise InputError(f"--suite {suite!r}: allowed {sorted(SUITES)}")
    unknown = sorted(set(only or ()) - set(SECTIONS))
    if unknown:
        raise InputError(f"--only {','.join(unknown)}: unknown section(s); sections: {', '.join(SECTIONS)}")
    spec = SUITES[suite]
    if dem_reference is not None and not (Path(dem_reference) / "summary.json").is_file():
        raise InputError(f"--dem-reference {dem_reference}: no summary.json there (a hybridgran crosscheck output)")
    # absolute: sections run child processes in other working directories
    out_dir = Path(out_dir).resolve()
    dem_reference = Path(dem_reference).resolve() if dem_reference is not None else None
    ctx = Context(spec, out_dir, dem_reference=dem_reference, peer=peer, workers=workers, scheduler=scheduler,
                  progress=progress, resume=resume)
    ctx.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    meta = {"machine": machine_info(), "versions": versions(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command or f"hybridgran bench --suite {suite} --out {out_dir}"}
    results = {}
    order = [name for name in SECTIONS if not only or name in only]
    # DEM first so that its converged run can serve as the SPH's DEM reference when none was given
    order.sort(key=lambda n: 0 if n == "dem_convergence" else 1)
    if any(name in SPH_SECTIONS for name in order):
        ctx.say("warm-up: compiling the SPH kernels (not timed)")
        meta["jit_warmup"] = warm_up(ctx)
    for name in order:
        t0 = time.perf_counter()
        if name == "sph_convergence" and ctx.dem_reference is None and getattr(ctx, "dem_reference_run", None):
            ctx.dem_reference = ctx.dem_reference_run.out_dir
        try:
            section = SECTIONS[name](ctx) or {}
            status = section.pop("status", "ok") if isinstance(section, dict) else "ok"
            reason = section.pop("reason", "") if isinstance(section, dict) else ""
        except Exception as exc:  # noqa: BLE001 - record and go on with the other sections
            section, status = {}, "failed"
            reason = f"{type(exc).__name__}: {exc}"
            (ctx.out / f"{name}.traceback.txt").write_text(traceback.format_exc())
        ctx.sections[name] = {"status": status, "reason": reason or None, "wall_time_s": time.perf_counter() - t0}
        results[name] = section
    meta["machine"]["load_average_end"] = machine_info()["load_average"]
    data = {"format": FORMAT, "version": VERSION, "suite": suite, "suite_description": spec.description,
            "suite_spec": _spec_dict(spec), "metadata": meta, "tolerance": TOLERANCE,
            "sections": ctx.sections, "rows": ctx.rows, **results,
            "wall_time_s": time.perf_counter() - started}
    from hybridgran.bench.plots import write_figures
    from hybridgran.bench.tables import write_readme_table, write_tables

    data["files"] = {"tables": write_tables(ctx.out, data, getattr(ctx, "stability_rows", [])),
                     "figures": write_figures(ctx.out, data, getattr(ctx, "stability_rows", [])),
                     "readme_table": str(write_readme_table(ctx.out / "README_table.md", data).name)}
    write_json(ctx.out / "bench.json", data)
    return data


def _spec_dict(spec):
    d = asdict(spec)
    return json.loads(json.dumps(d, default=str))
