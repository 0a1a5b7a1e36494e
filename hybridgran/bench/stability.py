"""Numerical-stability stress test of the SPH collapse: a sweep over time-step safety factor x
resolution x aspect ratio x initial packing x law stiffness (+ long runs and disordered starts),
every case classified as

* ``stable``: exit 0, summary.json and profiles.csv present, no NaN/inf in any output table, the
  deposit measures present;
* ``unstable-diagnosed``: the solver stopped with :class:`hybridgran.errors.InstabilityError` (its
  one-line diagnosis is kept);
* ``crashed``: anything else: another exception, a NaN in an output, a missing file, or no result
  within the case's timeout (a hang; the case's process group is killed).

Each case is a child process (``hybridgran collapse``), so a hang or a hard crash is contained. The
cases are independent and run through :mod:`hybridgran.sweep` (a Dask cluster given by its address,
so a sweep scales past one machine, the output folder then on a shared filesystem; a Dask local
cluster; or a process pool).

The stability margin of the default time-step rule: for every group of cases that differ only in
the safety factor, the largest factor that is stable with every smaller tested factor stable too;
the margin is the smallest of these over the groups divided by the default factor (a lower bound,
``margin_censored``, when every tested factor of a group was stable).
"""

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

from hybridgran.bench.runs import collect_result, hybridgran_command, non_finite_outputs, run_child, settings_args
from hybridgran.io.files import read_json, write_json

CLASSES = ("stable", "unstable-diagnosed", "crashed")
REQUIRED_SUMMARY_NUMBERS = ("n_particles", "n_steps", "runout_m", "final_height_m")


@dataclass(frozen=True)
class StabilityGrid:
    """The sweep: ``dt_factors`` against each other axis in turn (the others at their defaults), and
    the full dt x spacing grid. Values: spacing in m, aspect ratio H0/L0, packing fraction, a factor
    on the law's A1..A3. ``long_factor``: t_end of the long runs over the collapse time (0: none);
    ``disorder``: relative random displacement of the initial lattice (0: none)."""

    dt_factors: tuple
    spacings: tuple
    aspect_ratios: tuple = ()
    packings: tuple = ()
    stiffness: tuple = ()
    default_spacing: float = None
    default_aspect: float = None
    default_packing: float = 0.6
    long_factor: float = 0.0
    disorder: float = 0.0
    timeout_s: float = 120.0


@dataclass
class Case:
    """One stability case: the ``--set`` settings of the scene, a law stiffness factor and what axis
    it belongs to (for the map)."""

    label: str
    settings: dict
    stiffness: float = 1.0
    axis: str = "dt x spacing"
    params: dict = field(default_factory=dict)
    timeout_s: float = 120.0


def collapse_time_s(height_m, gravity=9.81):
    """Characteristic collapse time of a column, t_c = sqrt(2 H0 / g) (free-fall time of its top;
    experiments come to rest within about 3 t_c: Lajeunesse et al. 2004, Phys. Fluids 16, 2371)."""
    return math.sqrt(2.0 * height_m / gravity)


def build_cases(grid, base_settings, width_m, height_m):
    """The list of :class:`Case` of a grid around a base scene (its ``--set`` settings)."""
    cases = {}
    spacing0 = grid.default_spacing or grid.spacings[0]
    aspect0 = grid.default_aspect or height_m / width_m

    def add(
        axis,
        dt,
        spacing=spacing0,
        aspect=aspect0,
        packing=grid.default_packing,
        stiffness=1.0,
        long=False,
        disorder=0.0,
    ):
        s = dict(base_settings)
        height = aspect * width_m
        s["sph.dt_factor"] = float(dt)
        s["sph.spacing_m"] = float(spacing)
        s["column.height_m"] = float(height)
        s["physics.initial_packing"] = float(packing)
        s["domain.length_m"] = max(float(base_settings.get("domain.length_m", 0.0)), width_m * (2.0 + 3.0 * aspect))
        if long:
            t_end = grid.long_factor * collapse_time_s(height)
            s["sph.t_end_s"] = float(t_end)
            s["sph.output_interval_s"] = float(t_end / 10.0)
        label = (
            f"dt{dt:g}_dx{spacing * 1e3:.3g}mm_a{aspect:g}_phi{packing:g}_k{stiffness:g}"
            + ("_long" if long else "")
            + (f"_dis{disorder:g}" if disorder else "")
        )
        params = {
            "dt_factor": float(dt),
            "spacing_m": float(spacing),
            "aspect_ratio": float(aspect),
            "initial_packing": float(packing),
            "law_stiffness": float(stiffness),
            "long_run": bool(long),
            "disorder": float(disorder),
        }
        timeout = grid.timeout_s * (max(1.0, grid.long_factor / 2.0) if long else 1.0)
        if label not in cases:
            cases[label] = Case(label, s, stiffness, axis, params, timeout)

    for dt in grid.dt_factors:
        for spacing in grid.spacings:
            add("dt x spacing", dt, spacing=spacing)
        for aspect in grid.aspect_ratios:
            add("dt x aspect ratio", dt, aspect=aspect)
        for packing in grid.packings:
            add("dt x initial packing", dt, packing=packing)
        for stiffness in grid.stiffness:
            add("dt x law stiffness", dt, stiffness=stiffness)
        if grid.long_factor:
            add("dt x long run", dt, long=True)
        if grid.disorder:
            add("dt x disordered start", dt, disorder=grid.disorder)
    return list(cases.values())


