"""``hybridgran collapse``: run a collapse scene with the SPH solver and write its outputs."""

from hybridgran.cli.options import add_out, add_runner_options, add_set


def add_cli(subparsers):
    """Register the ``collapse`` subcommand (``func=handler``)."""
    from hybridgran.config.scene import builtin_scenes

    p = subparsers.add_parser(
        "collapse",
        help="SPH collapse of a settled bed whose side walls are removed",
        description="Settle a bed in its box, remove the walls the scene names, run to rest or t_end "
        "and write summary.json, profiles.csv, a VTU time series (collapse.pvd), figures and run.log.",
    )
    p.add_argument(
        "--scene", default="one-sided", help=f"built-in scene ({', '.join(builtin_scenes())}) or a scene TOML file"
    )
    p.add_argument("--law", default=None, help="law JSON from 'hybridgran calibrate' (default: embedded law)")
    p.add_argument("--materials", default=None, help="materials TOML (default: packaged glass beads)")
    add_set(p)
    add_out(p, "collapse")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier collapse run in OUT: remove the files it wrote (and only those) first",
    )
    p.add_argument(
        "--keep-checkpoint", action="store_true", help="keep OUT/checkpoint.npz when the run finishes (else removed)"
    )
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True)
    return p


def handler(args):
    """Run the collapse of ``args.scene`` into ``args.out``; print the deposit measures."""
    from hybridgran.cli import estimates
    from hybridgran.config.scene import load_scene
    from hybridgran.io import runlog

    scene = load_scene(args.scene, list(args.set))
    if args.dry_run:
        estimates.print_dry_run("collapse", dict(scene.values), estimates.sph(scene))
        return 0
    n, _, memory, wall, _ = estimates.sph_cost(scene)
    estimates.check_machine(f"collapse of {scene.name} ({n:,} particles)", memory, wall, args.yes)
    from hybridgran.sph.run import run_collapse

    runlog.log_values(dict(scene.values), "scene")
    with runlog.stage("SPH collapse"):
        summary = run_collapse(
            scene,
            law=args.law,
            materials=args.materials,
            out_dir=args.out,
            resume=args.resume,
            overwrite=args.overwrite,
            keep_checkpoint=args.keep_checkpoint,
            progress=None,
        )
    runlog.log_values(summary)
    print(
        f"{scene.name}: {summary['n_particles']} particles, {summary['n_steps']} steps, "
        f"t = {summary['t_end_s']:.3f} s, at rest: {summary['at_rest']}; runout {summary['runout_m'] * 1e3:.1f} mm, "
        f"final height {summary['final_height_m'] * 1e3:.1f} mm, angle {summary['angle_of_repose_deg']:.1f} deg "
        f"-> {args.out / 'summary.json'}"
    )
    return 0
