"""``hybridgran validate``: which SPH law form reproduces the DEM, at what cost.

One run of :func:`validate` runs (or reuses) a grain-size series of DEM cross-checks of each scene
and the SPH collapse of the same scenes once per law form, then compares every run with the DEM
reference of its scene and writes ``validation.json`` and ``validation.html``.

* Cases. Every case is one collapse folder under ``OUT/cases``, named by engine, scene, grain size or
  law form and a content hash of what decides its result (the resolved scene, the materials' values,
  the law file's bytes, the engine); a folder whose record ``<folder>.case.json`` carries the same hash and whose
  finished summary.json exists is reused. Cases run through :func:`hybridgran.sweep.map_cases` (in process
  with ``--jobs 1``, which keeps the wall times of the cost ratio comparable; a process pool, a Dask
  local cluster, or a Dask scheduler address).
* Law forms: the choices of the scene key ``law.form`` read from the scene schema when it runs, so a
  new form is validated as soon as the schema offers it; without that key the solver has one form,
  named :data:`DEFAULT_LAW_FORM`.
* Reference (per scene): with 3 or more grain sizes, each deposit measure extrapolated to the
  channel-to-grain ratio :data:`REFERENCE_RATIO` by a least-squares line in the grain diameter (a
  first-order Richardson extrapolation: the error of the coarse-grained DEM taken proportional to
  d, a stated assumption), with the uncertainty ``sqrt(se² + (q* − q_finest)²)``: the fit's standard
  error at the target and the distance extrapolated, added in quadrature; with fewer sizes, the
  finest DEM run, uncertainty unknown (null). The profiles are always the finest run's (a profile is
  not extrapolated).
* Errors of a run against its scene's reference: ``err_runout_rel`` = (L∞ − L∞,ref)/L∞,ref (signed),
  ``err_angle_deg`` = angle − angle_ref, ``err_profile_l2_t<T>`` the L2 profile difference of
  :func:`hybridgran.reporting.compare.profile_difference` (units of the reference's H0) at the output
  time nearest T (the final profile when the run came to rest before T), and at rest.
* Cost ratio: DEM wall time to rest of the finest grain size over the SPH wall time to rest, both from
  a poured or lattice bed through settling and collapse, measured in this run, per law form; the
  headline is the form with the smallest final-profile error.
* Full resolution: the cost of the DEM at the real beads (200 µm, millions of grains), from the
  measured core-seconds per grain-step of the runs made (see :func:`full_resolution_cost`).
"""

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hybridgran import __version__, sweep
from hybridgran.config.materials import load_materials
from hybridgran.config.scene import SCHEMA
from hybridgran.constitutive.lawfile import default_law_path
from hybridgran.dem import collapse
from hybridgran.errors import InputError, InstabilityError
from hybridgran.io.files import output_folder, write_json
from hybridgran.io.runfolder import load_run
from hybridgran.jit import sources_digest
from hybridgran.reporting.compare import profile_difference

REFERENCE_RATIO = 25.0  # the paper's channel depth over its bead diameter: 5 mm / 200 um
PROFILE_TIMES_S = (0.01, 0.05, 0.1)  # and the final profile
DEFAULT_LAW_FORM = "elastoplastic"  # the solver's one form while the scene schema has no law.form
FULL_RESOLUTION_D_M = 2.0e-4  # the paper's beads
REFERENCE_ENGINE = "lammps"
ERROR_KEYS = (
    "err_runout_rel",
    "err_angle_deg",
    *(f"err_profile_l2_t{t:g}" for t in PROFILE_TIMES_S),
    "err_profile_l2_final",
)
ROW_KEYS = (
    "engine",
    "scene",
    "law_form",
    "grain_diameter_m",
    "spacing_m",
    "n_particles",
    "wall_time_s",
    "runout_m",
    "final_height_m",
    "angle_of_repose_deg",
    *ERROR_KEYS,
)
DEPOSIT_KEYS = ("runout_m", "final_height_m", "angle_of_repose_deg")
# what a law form must reach against the converged DEM (hybridgran's validation targets)
TARGETS = (
    ("final profile <= 0.05 H0", lambda r: r["err_profile_l2_final"] <= 0.05),
    ("angle within 2 deg", lambda r: abs(r["err_angle_deg"]) <= 2.0),
    ("runout within 10 %", lambda r: abs(r["err_runout_rel"]) <= 0.10),
    (
        "0.05 s and 0.1 s profiles <= 0.08 H0",
        lambda r: max(r["err_profile_l2_t0.05"], r["err_profile_l2_t0.1"]) <= 0.08,
    ),
)


