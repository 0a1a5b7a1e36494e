"""``hybridgran report``: compare collapse runs (SPH, LAMMPS, LIGGGHTS) in one HTML report."""

from pathlib import Path

from hybridgran import reporting


def add_cli(sub):
    p = sub.add_parser(
        "report",
        help="compare collapse runs (SPH, LAMMPS, LIGGGHTS) in one HTML report",
        description="Overlay the free-surface profiles, tabulate runout / final height / angle "
        "of repose / run time, compute the L2 profile difference (normalised by H0), "
        "put the packing maps side by side and compare with published "
        "column-collapse experiments and the paper's 25 deg.",
    )
    p.add_argument(
        "run_dirs",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="output folder of one collapse run (summary.json, profiles.csv, packing*.png)",
    )
    p.add_argument("--out", type=Path, default=Path("report"), help="report folder (default: report)")
    p.set_defaults(func=handler)


def handler(args):
    path = reporting.build_report(args.run_dirs, args.out)
    print(path)
    return 0
