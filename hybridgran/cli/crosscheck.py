"""``hybridgran crosscheck``: the same collapse run directly with DEM (LAMMPS or LIGGGHTS)."""

import argparse
import json
import sys
import time
from pathlib import Path

from hybridgran import engines
from hybridgran.cli.options import add_set, plain
from hybridgran.dem import collapse


def _progress_printer(engine, stream=sys.stderr):
    state = {"last": 0.0}

    def progress(stage, t_s):
        now = time.monotonic()
        if now - state["last"] >= 2.0:
            state["last"] = now
            print(f"\r[{engine}] {stage:<9s} t = {t_s:7.3f} s", end="", file=stream, flush=True)

    return progress


def handler(args):
    try:
        summary = collapse.run_crosscheck(
            args.engine,
            args.scene,
            args.preset,
            args.set or None,
            args.out,
            materials=args.materials,
            nprocs=args.np,
            progress=_progress_printer(args.engine),
            overwrite=args.overwrite,
        )
    finally:
        print(file=sys.stderr)  # ends the progress line, before any message
    keys = (
        "engine",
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
    print(json.dumps({k: summary.get(k) for k in keys}, indent=1))
    print(Path(args.out) / "summary.json")
    return 0


def add_cli(subparsers):
    p = subparsers.add_parser(
        "crosscheck",
        help="direct-DEM collapse in LAMMPS or LIGGGHTS, in the SPH collapse's formats",
        description=plain(collapse.__doc__.split("\n\n")[0]),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="presets: quick = the scene at half size with 1.5 mm grains (CI-sized); full = "
        f"{collapse.FULL_GRAIN_DIAMETER_M * 1e3:g} mm grains (converged). --set keys: section.key=value "
        "of the scene schema, e.g. dem.grain_diameter_m=1.5e-3 column.height_m=0.03.",
    )
    p.add_argument("--engine", required=True, choices=engines.ENGINES)
    p.add_argument("--scene", default="one-sided", help="one-sided | two-sided | a scene TOML")
    p.add_argument("--preset", default="quick", choices=sorted(collapse.PRESETS))
    add_set(p, "dem.grain_diameter_m=1.5e-3")
    p.add_argument("--materials", default=None, help="materials TOML (default: glass beads)")
    p.add_argument("--np", type=int, default=1, help="MPI ranks (LAMMPS: the wheel's mpich; LIGGGHTS: OpenMPI)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier cross-check in OUT: remove the files it wrote (and only those) first",
    )
    p.set_defaults(func=handler)
    return p
