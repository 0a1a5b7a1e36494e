"""``hybridgran law show|plot|export [LAW.json]``: a law file outside the solver (the embedded default
law when LAW is omitted): its summary, its A-surfaces and mu(I) as figures, its A's as a table."""

import argparse

from hybridgran.cli.options import add_out, add_quiet, plain
from hybridgran.constitutive import lawtools


def _add_law_argument(parser):
    parser.add_argument("law", nargs="?", default=None, metavar="LAW", help="law JSON (default: the embedded law)")


def add_cli(subparsers):
    parser = subparsers.add_parser(
        "law",
        help="show, plot or export a law file (the embedded law by default)",
        description=plain(lawtools.__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser("show", help="valid ranges, coefficients' spans, fit residuals, mu(I), provenance")
    _add_law_argument(show)
    show.set_defaults(func=show_handler)
    plot = actions.add_parser("plot", help="law_A_surfaces.png (A1, A4 over strain and density) and law_mu_i.png")
    _add_law_argument(plot)
    add_out(plot, "law", "figure folder")
    add_quiet(plot)
    plot.set_defaults(func=plot_handler)
    export = actions.add_parser("export", help="the A's on a (strain, density) grid as CSV or JSON")
    _add_law_argument(export)
    add_out(export, "law", "folder of law_coefficients.csv or .json")
    export.add_argument("--format", default="csv", choices=("csv", "json"), help="table format (default csv)")
    export.add_argument("--n-strain", type=int, default=25, metavar="N", help="strains, geometric (default 25)")
    export.add_argument("--n-density", type=int, default=5, metavar="N", help="densities, linear (default 5)")
    add_quiet(export)
    export.set_defaults(func=export_handler)
    return parser


def _load(args):
    from hybridgran.constitutive.lawfile import Law

    return Law.load(args.law)


def show_handler(args):
    print(lawtools.describe(_load(args)))
    return 0


def plot_handler(args):
    from hybridgran.io.files import output_folder

    for path in lawtools.plot_law(_load(args), output_folder(args.out)):
        print(path)
    return 0


def export_handler(args):
    from hybridgran.io.files import output_folder

    path = output_folder(args.out) / f"law_coefficients.{args.format}"
    print(lawtools.export_grid(_load(args), path, args.n_strain, args.n_density))
    return 0
