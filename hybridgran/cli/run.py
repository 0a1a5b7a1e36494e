"""``hybridgran run``: the whole default pipeline (:mod:`hybridgran.pipeline`) in one command."""

from pathlib import Path

from hybridgran import engines, pipeline


def add_cli(sub):
    p = sub.add_parser(
        "run",
        help="the default pipeline: calibrate -> SPH collapse -> DEM cross-check -> report",
        description="Runs the quick calibration, the one-sided SPH collapse with the law it "
        "fitted, the quick LAMMPS cross-check and the report (about 3 min on 2 cores).",
    )
    p.add_argument("--out", type=Path, default=Path("hybridgran_run"), help="output folder")
    p.add_argument("--scene", default="one-sided", help="one-sided, two-sided or a scene TOML")
    p.add_argument("--engine", default="lammps", choices=engines.ENGINES, help="DEM cross-check engine")
    p.set_defaults(func=handler)


def handler(args):
    report = pipeline.run_pipeline(args.out, scene=args.scene, engine=args.engine)
    print(f"report: {report}")