@dataclass(frozen=True)
class Preset:
    """What a preset runs: the cross-check preset that sizes the bed (:data:`hybridgran.dem.collapse.PRESETS`),
    the scenes, the DEM grain diameters, the DEM engines and scene overrides applied to every case."""

    dem_preset: str
    scenes: tuple
    diameters: tuple
    dem_engines: tuple = (REFERENCE_ENGINE,)
    overrides: dict = field(default_factory=dict)
    name: str = "custom"


PRESETS = {
    # the cross-check's quick bed (half size, 5 mm channel): 1.75-1.25 mm grains, 2.9-4 across the
    # channel (2 mm grains jam between the front and back walls, hybridgran/dem/collapse.py)
    "quick": Preset("quick", ("one-sided",), (1.75e-3, 1.5e-3, 1.25e-3), name="quick"),
    # the paper bed, both collapses, down to 7 grains across the channel (about 71,000 grains)
    "full": Preset("full", ("one-sided", "two-sided"), (1.25e-3, 1.0e-3, 0.85e-3, 0.7e-3), name="full"),
}


SCENES = tuple(sorted({scene for preset in PRESETS.values() for scene in preset.scenes}))


def preset_for(name, scenes=None):
    """Preset ``name`` with only ``scenes`` (names from its own scenes; ``None``: all of them). The cases
    keep their hashes, so a run of one scene reuses (and is reused by) a run of the whole preset."""
    preset = PRESETS[name]
    if not scenes:
        return preset
    unknown = sorted(set(scenes) - set(preset.scenes))
    if unknown:
        raise InputError(f"--scene {unknown[0]}: preset {name} has the scenes {', '.join(preset.scenes)}")
    return replace(preset, scenes=tuple(s for s in preset.scenes if s in scenes))


# ---- cases --------------------------------------------------------------------------------------
def law_forms():
    """The SPH law forms: the choices of the scene key ``law.form`` (its default alone if it has no
    choices), or :data:`DEFAULT_LAW_FORM` while the schema has no such key."""
    spec = SCHEMA.get("law.form")
    if spec is None:
        return (DEFAULT_LAW_FORM,)
    return tuple(spec.choices) if spec.choices else (str(spec.default),)


def solver_digest():
    """sha256 of the SPH solver's sources (hybridgran/sph and hybridgran/constitutive)."""
    package = Path(__file__).resolve().parent
    return sources_digest(sorted([*(package / "sph").rglob("*.py"), *(package / "constitutive").glob("*.py")]))


def _digest(data):
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def build_cases(preset, out_dir, *, law=None, materials=None, nprocs=1, hostfile=None):
    """The cases of ``preset`` (a name or a :class:`Preset`): one dict each, picklable."""
    preset = PRESETS[preset] if isinstance(preset, str) else preset
    mats = load_materials(materials)
    mats_values = {k: v for k, v in mats.as_dict().items() if k != "source"}
    law_path = Path(law) if law else default_law_path()
    law_hash = hashlib.sha256(Path(law_path).read_bytes()).hexdigest()
    forms = law_forms()
    cases = []
    for scene in preset.scenes:  # the SPH first: minutes, where the DEM series takes hours
        for form in forms:
            overrides = dict(preset.overrides)
            if "law.form" in SCHEMA:
                overrides["law.form"] = form
            case = _case("sph", scene, preset, overrides, form, mats_values, law_hash, out_dir)
            case.update(law_form=form, law=str(law_path))
            cases.append(case)
        for engine in preset.dem_engines:
            for d in preset.diameters:  # coarsest first
                overrides = {**preset.overrides, "dem.grain_diameter_m": d}
                cases.append(_case(engine, scene, preset, overrides, f"d{d * 1e3:g}mm", mats_values, None, out_dir))
    for case in cases:
        case.update(materials=None if materials is None else str(materials), nprocs=int(nprocs))
        case["hostfile"] = None if hostfile is None else str(hostfile)
    return cases


