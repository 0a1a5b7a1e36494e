"""``hybridgran collapse``: run a collapse scene with the SPH solver and write its outputs."""

from pathlib import Path

from hybridgran.cli.options import add_set


def add_cli(subparsers):
    """Register the ``collapse`` subcommand (``func=handler``)."""
    from hybridgran.config.scene import builtin_scenes

    p = subparsers.add_parser(
        "collapse",
        help="SPH collapse of a settled bed whose side walls are removed",
        description="Settle a bed in its box, remove the walls the scene names, run to rest or t_end "
        "and write summary.json, profiles.csv, a VTU time series (collapse.pvd) and figures.",
    )
    p.add_argument(
        "--scene", default="one-sided", help=f"built-in scene ({', '.join(builtin_scenes())}) or a scene TOML file"
    )
    p.add_argument("--law", default=None, help="law JSON from 'hybridgran calibrate' (default: embedded law)")
    p.add_argument("--materials", default=None, help="materials TOML (default: packaged glass beads)")
    add_set(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier collapse run in OUT: remove the files it wrote (and only those) first",
    )
    p.add_argument(
        "--keep-checkpoint", action="store_true", help="keep OUT/checkpoint.npz when the run finishes (else removed)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=handler)
    return p


def handler(args):
    """Run the collapse of ``args.scene`` into ``args.out``; print the deposit measures."""
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import run_collapse

    scene = load_scene(args.scene, list(args.set))
    summary = run_collapse(
        scene,
        law=args.law,
        materials=args.materials,
        out_dir=Path(args.out),
        resume=args.resume,
        overwrite=args.overwrite,
        keep_checkpoint=args.keep_checkpoint,
        progress=False if args.quiet else None,
    )
    print(
        f"{scene.name}: {summary['n_particles']} particles, {summary['n_steps']} steps, "
        f"t = {summary['t_end_s']:.3f} s, at rest: {summary['at_rest']}; runout {summary['runout_m'] * 1e3:.1f} mm, "
        f"final height {summary['final_height_m'] * 1e3:.1f} mm, angle {summary['angle_of_repose_deg']:.1f} deg "
        f"-> {Path(args.out) / 'summary.json'}"
    )
    return 0
