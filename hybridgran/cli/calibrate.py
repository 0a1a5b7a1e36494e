"""``hybridgran calibrate``: DEM shear cell -> states.csv, law.json, summary.json, figures."""

from pathlib import Path

from hybridgran.cli.options import add_jobs, add_np, add_out, add_runner_options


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
    add_jobs(p, "shear-cell runs", default=2)
    add_np(p)
    p.add_argument("--velocity", type=float, help="a fixed Vs of the quasi-static paths, m/s (default: from I)")
    p.add_argument("--natoms", type=int, help="override the number of grains placed")
    add_out(p, "calibrate")
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True, log_engines=("lammps",))


def handler(args):
    from hybridgran.config.materials import load_materials
    from hybridgran.dem.calibration import calibrate
    from hybridgran.dem.shearcell import PRESETS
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
