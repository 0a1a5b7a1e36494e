"""Converged direct-DEM collapse in both engines, side by side (and beside an SPH run if given).

Runs ``hybridgran crosscheck --preset full`` (grains of ``hybridgran.dem.collapse.FULL_GRAIN_DIAMETER_M``,
the size ``workflows/dem_grain_convergence.py`` found converged) for LAMMPS and LIGGGHTS on each
scene, then writes the comparison report (``hybridgran report``) of all runs.

    python workflows/dem_collapse_converged.py --out runs/dem_full --np 2
    python workflows/dem_collapse_converged.py --out runs/dem_full --scenes one-sided two-sided \\
        --sph runs/sph_one_sided
    python workflows/dem_collapse_converged.py --smoke --out dem_full     # tiny, seconds

OUT/<engine>_<scene>/ holds each cross-check (summary.json, profiles.csv, VTU, figures, dumps);
OUT/report/report.html the comparison; OUT/dem_full.json the table printed at the end. The paper
bed at 1 mm grains (about 25,000 grains, ~170,000 steps) takes of the order of half an hour per
engine on 2 cores.
"""

import argparse
import sys
from pathlib import Path

from hybridgran.dem.collapse import FULL_GRAIN_DIAMETER_M, run_crosscheck
from hybridgran.io.files import write_json

SMOKE = {
    "column.width_m": 0.016,
    "column.height_m": 0.012,
    "domain.length_m": 0.06,
    "dem.grain_diameter_m": 2.5e-3,
    "dem.t_end_s": 0.3,
    "output.vtu": False,
}
KEYS = (
    "grain_diameter_m",
    "n_particles",
    "n_steps",
    "wall_time_s",
    "runout_m",
    "final_height_m",
    "angle_of_repose_deg",
    "n_scattered",
    "at_rest",
)


def run_all(out, scenes, engines, *, preset="full", overrides=None, nprocs=1, sph_dirs=(), log=print):
    out = Path(out)
    rows, dirs = [], list(sph_dirs)
    for scene in scenes:
        for engine in engines:
            run_dir = out / f"{engine}_{scene}"
            s = run_crosscheck(engine, scene, preset, overrides, run_dir, nprocs=nprocs, overwrite=True)
            rows.append({"engine": engine, "scene": scene, **{k: s[k] for k in KEYS}})
            dirs.append(run_dir)
            log(
                f"{engine} {scene}: {s['n_particles']} grains of {s['grain_diameter_m'] * 1e3:g} mm, "
                f"{s['n_steps']} steps, {s['wall_time_s']:.0f} s; runout {s['runout_m'] * 1e3:.1f} mm, "
                f"final height {s['final_height_m'] * 1e3:.1f} mm, angle {s['angle_of_repose_deg']:.1f} deg"
            )
    write_json(out / "dem_full.json", {"preset": preset, "overrides": overrides or {}, "runs": rows})
    from hybridgran.reporting.html import build_report

    path = build_report(dirs, out / "report")
    log(str(path))
    return rows, path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scenes", nargs="+", default=["one-sided"])
    p.add_argument("--engines", nargs="+", default=["lammps", "liggghts"], choices=("lammps", "liggghts"))
    p.add_argument("--np", type=int, default=1)
    p.add_argument("--sph", nargs="*", default=[], help="SPH collapse output folders to put beside them")
    p.add_argument("--smoke", action="store_true", help="a tiny column of 2.5 mm grains")
    args = p.parse_args(argv)
    preset, overrides = ("quick", dict(SMOKE)) if args.smoke else ("full", None)
    if not args.smoke:
        print(f"full preset: {FULL_GRAIN_DIAMETER_M * 1e3:g} mm grains", flush=True)
    run_all(
        args.out,
        args.scenes,
        args.engines,
        preset=preset,
        overrides=overrides,
        nprocs=args.np,
        sph_dirs=args.sph,
        log=lambda m: print(m, flush=True),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
