"""``hybridgran crosscheck``: the same collapse run directly with DEM (LAMMPS or LIGGGHTS)."""

import argparse
import json
import sys
import time

from hybridgran import engines
from hybridgran.cli.options import add_hostfile, add_np, add_out, add_runner_options, add_set, plain
from hybridgran.dem import batch, collapse
from hybridgran.io import runlog
from hybridgran.io.console import quiet_wanted


def _progress_printer(engine, stream=sys.stderr):
    state = {"last": 0.0}

    def progress(stage, t_s):
        now = time.monotonic()
        if now - state["last"] >= 2.0:
            state["last"] = now
            print(f"\r[{engine}] {stage:<9s} t = {t_s:7.3f} s", end="", file=stream, flush=True)

    return progress


def handler(args):
    scene = collapse.resolve_scene(args.scene, args.preset, args.set or None)
    if args.dry_run:
        from hybridgran.cli import estimates
        from hybridgran.config.materials import load_materials

        variables = collapse.deck_variables(scene, load_materials(args.materials), args.engine)
        inputs = {"engine": args.engine, "preset": args.preset, **dict(scene.values)}
        inputs.update({f"deck variable {k}": v for k, v in variables.items()})
        estimates.print_dry_run("crosscheck", inputs, estimates.dem(scene, args.np))
        return 0
    if args.write_batch:
        path = batch.write_slurm(
            args.engine,
            args.scene,
            args.preset,
            args.set or None,
            args.out,
            materials=args.materials,
            nprocs=args.np,
            hostfile=args.hostfile,
            tasks_per_node=args.tasks_per_node,
            overwrite=args.overwrite,
        )
        print(f"{path}: submit with 'sbatch {path}' (or run it with bash)")
        return 0
    from hybridgran.cli import estimates
    from hybridgran.config.materials import load_materials

    grains, memory, wall = estimates.dem_cost(scene, load_materials(args.materials), args.np)
    estimates.check_machine(f"cross-check of {scene.name} ({grains:,.0f} grains placed)", memory, wall, args.yes)
    runlog.log_values(dict(scene.values), "scene")
    quiet = quiet_wanted()
    with runlog.stage(f"DEM collapse ({args.engine})"):
        try:
            summary = collapse.run_crosscheck(
                args.engine,
                args.scene,
                args.preset,
                args.set or None,
                args.out,
                materials=args.materials,
                nprocs=args.np,
                progress=None if quiet else _progress_printer(args.engine),
                hostfile=args.hostfile,
                overwrite=args.overwrite,
                resume=args.resume,
            )
        finally:
            if not quiet:
                print(file=sys.stderr)  # ends the progress line, before any message
    runlog.log_values(summary)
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
    print(args.out / "summary.json")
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
    add_np(p)
    add_hostfile(p)
    p.add_argument(
        "--write-batch",
        choices=("slurm",),
        default=None,
        help="write OUT/crosscheck.slurm (a batch script that runs this cross-check; bash runs it too) and run nothing",
    )
    p.add_argument(
        "--tasks-per-node",
        type=int,
        default=batch.TASKS_PER_NODE,
        metavar="N",
        help="with --write-batch: MPI ranks a node",
    )
    add_out(p, "crosscheck")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier cross-check in OUT: remove the files it wrote (and only those) first",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="LAMMPS: continue the cross-check in OUT from its last restart file (OUT/dem/restart.a|b)",
    )
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True)
    return p
