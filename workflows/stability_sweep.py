"""The SPH numerical-stability stress test on its own: time-step safety factor x resolution x aspect
ratio (0.5-4) x initial packing (0.52-0.62) x law stiffness (A1..A3 scaled), long runs (10 collapse
times, no stop at rest) and disordered starts; every case classified stable / unstable-diagnosed /
crashed (see hybridgran.bench.stability). Cases run through Dask (a local cluster, or --scheduler
ADDRESS for a cluster across machines; the output folder must then be shared) when dask.distributed
is installed, else a process pool.

    python workflows/stability_sweep.py --out runs/stability                 # the full sweep
    python workflows/stability_sweep.py --out runs/stability --scheduler tcp://head:8786
    python workflows/stability_sweep.py --smoke --out stability          # 4 tiny cases

Writes OUT/stability.json (cases, counts, margin of the default dt factor), OUT/stability.csv and
OUT/stability_map.png.
"""

import argparse
import sys
from dataclasses import asdict, replace
from pathlib import Path

SMOKE = {
    "dt_factors": (1.0, 3.0),
    "spacings": (2.5e-3,),
    "aspect_ratios": (2.0,),
    "packings": (),
    "stiffness": (),
    "long_factor": 0.0,
    "disorder": 0.0,
    "timeout_s": 120.0,
}


def run_sweep(out, *, smoke=False, scene="one-sided", workers=2, scheduler=None, grid_overrides=None):
    from hybridgran.bench.plots import stability_map
    from hybridgran.bench.stability import build_cases, map_cases, summarise
    from hybridgran.bench.suite import SUITES
    from hybridgran.bench.tables import write_tables
    from hybridgran.config.scene import load_scene
    from hybridgran.io.files import write_json

    suite = SUITES["smoke" if smoke else "full"]
    grid = suite.stability if not smoke else replace(suite.stability, **SMOKE)
    grid = replace(grid, **(grid_overrides or {}))
    if grid.default_spacing is None:
        grid = replace(grid, default_spacing=grid.spacings[0])
    settings = suite.stability_settings
    base = load_scene(scene, settings)
    cases = build_cases(grid, settings, base.width_m, base.height_m)
    out = Path(out)
    print(f"{len(cases)} cases", file=sys.stderr)
    rows, scheduler_name = map_cases(cases, scene, out / "cases", workers=workers, scheduler=scheduler)
    summary = summarise(rows, suite.default_dt_factor)
    summary.update(scheduler=scheduler_name, grid=asdict(grid), scene=scene, settings=settings, cases=rows)
    write_json(out / "stability.json", summary)
    write_tables(out, {"rows": []}, rows)
    stability_map(rows, suite.default_dt_factor, out / "stability_map.png")
    return summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--scene", default="one-sided")
    p.add_argument("--jobs", type=int, default=2, help="cases run side by side")
    p.add_argument("--scheduler", help="Dask scheduler address, or 'pool' for a process pool")
    args = p.parse_args(argv)
    s = run_sweep(args.out, smoke=args.smoke, scene=args.scene, workers=args.jobs, scheduler=args.scheduler)
    c = s["counts"]
    print(
        f"{s['n_cases']} cases: {c['stable']} stable, {c['unstable-diagnosed']} unstable-diagnosed, "
        f"{c['crashed']} crashed; margin of dt factor {s['default_dt_factor']:g}: "
        f"{'>= ' if s['margin_censored'] else ''}{s['margin']} ({s['scheduler']})"
    )
    for case in s["crashed_cases"]:
        print(f"crashed: {case['label']}: {case['reason']}")
    return 1 if c["crashed"] else 0


if __name__ == "__main__":
    sys.exit(main())
