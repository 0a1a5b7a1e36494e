"""``hybridgran postprocess``: cell stress (eq 7), strains (eqs 8-9) and density from LAMMPS dumps."""

import argparse
from pathlib import Path

from hybridgran.cli.options import add_out, add_quiet, plain
from hybridgran.dem import postprocess
from hybridgran.dem.cellstate import Cell
from hybridgran.io.console import progress_wanted
from hybridgran.io.dumps import parse_map_items


def add_cli(subparsers):
    """Register ``postprocess`` on an argparse ``subparsers``; the parser sets ``func`` to its handler."""
    parser = subparsers.add_parser(
        "postprocess",
        help="cell stress (eq 7), strains (eqs 8-9) and density from LAMMPS dumps",
        description=plain(postprocess.__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--atoms", required=True, type=Path, metavar="FILE", help="dump custom with id x y z vx vy vz radius mass"
    )
    parser.add_argument(
        "--contacts",
        required=True,
        type=Path,
        metavar="FILE",
        help="dump local with id1 id2 fx fy fz [ftx fty ftz] [dx dy dz]",
    )
    parser.add_argument(
        "--cell",
        required=True,
        nargs=6,
        type=float,
        metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"),
        help="measurement cell in m",
    )
    add_out(parser, "postprocess")
    parser.add_argument(
        "--map",
        action="extend",
        nargs="+",
        default=[],
        metavar="ROLE=COLUMN",
        help="read a role from a differently named column, e.g. fx=c_pl[4]",
    )
    parser.add_argument("--dt", type=float, metavar="SECONDS", help="time step when the dumps carry no ITEM: TIME")
    parser.add_argument(
        "--face-width",
        type=float,
        metavar="M",
        help="face slab thickness for the velocity gradient (default: one mean diameter)",
    )
    add_quiet(parser)
    parser.set_defaults(func=handler, run_log=True)
    return parser


def handler(args):
    summary = postprocess.postprocess_dumps(
        args.atoms,
        args.contacts,
        Cell.from_bounds(*args.cell),
        args.out,
        mapping=parse_map_items(args.map),
        face_width=args.face_width,
        dt=args.dt,
        progress=progress_wanted(),
    )
    print(f"{summary['n_frames']} frames -> {Path(args.out) / 'cell_states.csv'}, {Path(args.out) / 'summary.json'}")
    return 0
