"""``hybridgran calibrate``: DEM shear cell -> states.csv, law.json, summary.json, figures."""

import math
from dataclasses import replace
from pathlib import Path

from hybridgran.cli.options import add_jobs, add_np, add_out, add_runner_options, positive_float, positive_int
from hybridgran.errors import InputError

# the dense-flow regime of mu(I) (GDR MiDi 2004; Forterre & Pouliquen 2008: dense flows up to I ~ 0.5);
# a plate speed beyond it shears a collisional gas, not the quasi-static states the law is fitted to
MAX_INERTIAL_NUMBER = 0.5
MAX_DT_FACTOR = 0.5  # the DEM time step / Rayleigh time (as the scene schema's dem.dt_factor allows)
CELL_MARGIN_D = 2.0  # assumption: a grain diameter of bed between the measurement cell and each plate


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
    p.add_argument(
        "--velocity", type=positive_float, help="a fixed Vs of the quasi-static paths, m/s (default: from I)"
    )
    p.add_argument("--natoms", type=positive_int, help="override the number of grains placed")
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
    from hybridgran.cli import estimates

    materials = load_materials(args.materials)
    cfg = replace(PRESETS[args.preset], **overrides)
    check_preset(cfg, materials)
    estimate = estimates.calibration(
        args.preset, packings, args.jobs, cfg.natoms, args.np, speed_ratio(PRESETS[args.preset], cfg, materials)
    )
    if args.dry_run:
        from dataclasses import asdict

        preset = asdict(cfg)
        inputs = {"packings": ", ".join(packings), "seed": args.seed, **{f"preset {k}": v for k, v in preset.items()}}
        estimates.print_dry_run("calibrate", inputs, estimate)
        return 0
    wall = estimates.calibration_wall_s(
        args.preset, packings, args.jobs, cfg.natoms, speed_ratio(PRESETS[args.preset], cfg, materials)
    )
    memory = args.jobs * estimates.dem_bytes(cfg.natoms, args.np)
    estimates.check_machine(f"calibrate {args.preset} ({args.jobs} runs side by side)", memory, wall, args.yes)
    with runlog.stage("shear-cell calibration"):
        summary = calibrate(
            args.preset,
            packings,
            args.out,
            materials=materials,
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


def check_preset(cfg, materials):
    """InputError, before LAMMPS starts, unless the shear cell of ``cfg`` (a ShearPreset with the
    command's overrides) can be built and sheared in the dense regime: the bed of ``natoms`` leaves a
    gap between the plates that holds the measurement cell, the time step is within the Rayleigh
    criterion, and no quasi-static run's plate speed gives I > :data:`MAX_INERTIAL_NUMBER`."""
    from hybridgran.dem import shearcell

    d = materials.diameter_m
    need = (cfg.cell_height_d + 2.0 * CELL_MARGIN_D) * d
    gap = shearcell.gap_estimate_m(cfg, materials)
    if gap < need:
        per_d = shearcell.SETTLED_PACKING * cfg.nx * cfg.ny / (math.pi / 6.0)
        least = math.ceil((cfg.cell_height_d + 2.0 * CELL_MARGIN_D + 2.0 * shearcell.PLATE_D) * per_d)
        raise InputError(
            f"--natoms {cfg.natoms}: the settled bed leaves a gap of {gap * 1e3:.2f} mm between the plates of "
            f"the {cfg.nx} x {cfg.ny} d cell; the measurement cell needs {need * 1e3:.2f} mm: use --natoms >= {least}"
        )
    if cfg.dt_factor > MAX_DT_FACTOR:
        raise InputError(
            f"preset {cfg.name}: dt_factor {cfg.dt_factor} x the Rayleigh time; must be <= {MAX_DT_FACTOR}"
        )
    fastest = max((c for c in shearcell.cases_of(cfg, materials)), key=lambda c: c.target_inertial_number)
    if fastest.target_inertial_number > MAX_INERTIAL_NUMBER:
        limit = fastest.velocity_mps * MAX_INERTIAL_NUMBER / fastest.target_inertial_number
        raise InputError(
            f"--velocity {fastest.velocity_mps:g} m/s gives an inertial number I = "
            f"{fastest.target_inertial_number:.3g} at {fastest.sigma_n_Pa:g} Pa (run {fastest.name}); must give "
            f"I <= {MAX_INERTIAL_NUMBER} (dense flow): use --velocity <= {limit:.3g}"
        )


def speed_ratio(default, cfg, materials):
    """The shear-cell runs' simulated time of ``cfg`` over that of the preset ``default`` (a run's steps
    ~ its strain over its plate speed, loading and unloading)."""
    from hybridgran.dem import shearcell

    def sheared_time(preset):
        return sum(c.strain * (2 if c.unload else 1) / c.velocity_mps for c in shearcell.cases_of(preset, materials))

    return sheared_time(cfg) / sheared_time(default)