def scaled_law(factor, out_path, law_path=None):
    """Write a copy of a law file with A1..A3 (the normal-stress terms, i.e. the stiffness) scaled by
    ``factor`` on every branch; returns the path. ``law_path`` None: the embedded default law."""
    from hybridgran.constitutive.lawfile import Law, default_law_path

    data = copy.deepcopy(read_json(law_path or default_law_path()))
    for branch in data["branches"].values():
        for key in ("A1", "A2", "A3"):
            branch[key]["c"] = [[factor * v for v in row] for row in branch[key]["c"]]
    data["description"] = f"{data.get('description', '')} [stiffness A1..A3 x {factor:g} for the stability sweep]"
    Law(data)  # validate
    return write_json(out_path, data)


def run_case(case, scene, root, law_path=None):
    """Run and classify one case (module-level so that a process pool or Dask can ship it)."""
    out_dir = Path(root) / case.label
    law = None
    if case.stiffness != 1.0 or law_path is not None:
        law = scaled_law(case.stiffness, out_dir / "law.json", law_path)
    settings = dict(case.settings)
    if case.params.get("disorder"):
        settings.update({"sph.initial_disorder": case.params["disorder"], "sph.seed": 1})
    if case.params.get("long_run"):
        settings["sph.stop_at_rest"] = False  # look for slow drift after the deposit has stopped
    cli = ["collapse", "--scene", scene, *settings_args(settings), "--out", str(out_dir), "--overwrite"]
    if law is not None:
        cli += ["--law", str(law)]
    argv = hybridgran_command(*cli)
    rc, wall, text = run_child(argv, out_dir, case.timeout_s, threads=1)
    result = collect_result(case.label, out_dir, rc, wall, text)
    return classify(case, result)


def classify(case, result):
    """A row of the stability table from a :class:`~hybridgran.bench.runs.RunResult`."""
    row = {
        "label": case.label,
        "axis": case.axis,
        **case.params,
        "wall_time_s": result.wall_time_s,
        "status": None,
        "reason": result.message,
        "n_steps": None,
        "n_particles": None,
    }
    if result.status == "unstable-diagnosed":
        row["status"] = "unstable-diagnosed"
    elif result.status == "timeout":
        row["status"], row["reason"] = "crashed", f"hang: no result within {case.timeout_s:g} s"
    elif result.status != "ok":
        row["status"] = "crashed"
        row["reason"] = f"exit {result.returncode}: {result.message}"
    else:
        bad = non_finite_outputs(result.out_dir)
        missing = [k for k in REQUIRED_SUMMARY_NUMBERS if result.value(k) is None]
        if bad:
            row["status"], row["reason"] = "crashed", "non-finite values in " + ", ".join(bad)
        elif result.profile is None:
            row["status"], row["reason"] = "crashed", result.message or "no profile"
        elif missing:
            row["status"], row["reason"] = "crashed", "summary.json lacks " + ", ".join(missing)
        else:
            row["status"], row["reason"] = "stable", ""
    row["n_steps"] = result.value("n_steps")
    row["n_particles"] = result.value("n_particles")
    row["runout_m"] = result.value("runout_m")
    row["at_rest"] = result.summary.get("at_rest") if result.summary else None
    return row


def _run_packed(args):
    case, scene, root, law_path = args
    return run_case(case, scene, root, law_path)


def map_cases(cases, scene, root, workers=2, law_path=None, scheduler=None):
    """Run every case through :func:`hybridgran.sweep.map_cases`; returns (rows in the order of
    ``cases``, name of the scheduler used). scheduler: None, 'pool' or a Dask scheduler address."""
    from hybridgran import sweep

    jobs = [(case, scene, str(root), law_path) for case in cases]
    return sweep.map_cases(_run_packed, jobs, workers=workers, scheduler=scheduler)


def stability_margin(rows, default_dt):
    """(margin or None, censored, largest stable factor per group, reason) — see the module docstring."""
    groups = {}
    for row in rows:
        key = tuple(
            (k, row[k])
            for k in ("spacing_m", "aspect_ratio", "initial_packing", "law_stiffness", "long_run", "disorder")
        )
        groups.setdefault(key, []).append(row)
    best, censored = {}, False
    for key, group in groups.items():
        group = sorted(group, key=lambda r: r["dt_factor"])
        stable_max = None
        for row in group:
            if row["status"] != "stable":
                break
            stable_max = row["dt_factor"]
        else:
            censored = censored or stable_max is not None
        best[_group_label(key)] = stable_max
    values = [v for v in best.values() if v is not None]
    if not values or len(values) < len(best):
        return None, False, best, "a group is unstable at its smallest tested safety factor"
    return min(values) / default_dt, censored, best, ""


def _group_label(key):
    d = dict(key)
    return (
        f"dx={d['spacing_m'] * 1e3:.3g}mm a={d['aspect_ratio']:g} phi={d['initial_packing']:g} "
        f"k={d['law_stiffness']:g}"
        + (" long" if d["long_run"] else "")
        + (f" disorder={d['disorder']:g}" if d["disorder"] else "")
    )


def summarise(rows, default_dt):
    counts = {c: sum(1 for r in rows if r["status"] == c) for c in CLASSES}
    margin, censored, per_group, why = stability_margin(rows, default_dt)
    return {
        "counts": counts,
        "n_cases": len(rows),
        "default_dt_factor": default_dt,
        "margin": margin,
        "margin_censored": censored,
        "margin_reason": why or None,
        "largest_stable_dt_factor": per_group,
        "target": "0 crashed; the default dt factor inside the stable region with a stated margin",
        "crashed_cases": [{"label": r["label"], "reason": r["reason"]} for r in rows if r["status"] == "crashed"],
    }
