"""``hybridgran report``: compare collapse runs (SPH, LAMMPS, LIGGGHTS) in one HTML report."""

from pathlib import Path

from hybridgran import reporting
from hybridgran.cli.options import add_out, add_quiet


def add_cli(sub):
    p = sub.add_parser(
        "report",
        help="compare collapse runs (SPH, LAMMPS, LIGGGHTS) in one HTML report",
        description="Overlay the free-surface profiles, tabulate runout / final height / angle "
        "of repose / run time, compute the L2 profile difference (normalised by H0), say where the "
        "engines disagree beyond their run-to-run spread, put the packing maps side by side, compare "
        "with published column-collapse experiments and the paper's 25 deg, and show the calibration.",
    )
    p.add_argument(
        "run_dirs",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="output folder of one collapse run (summary.json, profiles.csv, packing*.png)",
    )
    p.add_argument(
        "--calibration",
        type=Path,
        metavar="DIR",
        help="a 'hybridgran calibrate' folder or a law JSON: adds the calibration section (A-surfaces, "
        "stress history against the law, mu(I), fit residuals)",
    )
    add_out(p, "report", "report folder")
    add_quiet(p)
    p.set_defaults(func=handler, run_log=True)


def handler(args):
    path = reporting.build_report(args.run_dirs, args.out, calibration=args.calibration)
    print(path)
    return 0