def _case(engine, scene, preset, overrides, tag, mats_values, law_hash, out_dir):
    resolved = collapse.resolve_scene(scene, preset.dem_preset, overrides)
    key = {"engine": engine, "scene": dict(resolved.values), "materials": mats_values, "law": law_hash}
    if engine == "sph":  # a solver that changed gives another result: the run is not reused
        key["solver"] = solver_digest()
    digest = _digest(key)
    return {
        "engine": engine,
        "scene": scene,
        "scene_name": resolved.name,
        "dem_preset": preset.dem_preset,
        "overrides": overrides,
        "law_form": None,
        "hash": digest,
        "dir": str(Path(out_dir) / "cases" / f"{engine}-{resolved.name}-{tag}-{digest[:10]}"),
    }


def run_case(case, rerun=False):
    """Run one case into its folder, or reuse the folder's run when its hash matches; returns
    {'summary': summary.json, 'reused': bool}. A LAMMPS case of the same hash that was stopped after
    its first restart file continues from it (``crosscheck --resume``), so a long series killed at any
    point (a session's end, a batch job's time limit) loses at most one restart interval.
    Module-level so a process pool or Dask can ship it."""
    run_dir = Path(case["dir"])
    record = run_dir.with_name(run_dir.name + ".case.json")  # beside the run folder, which the run owns
    same = not rerun and record.is_file() and json.loads(record.read_text()).get("hash") == case["hash"]
    if same and (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("status") != "partial":
            return {"summary": summary, "reused": True}
    resume = same and case["engine"] == REFERENCE_ENGINE and collapse.has_restart(run_dir)
    write_json(record, case)  # before the run, so that a stopped one is known as this case
    if case["engine"] == "sph":
        from hybridgran.sph.run import run_collapse

        scene = collapse.resolve_scene(case["scene"], case["dem_preset"], case["overrides"])
        try:
            summary = run_collapse(scene, law=case["law"], materials=case["materials"], out_dir=run_dir, overwrite=True)
        except InstabilityError:  # a result of the form: summary.json holds the diagnosis
            summary = json.loads((run_dir / "summary.json").read_text())
    else:
        summary = collapse.run_crosscheck(
            case["engine"],
            case["scene"],
            case["dem_preset"],
            case["overrides"],
            run_dir,
            materials=case["materials"],
            nprocs=case["nprocs"],
            hostfile=case["hostfile"],
            overwrite=not resume,
            resume=resume,
        )
    return {"summary": summary, "reused": False}


def _run_case_fresh(case):
    return run_case(case, rerun=True)


# ---- the reference ------------------------------------------------------------------------------
def extrapolate(diameters, values, d_target):
    """(q at d_target, uncertainty) of a least-squares line q = a + b d through the series; the
    uncertainty is sqrt(se² + (q* − q_finest)²) (see the module docstring)."""
    d = np.asarray(diameters, float)
    q = np.asarray(values, float)
    design = np.column_stack([np.ones_like(d), d])
    coef, *_ = np.linalg.lstsq(design, q, rcond=None)
    at = np.array([1.0, d_target])
    q_star = float(at @ coef)
    se = 0.0
    if len(d) > 2:
        resid = q - design @ coef
        cov = float(resid @ resid) / (len(d) - 2) * np.linalg.inv(design.T @ design)
        se = float(np.sqrt(at @ cov @ at))
    finest = float(q[np.argmin(d)])
    return q_star, float(math.hypot(se, q_star - finest))


def reference(dem_runs, channel_depth_m):
    """The reference deposit of one scene from its DEM runs (CollapseRun, one per grain size): each
    measure extrapolated over the runs that measured it when there are 3 or more, else the finest
    run's (a measure a run could not take, an angle of too few grains, is null there)."""
    runs = sorted(dem_runs, key=lambda r: r.summary["grain_diameter_m"])
    finest = runs[0]
    d_target = channel_depth_m / REFERENCE_RATIO
    out = {
        "scene": finest.summary["scene"],
        "engine": finest.engine,
        "initial_width_m": finest.L0_m,
        "initial_height_m": finest.H0_m,
        "finest_grain_diameter_m": finest.summary["grain_diameter_m"],
        "target_grain_diameter_m": d_target,
        "channel_to_grain_ratio": REFERENCE_RATIO,
        "profiles_from": {"grain_diameter_m": finest.summary["grain_diameter_m"], "dir": str(finest.path)},
        "method": {},
        "uncertainty": {},
        "series": [
            {"grain_diameter_m": r.summary["grain_diameter_m"], **{k: r.measure(k) for k in DEPOSIT_KEYS}} for r in runs
        ],
    }
    for key in DEPOSIT_KEYS:
        measured = [(r.summary["grain_diameter_m"], r.measure(key)) for r in runs if math.isfinite(r.measure(key))]
        if len(measured) >= 3:
            out[key], out["uncertainty"][key] = extrapolate(*zip(*measured), d_target)
            out["method"][key] = (
                f"extrapolated to channel/grain = {REFERENCE_RATIO:g}, first order in d, {len(measured)} sizes"
            )
        else:
            out[key], out["uncertainty"][key] = finest.measure(key), None
            out["method"][key] = f"finest DEM run ({len(measured)} size(s) measured it; extrapolation needs 3)"
    return out


def against_experiments(ref):
    """The reference deposit against the published scalings at its aspect ratio and the paper's angle."""
    from hybridgran.column.experiments import PAPER_ANGLE_OF_REPOSE_DEG, final_height_scaling, runout_scaling

    l0, h0 = ref["initial_width_m"], ref["initial_height_m"]
    a = h0 / l0
    return {
        "aspect_ratio": a,
        "runout_norm": (ref["runout_m"] - l0) / l0,
        "runout_norm_lube2005": runout_scaling(a)[0],
        "runout_norm_lajeunesse2005": runout_scaling(a, "lajeunesse2005")[0],
        "final_height_norm": ref["final_height_m"] / l0,
        "final_height_norm_lube2005": final_height_scaling(a)[0],
        "angle_minus_paper_deg": ref["angle_of_repose_deg"] - PAPER_ANGLE_OF_REPOSE_DEG,
    }


def profile_at(run, t):
    """(x, h) of ``run`` at the output time nearest ``t``; the final profile when ``t`` is past its end."""
    times = run.times
    if t >= times[-1]:
        return run.final_profile
    return run.profiles[float(times[np.argmin(np.abs(times - t))])]


def errors(run, ref, ref_run):
    """A run's errors against its scene's reference deposit and the reference run's profiles."""
    h0 = ref["initial_height_m"]
    out = {
        "err_runout_rel": (run.measure("runout_m") - ref["runout_m"]) / ref["runout_m"],
        "err_angle_deg": run.measure("angle_of_repose_deg") - ref["angle_of_repose_deg"],
    }
    for t in PROFILE_TIMES_S:
        (x, h), (xr, hr) = profile_at(run, t), profile_at(ref_run, t)
        out[f"err_profile_l2_t{t:g}"] = profile_difference(x, h, xr, hr, h0)
    (x, h), (xr, hr) = run.final_profile, ref_run.final_profile
    out["err_profile_l2_final"] = profile_difference(x, h, xr, hr, h0)
    return out


def target_table(rows):
    """For each SPH row compared with a reference: the targets of :data:`TARGETS` it meets and misses
    (a row whose scene has no DEM run yet, in a partial validation, has none)."""
    return [
        {
            "scene": r["scene"],
            "law_form": r["law_form"],
            "met": [] if r["diagnosis"] else [name for name, test in TARGETS if test(r)],
            "missed": [name for name, test in TARGETS if r["diagnosis"] or not test(r)],
        }
        for r in rows
        if r["engine"] == "sph" and (r["diagnosis"] or r["err_profile_l2_final"] is not None)
    ]


def unstable_row(case, summary):
    """The row of a run that stopped with a diagnosed instability: no deposit, its diagnosis."""
    values = dict.fromkeys(ROW_KEYS)
    values.update(engine=case["engine"], scene=case["scene_name"], law_form=case["law_form"])
    values.update(n_particles=summary.get("n_particles"), wall_time_s=summary.get("wall_time_s"))
    return {**values, "diagnosis": summary.get("diagnosis")}


def row(case, run, errs):
    s = run.summary
    resolution = s.get("resolution") or {}
    values = {
        "engine": case["engine"],
        "scene": case["scene_name"],
        "law_form": case["law_form"],
        "grain_diameter_m": s.get("grain_diameter_m") if case["engine"] != "sph" else None,
        "spacing_m": resolution.get("spacing_m") if case["engine"] == "sph" else None,
        "n_particles": s["n_particles"],
        "wall_time_s": s["wall_time_s"],
        **{k: run.measure(k) for k in DEPOSIT_KEYS},
        **errs,
    }
    return {**{k: values[k] for k in ROW_KEYS}, "diagnosis": None}


# ---- cost ---------------------------------------------------------------------------------------
def cost_ratio(rows, scene):
    """DEM time to rest at the finest grain size of ``scene`` over each SPH form's, with both errors."""
    dem = [r for r in rows if r["scene"] == scene and r["engine"] == REFERENCE_ENGINE]
    sph = [r for r in rows if r["scene"] == scene and r["engine"] == "sph" and not r["diagnosis"]]
    if not dem or not sph:
        return None
    finest = min(dem, key=lambda r: r["grain_diameter_m"])
    keys = ("err_runout_rel", "err_angle_deg", "err_profile_l2_final")
    forms = [
        {
            "law_form": r["law_form"],
            "sph_wall_time_s": r["wall_time_s"],
            "ratio": finest["wall_time_s"] / max(r["wall_time_s"], 1e-9),
            "sph_errors": {k: r[k] for k in keys},
        }
        for r in sph
    ]
    best = min(forms, key=lambda f: f["sph_errors"]["err_profile_l2_final"])
    return {
        "definition": "DEM wall time to rest at the finest grain size / SPH wall time to rest (settling and "
        "collapse, both measured in this validate run; the SPH's includes its Numba compilation unless cached)",
        "scene": scene,
        "dem_grain_diameter_m": finest["grain_diameter_m"],
        "dem_n_particles": finest["n_particles"],
        "dem_wall_time_s": finest["wall_time_s"],
        "dem_errors": {k: finest[k] for k in keys},
        "law_form": best["law_form"],
        "sph_wall_time_s": best["sph_wall_time_s"],
        "ratio": best["ratio"],
        "sph_errors": best["sph_errors"],
        "forms": forms,
    }


FULL_RESOLUTION_ASSUMPTIONS = (
    "c = wall time x ranks / (grains x steps, settling and collapse), measured on each DEM run; the full bed's "
    "grains at the decks' packing; dt proportional to d (a fraction of the Rayleigh time); the simulated time of "
    "the largest run scaled by sqrt(H0 ratio) (the collapse's free-fall time); c of the largest run; perfect "
    "parallel scaling across ranks (measured here on one machine only)"
)


def full_resolution_cost(dem_summaries, scene="one-sided", materials=None, d=FULL_RESOLUTION_D_M):
    """The DEM of the full bed of ``scene`` at the beads' size, from the runs' core-seconds per grain-step.

    Measured: c = wall time x ranks / (grains x steps, settling and collapse) of each DEM run. Scaled
    (stated assumptions): grains of the full bed at the decks' packing
    (:func:`hybridgran.dem.collapse.estimated_grains`); dt ∝ d (a fraction of the Rayleigh time,
    :func:`hybridgran.dem.collapse.time_step`); the simulated time of the largest run scaled by
    sqrt(H0_full / H0_run) (the collapse's free-fall time); c of the largest run; perfect parallel
    scaling across ranks (the runs measured it on one machine only)."""
    runs = sorted(dem_summaries, key=lambda s: s["n_particles"])
    if not runs:
        return None
    mats = load_materials(materials)
    measured = [
        {
            "grain_diameter_m": s["grain_diameter_m"],
            "n_particles": s["n_particles"],
            "steps": s["n_steps"] + s["n_settle_steps"],
            "nprocs": s["nprocs"],
            "wall_time_s": s["wall_time_s"],
            "core_s_per_grain_step": s["wall_time_s"]
            * s["nprocs"]
            / (s["n_particles"] * (s["n_steps"] + s["n_settle_steps"])),
        }
        for s in runs
    ]
    largest = runs[-1]
    full = collapse.resolve_scene(scene, "full", {"dem.grain_diameter_m": d})
    grains = collapse.estimated_grains(full, mats)
    simulated_s = (largest["n_steps"] + largest["n_settle_steps"]) * largest["dt_s"]
    simulated_s *= math.sqrt(full.height_m / largest["scene_height_m"])
    steps = simulated_s / collapse.time_step(full, mats)
    core_s = measured[-1]["core_s_per_grain_step"] * grains * steps
    per_grain_step = [m["core_s_per_grain_step"] for m in measured]
    return {
        "grain_diameter_m": d,
        "scene": full.name,
        "grains": grains,
        "steps": steps,
        "simulated_time_s": simulated_s,
        "core_s_per_grain_step": measured[-1]["core_s_per_grain_step"],
        "core_s_per_grain_step_range": [min(per_grain_step), max(per_grain_step)],
        "core_hours": core_s / 3600.0,
        "wall_hours": {str(n): core_s / 3600.0 / n for n in (2, 64, 256, 1024)},
        "assumptions": FULL_RESOLUTION_ASSUMPTIONS,
        "measured": measured,
    }


# ---- stated constants ---------------------------------------------------------------------------
SCENE_CONSTANTS = {
    "sph.hfac": "SPH numerics: smoothing length / spacing (the scene file)",
    "sph.dt_factor": "SPH numerics: time-step safety factor (the scene file)",
    "sph.artificial_viscosity": "SPH numerics: Monaghan alpha (the scene file)",
    "sph.artificial_viscosity_beta": "SPH numerics: Monaghan beta (hybridgran/config/scene.py default)",
    "sph.artificial_stress": "SPH numerics: Gray et al. epsilon (the scene file)",
    "sph.sleep_speed_mps": "SPH numerics: sleep threshold (docs/model.md: 1 mm/s, 1/20 of the at-rest energy)",
    "sph.sleep_after_s": "SPH numerics: time below the sleep speed (hybridgran/config/scene.py default)",
    "sph.density_filter_every": "SPH numerics: steps between density re-estimates of parted and loose particles"
    " (hybridgran/config/scene.py default; LIGGGHTS's fix sph/density/corr example)",
    "sph.settle_damping_per_s": "SPH settling: velocity relaxation (hybridgran/config/scene.py default)",
    "physics.settle_time_s": "SPH settling: longest settling stage (the scene file)",
    "physics.initial_packing": "SPH: packing of the lattice bed (the scene file; the DEM's settled bed is 0.59)",
    "dem.dt_factor": "DEM numerics: time step / Rayleigh time (hybridgran/config/scene.py default)",
}
MATERIAL_CONSTANTS = {
    "youngs_modulus_Pa": "reduced from glass's ~63 GPa so the DEM time step is affordable (materials file)",
    "poisson_ratio": "materials file",
    "restitution": "materials file",
    "friction": "materials file",
    "wall_friction": "materials file",
    "rolling_friction": "a stand-in for bead shape, not a measured property (materials file)",
    "rolling_reference_stress_Pa": "stated assumption: the middle of the bed's stresses (materials file)",
    "size_spread": "materials file",
}


def stated_constants(scene, materials=None):
    """Every constant of the runs that comes from neither the DEM calibration nor the paper, with its
    source: the SPH and DEM numerics of the scene, the contact constants of the materials file, and
    this module's own assumptions."""
    mats = load_materials(materials)
    out = [{"name": k, "value": scene.values[k], "source": v} for k, v in SCENE_CONSTANTS.items() if k in scene.values]
    out += [{"name": f"materials.{k}", "value": getattr(mats, k), "source": v} for k, v in MATERIAL_CONSTANTS.items()]
    out += [
        {
            "name": "dem.grain_diameter_m (series)",
            "value": "see rows",
            "source": "coarse-grained DEM: grains scaled up "
            "from the beads so the run fits (hybridgran/dem/collapse.py)",
        },
        {"name": "reference extrapolation", "value": "first order in d", "source": "assumption of this module"},
        {
            "name": "collapse.ASSUMED_PACKING",
            "value": collapse.ASSUMED_PACKING,
            "source": "sizes the DEM runs before "
            "they start and the full-resolution estimate (hybridgran/dem/collapse.py)",
        },
    ]
    return out


# ---- the front door -----------------------------------------------------------------------------
def validate(
    preset="quick",
    out_dir="validation",
    *,
    law=None,
    materials=None,
    nprocs=1,
    hostfile=None,
    jobs=1,
    scheduler=None,
    rerun=False,
    log=print,
):
    """Run (or reuse) every case of ``preset``, compare, and write OUT/validation.json and
    OUT/validation.html; return the validation dict. Both files are rewritten as each case finishes
    (``status`` "partial", the cases still to run under ``pending``), so a series stopped after hours
    leaves the comparison of what it finished."""
    out_dir = output_folder(out_dir)
    spec = PRESETS[preset] if isinstance(preset, str) else preset
    cases = build_cases(spec, out_dir, law=law, materials=materials, nprocs=nprocs, hostfile=hostfile)
    log(f"{len(cases)} cases ({', '.join(Path(c['dir']).name for c in cases)})")
    finished = [None] * len(cases)
    setting = {"jobs": int(jobs), "scheduler": None, "materials": materials, "loaded": {}}

    def heard(i, result):
        finished[i] = result
        if any(r is None for r in finished):
            compare(spec, cases, finished, out_dir, **setting)

    function = _run_case_fresh if rerun else run_case
    results, setting["scheduler"] = sweep.map_cases(function, cases, jobs, scheduler, on_result=heard)
    return compare(spec, cases, results, out_dir, **setting)


def compare(spec, cases, results, out_dir, *, jobs, scheduler, materials=None, loaded=None):
    """validation.json and validation.html of the cases with a result (``results[i]``: run_case's dict, or
    None while case i has not finished); returns the validation dict. ``loaded``: the runs read so far,
    by folder, kept between the calls of one validate (each finished case is read once)."""
    from hybridgran.reporting.validation_page import write_page

    loaded = {} if loaded is None else loaded
    done = [(c, res) for c, res in zip(cases, results) if res is not None]
    for c, res in done:
        if c["dir"] not in loaded:
            loaded[c["dir"]] = load_run(c["dir"]) if res["summary"].get("status") != "unstable" else None
    runs = [loaded[c["dir"]] for c, _ in done]
    references, ref_runs = _references(spec, done, runs)
    rows = [_row(c, res, r, references, ref_runs) for (c, res), r in zip(done, runs)]
    first = cases[0]["scene_name"]
    dem_summaries = [r.summary for (c, _), r in zip(done, runs) if c["engine"] == REFERENCE_ENGINE and r is not None]
    pending = [Path(c["dir"]).name for c, res in zip(cases, results) if res is None]
    result = {
        "preset": spec.name,
        "scenes": list(spec.scenes),
        "status": "partial" if pending else "complete",
        "pending": pending,
        "hybridgran": __version__,
        "law_forms": list(law_forms()),
        "rows": rows,
        "reference": references.get(first),
        "references": references,
        "cost_ratio": cost_ratio(rows, first),
        "targets": target_table(rows),
        "full_resolution_cost": full_resolution_cost(dem_summaries, cases[0]["scene"], materials)
        if dem_summaries
        else None,
        "profile_times_s": list(PROFILE_TIMES_S),
        "stated_constants": stated_constants(
            collapse.resolve_scene(cases[0]["scene"], spec.dem_preset, spec.overrides), materials
        ),
        "scheduler": scheduler,
        "jobs": int(jobs),
        "timing_note": None if int(jobs) == 1 else f"{jobs} cases ran side by side: their wall times share the cores",
        "cases": [{**c, "reused": res["reused"], "at_rest": res["summary"].get("at_rest")} for c, res in done],
    }
    write_json(out_dir / "validation.json", result)
    write_page(out_dir / "validation.html", result, [r for r in runs if r is not None])
    return result


def _row(case, res, run, references, ref_runs):
    """A case's row: its diagnosis where it stopped, no errors while its scene has no DEM run yet."""
    if run is None:
        return unstable_row(case, res["summary"])
    scene = case["scene_name"]
    if scene not in references:
        return row(case, run, dict.fromkeys(ERROR_KEYS))
    return row(case, run, errors(run, references[scene], ref_runs[scene]))


def _references(spec, done, runs):
    """Per scene with a DEM run: (its reference deposit, its finest DEM run)."""
    by_scene, sources = {}, {}
    for (case, _), run in zip(done, runs):
        if run is not None and case["engine"] == REFERENCE_ENGINE:
            by_scene.setdefault(case["scene_name"], []).append(run)
            sources[case["scene_name"]] = case["scene"]
    references, ref_runs = {}, {}
    for name, dem_runs in by_scene.items():
        depth = collapse.resolve_scene(sources[name], spec.dem_preset, spec.overrides).depth_m
        ref_runs[name] = min(dem_runs, key=lambda r: r.summary["grain_diameter_m"])
        references[name] = reference(dem_runs, depth)
        references[name]["experiments"] = against_experiments(references[name])
    return references, ref_runs
