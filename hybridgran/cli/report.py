"""``hybridgran report``: compare collapse runs (SPH, LAMMPS, LIGGGHTS) in one HTML report."""

from pathlib import Path

from hybridgran import reporting
from hybridgran.cli.options import add_out, add_quiet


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
    add_out(p, "report", "report folder")
    add_quiet(p)
    p.set_defaults(func=handler, run_log=True)


def handler(args):
    path = reporting.build_report(args.run_dirs, args.out)
    print(path)
    return 0
