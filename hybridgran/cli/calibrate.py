"""``hybridgran calibrate``: DEM shear cell -> states.csv, law.json, summary.json, figures."""

from pathlib import Path

from hybridgran.cli.options import add_jobs, add_np, add_out, add_runner_options


def add_cli(sub):
    p = sub.add_parser(
        "calibrate",
        help="run the DEM shear cell (LAMMPS) and fit the A1..A6 law",
        description="Shear-cell calibration: settle, remove grains, compress, shear at Vs, "
        "unload; Kotake stress and integrated strains in the measurement cell; "
        "A1..A6 solved per state and fitted (stress in Pa, strain dimensionless).",
    )
    p.add_argument(
        "--preset",
        default="quick",
        choices=["quick", "paper"],
        help="quick: CI-sized (about 2 min on 2 cores); paper: the paper's protocol (Vs = 1 mm/s, about 25 min)",
    )
    p.add_argument(
        "--packing", default="settled,remove5,remove7", help="comma list of initial packings: settled, remove5, remove7"
    )
    p.add_argument("--materials", type=Path, help="materials TOML (default: packaged glass beads)")
    p.add_argument("--seed", type=int, default=12345, help="RNG seed of placement, sizes and removal")
    add_jobs(p, "packings", default=2)
    add_np(p)
    p.add_argument("--velocity", type=float, help="override Vs, m/s")
    p.add_argument("--natoms", type=int, help="override the number of grains placed")
    add_out(p, "calibrate")
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True, log_engines=("lammps",))


def handler(args):
    from hybridgran.config.materials import load_materials
    from hybridgran.dem.shearcell import PRESETS, calibrate
    from hybridgran.io import runlog

    overrides = {}
    if args.velocity is not None:
        overrides["velocity_mps"] = args.velocity
    if args.natoms is not None:
        overrides["natoms"] = args.natoms
    packings = tuple(p.strip() for p in args.packing.split(",") if p.strip())
    if args.dry_run:
        from dataclasses import asdict

        from hybridgran.cli import estimates

        preset = {**asdict(PRESETS[args.preset]), **overrides}
        inputs = {"packings": ", ".join(packings), "seed": args.seed, **{f"preset {k}": v for k, v in preset.items()}}
        estimates.print_dry_run(
            "calibrate", inputs, estimates.calibration(args.preset, packings, args.jobs, preset["natoms"])
        )
        return 0
    with runlog.stage("shear-cell calibration"):
        summary = calibrate(
            args.preset,
            packings,
            args.out,
            materials=load_materials(args.materials),
            seed=args.seed,
            jobs=args.jobs,
            nprocs=args.np,
            overrides=overrides,
        )
    runlog.log_values(summary)
    for name, info in summary["packings"].items():
        print(
            f"{name}: packing fraction {info['packing_fraction_initial']:.3f}, steady tau/P "
            f"{info['steady_tau_over_P']:.3f}, inertial number {info['inertial_number']:.2e}"
        )
    print(f"law written to {summary['law']} ({summary['wall_time_s']:.0f} s)")
