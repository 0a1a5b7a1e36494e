"""``hybridgran bench``: run time against error, throughput, memory, cost against size, the channel's
depth, stability and skips."""

import argparse
from pathlib import Path

from hybridgran.bench import suite
from hybridgran.cli.options import add_jobs, add_out, add_runner_options, plain
from hybridgran.io.console import quiet_wanted


def add_cli(subparsers):
    """Register ``bench`` on an argparse ``subparsers``."""
    parser = subparsers.add_parser(
        "bench",
        help="benchmarks: run time vs error, throughput, memory, scaling, depth, stability, skips",
        description=plain(suite.__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--suite", default="quick", choices=sorted(suite.SUITES), help="what to run (default quick)")
    add_out(parser, "bench")
    parser.add_argument(
        "--dem-reference",
        type=Path,
        metavar="DIR",
        help="a 'hybridgran crosscheck' output of the same scene: SPH errors against the DEM",
    )
    peer = parser.add_mutually_exclusive_group()
    peer.add_argument(
        "--peer",
        dest="peer",
        action="store_true",
        default=None,
        help="measure PySPH 1.0b2 side by side (default: only in the full suite)",
    )
    peer.add_argument("--no-peer", dest="peer", action="store_false")
    parser.add_argument(
        "--only", default="", metavar="SECTIONS", help=f"comma list of sections to run ({', '.join(suite.SECTIONS)})"
    )
    add_jobs(parser, "stability cases", default=2)
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler address for the stability sweep, or 'pool' for a process pool "
        "(default: a Dask local cluster when dask.distributed is installed)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="reuse the SPH, DEM and shear-cell convergence cases already finished in --out by an "
        "earlier bench with the same settings (their recorded wall times are kept)",
    )
    add_runner_options(parser)
    parser.set_defaults(func=handler, run_log=True, log_engines=("lammps",))
    return parser


def _command_line(args):
    parts = ["hybridgran", "bench", "--suite", args.suite, "--out", str(args.out)]
    if args.dem_reference:
        parts += ["--dem-reference", str(args.dem_reference)]
    if args.peer is not None:
        parts.append("--peer" if args.peer else "--no-peer")
    if args.only:
        parts += ["--only", args.only]
    if args.resume:
        parts.append("--resume")
    return " ".join(parts)


def handler(args):
    only = tuple(s.strip() for s in args.only.split(",") if s.strip())
    if args.dry_run:
        from hybridgran.cli import estimates

        inputs = {"suite": args.suite, "sections": ", ".join(only or suite.SECTIONS), "jobs": args.jobs}
        estimates.print_dry_run("bench", inputs, estimates.bench(args.suite))
        return 0
    data = suite.run_bench(
        args.suite,
        args.out,
        dem_reference=args.dem_reference,
        peer=args.peer,
        only=only,
        workers=args.jobs,
        scheduler=args.scheduler,
        progress=not quiet_wanted(),
        command=_command_line(args),
        resume=args.resume,
    )
    failed = [k for k, v in data["sections"].items() if v["status"] == "failed"]
    for name, sec in data["sections"].items():
        print(
            f"{name}: {sec['status']}"
            + (f" ({sec['reason']})" if sec["reason"] else "")
            + f" [{sec['wall_time_s']:.0f} s]"
        )
    print(f"bench {args.suite} -> {Path(args.out) / 'bench.json'}, {Path(args.out) / 'README_table.md'}")
    return 1 if failed else 0
