"""``hybridgran validate``: the DEM grain-size series and every SPH law form on the same scenes,
compared with the DEM reference; writes validation.json and validation.html."""

from hybridgran.cli.options import add_hostfile, add_jobs, add_np, add_out, add_runner_options, plain


def add_cli(subparsers):
    from hybridgran import validation

    p = subparsers.add_parser(
        "validate",
        help="which SPH law form reproduces the DEM, and at what cost (validation.json, validation.html)",
        description=plain(validation.__doc__.split("\n\n")[0]),
        epilog="presets: "
        + "; ".join(
            f"{name} = {', '.join(s.scenes)} on the cross-check's {s.dem_preset} bed, DEM grains "
            f"{', '.join(f'{d * 1e3:g}' for d in s.diameters)} mm"
            for name, s in validation.PRESETS.items()
        ),
    )
    p.add_argument("--preset", default="quick", choices=sorted(validation.PRESETS))
    p.add_argument(
        "--scene",
        action="append",
        choices=validation.SCENES,
        help="validate only this scene of the preset (repeatable; default: all the preset's scenes)",
    )
    p.add_argument("--law", default=None, help="law JSON of the SPH runs (default: the embedded law)")
    p.add_argument("--materials", default=None, help="materials TOML (default: glass beads)")
    add_np(p)
    add_hostfile(p)
    add_jobs(p, "cases")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="a Dask scheduler address (tcp://host:8786) the cases run on, or 'pool' for a process pool "
        "(default: in process with --jobs 1, else a Dask local cluster or a process pool)",
    )
    p.add_argument("--rerun", action="store_true", help="run every case again, even where OUT holds its result")
    add_out(p, "validate")
    add_runner_options(p)
    p.set_defaults(func=handler, run_log=True, log_engines=("lammps",))
    return p


def handler(args):
    from hybridgran import validation
    from hybridgran.io import runlog

    if args.dry_run:
        return _dry_run(args)
    _check_machine(args)
    with runlog.stage(f"validate ({args.preset})"):
        result = validation.validate(
            _preset(args),
            args.out,
            law=args.law,
            materials=args.materials,
            nprocs=args.np,
            hostfile=args.hostfile,
            jobs=args.jobs,
            scheduler=args.scheduler,
            rerun=args.rerun,
            log=(lambda *a: None) if args.quiet else print,
        )
    cost = result["cost_ratio"]
    ref = result["reference"]
    print(
        f"reference ({ref['method']['runout_m']}): runout {ref['runout_m'] * 1e3:.1f} mm, "
        f"angle {ref['angle_of_repose_deg']:.1f} deg"
    )
    for r in result["rows"]:
        if r["engine"] == "sph" and r["diagnosis"]:
            print(f"SPH {r['law_form']} on {r['scene']}: stopped: {r['diagnosis']}")
        elif r["engine"] == "sph":
            print(
                f"SPH {r['law_form']} on {r['scene']}: runout {100 * r['err_runout_rel']:+.0f} %, angle "
                f"{r['err_angle_deg']:+.1f} deg, final profile {r['err_profile_l2_final']:.3f} H0"
            )
    if cost:
        print(
            f"DEM/SPH time to rest: {cost['ratio']:.1f} x ({cost['law_form']}, "
            f"DEM d = {cost['dem_grain_diameter_m'] * 1e3:g} mm)"
        )
    print(args.out / "validation.json")
    print(args.out / "validation.html")
    return 0


def _preset(args):
    """The preset named by --preset, cut to the --scene ones."""
    from hybridgran import validation

    return validation.preset_for(args.preset, args.scene)


def _dry_run(args):
    from hybridgran import validation
    from hybridgran.cli import estimates
    from hybridgran.dem import collapse

    cases = validation.build_cases(_preset(args), args.out, law=args.law, materials=args.materials, nprocs=args.np)
    estimate = {}
    for case in cases:
        scene = collapse.resolve_scene(case["scene"], case["dem_preset"], case["overrides"])
        cost = estimates.sph(scene) if case["engine"] == "sph" else estimates.dem(scene, args.np)
        estimate[
            f"{case['engine']} {case['scene_name']} {case['law_form'] or case['overrides'].get('dem.grain_diameter_m')}"
        ] = cost.get("wall time") or cost.get("wall time (at most)")
    inputs = {"preset": args.preset, "cases": len(cases), "law forms": ", ".join(validation.law_forms())}
    estimates.print_dry_run("validate", inputs, estimate)
    return 0


def _check_machine(args):
    """The cases' memory (the --jobs largest side by side) and wall time (their sum over --jobs) against
    the machine (:func:`hybridgran.cli.estimates.check_machine`)."""
    from hybridgran import validation
    from hybridgran.cli import estimates
    from hybridgran.config.materials import load_materials
    from hybridgran.dem import collapse

    materials = load_materials(args.materials)
    cases = validation.build_cases(_preset(args), args.out, law=args.law, materials=args.materials, nprocs=args.np)
    costs = []
    for case in cases:
        scene = collapse.resolve_scene(case["scene"], case["dem_preset"], case["overrides"])
        if case["engine"] == "sph":
            _, _, memory, wall, _ = estimates.sph_cost(scene)
        else:
            _, memory, wall = estimates.dem_cost(scene, materials, args.np)
        costs.append((memory, wall))
    memory = sum(sorted((m for m, _ in costs), reverse=True)[: args.jobs])
    wall = sum(w for _, w in costs) / min(args.jobs, len(costs))
    estimates.check_machine(
        f"validate {args.preset} ({len(cases)} cases, {args.jobs} side by side)", memory, wall, args.yes
    )
