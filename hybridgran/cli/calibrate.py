"""``hybridgran calibrate``: DEM shear cell -> states.csv, law.json, summary.json, figures."""

from pathlib import Path


def add_cli(sub):
    p = sub.add_parser(
        "calibrate",
        help="run the DEM shear cell (LAMMPS) and fit the A1..A6 law",
        description="Shear-cell calibration: beds settled (and densified, or loosened by removing grains), "
        "compressed to each normal stress, then sheared or compressed laterally and unloaded, and sheared "
        "steadily at higher speeds; Kotake stress and step-exact strains in the measurement cell; A1..A6 "
        "solved per state, fitted on all normal stresses but one and tested on it; mu(I) fitted "
        "(stress in Pa, strain dimensionless).",
    )
    p.add_argument(
        "--preset",
        default="quick",
        choices=["quick", "paper"],
        help="quick: CI-sized (a few minutes on 2 cores); paper: the paper's protocol (Vs = 1 mm/s at the "
        "lowest normal stress; about an hour on 2 cores)",
    )
    p.add_argument(
        "--packing",
        default="dense,settled,remove5,remove7",
        help="comma list of initial packings: dense, settled, remove5, remove7",
    )
    p.add_argument("--materials", type=Path, help="materials TOML (default: packaged glass beads)")
    p.add_argument("--seed", type=int, default=12345, help="RNG seed of placement, sizes and removal")
    p.add_argument("--jobs", type=int, default=2, help="shear-cell runs side by side (one LAMMPS run each)")
    p.add_argument(
        "--np",
        type=int,
        default=1,
        dest="nprocs",
        help="MPI ranks per LAMMPS run (the wheel's mpich mpirun); jobs x np should not exceed the cores",
    )
    p.add_argument("--velocity", type=float, help="a fixed Vs of the quasi-static paths, m/s (default: from I)")
    p.add_argument("--natoms", type=int, help="override the number of grains placed")
    p.add_argument("--out", type=Path, default=Path("calibration"), help="output folder")
    p.set_defaults(func=handler)


def handler(args):
    from hybridgran.config.materials import load_materials
    from hybridgran.dem.calibration import calibrate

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
    res = summary["fit_residuals"]
    for branch, groups in res.items():
        print(
            f"{branch}: held-out relative RMS normal {groups['normal']['relative_rms_heldout']:.3f}, "
            f"shear {groups['shear']['relative_rms_heldout']:.3f} (fitted {groups['normal']['relative_rms']:.3f}, "
            f"{groups['shear']['relative_rms']:.3f})"
        )
    mu = summary["mu_i"]
    print(
        f"mu(I): mu_s {mu['mu_s']:.3f}, mu_2 {mu['mu_2']:.3f}, I0 {mu['I0']:.3g} "
        f"(relative RMS {mu['relative_rms']:.3f})"
    )
    print(f"law written to {summary['law']} ({summary['wall_time_s']:.0f} s)")
