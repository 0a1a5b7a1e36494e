"""``hybridgran run``: the whole default pipeline (hybridgran.pipeline) in one command."""

from hybridgran import engines, pipeline
from hybridgran.cli.options import add_out, add_runner_options


def add_cli(sub):
    p = sub.add_parser(
        "run",
        help="the default pipeline: calibrate -> SPH collapse -> DEM cross-check -> report",
        description="Runs the quick calibration, the SPH collapse of the scene (quick size) with the law it "
        "fitted, the quick DEM cross-check of the same bed and the report, each in a folder under --out "
        "(measured: about 3 min on 2 cores; docs/measurements.md).",
    )
    add_out(p, "run")
    p.add_argument("--scene", default="one-sided", help="one-sided, two-sided or a scene TOML")
    p.add_argument("--engine", default="lammps", choices=engines.ENGINES, help="DEM cross-check engine")
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True, log_engines=("lammps",))  # the calibration runs LAMMPS


def handler(args):
    if args.dry_run:
        from hybridgran.cli import estimates
        from hybridgran.dem.collapse import resolve_scene

        scene = resolve_scene(args.scene, "quick")
        sph, dem = estimates.sph(scene), estimates.dem(scene, 1)
        inputs = {"calibration preset": "quick", "engine": args.engine, **dict(scene.values)}
        rows = {f"SPH {k}": v for k, v in sph.items()} | {f"DEM {k}": v for k, v in dem.items()}
        estimates.print_dry_run("run", inputs, rows | estimates.pipeline())
        return 0
    report = pipeline.run_pipeline(args.out, scene=args.scene, engine=args.engine)
    print(f"report: {report}")
