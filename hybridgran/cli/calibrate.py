"""``hybridgran calibrate``: DEM shear cell -> states.csv, law.json, summary.json, figures."""

from pathlib import Path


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
        help="quick: CI-sized (~2 min on 2 cores); paper: the paper's protocol (Vs = 1 mm/s)",
    )
    p.add_argument(
        "--packing", default="settled,remove5,remove7", help="comma list of initial packings: settled, remove5, remove7"
    )
    p.add_argument("--materials", type=Path, help="materials TOML (default: packaged glass beads)")
    p.add_argument("--seed", type=int, default=12345, help="RNG seed of placement, sizes and removal")
    p.add_argument("--jobs", type=int, default=2, help="packings run concurrently (one LAMMPS run each)")
    p.add_argument(
        "--np",
        type=int,
        default=1,
        dest="nprocs",
        help="MPI ranks per LAMMPS run (the wheel's mpich mpirun); jobs x np should not exceed the cores",
    )
    p.add_argument("--velocity", type=float, help="override Vs, m/s")
    p.add_argument("--natoms", type=int, help="override the number of grains placed")
    p.add_argument("--out", type=Path, default=Path("calibration"), help="output folder")
    p.set_defaults(func=handler)


def handler(args):
    from hybridgran.config.materials import load_materials
    from hybridgran.dem.shearcell import calibrate

    overrides = {}
    if args.velocity is not None:
        overrides["velocity_mps"] = args.velocity
    if args.natoms is not None:
        overrides["natoms"] = args.natoms
    summary = calibrate(
        args.preset,
        tuple(p.strip() for p in args.packing.split(",") if p.strip()),
        args.out,
        materials=load_materials(args.materials),
        seed=args.seed,
        jobs=args.jobs,
        nprocs=args.nprocs,
        overrides=overrides,
    )
    for name, info in summary["packings"].items():
        print(
            f"{name}: packing fraction {info['packing_fraction_initial']:.3f}, steady tau/P "
            f"{info['steady_tau_over_P']:.3f}, inertial number {info['inertial_number']:.2e}"
        )
    print(f"law written to {summary['law']} ({summary['wall_time_s']:.0f} s)")
