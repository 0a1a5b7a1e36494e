"""Options and help text shared by the commands, so each is spelt one way and means one thing:

* ``--out DIR``: where every command that writes files writes them, by default ``hybridgran_COMMAND``
  in the current folder;
* ``--np N``: MPI ranks of each DEM engine run (LAMMPS, LIGGGHTS); the SPH solver has none;
* ``--hostfile FILE``: the MPI host file those ranks are placed by (the engine's mpirun's format);
* ``--jobs N``: cases run side by side, as separate processes;
* ``--quiet``: no progress bars or progress lines (results, warnings and errors still print);
* ``--dry-run``: on every command that runs a simulation, print the effective inputs and the
  estimated size and cost, and run nothing;
* ``--yes``: on every command that runs a simulation, go ahead without the warning of a run
  estimated longer than :data:`hybridgran.cli.estimates.LONG_RUN_S` (a run that cannot fit in
  memory is refused either way: :func:`hybridgran.cli.estimates.check_machine`);
* ``--set SECTION.KEY=VALUE``: scene overrides, repeatable, several after one flag.

A command that runs something writes ``run.log`` into ``--out`` (:mod:`hybridgran.io.runlog`).
"""

import argparse
import math
import re
from pathlib import Path

_ROLE = re.compile(r":(?:mod|func|class|data|meth|attr):`~?([^`]+)`")


def add_set(parser, example="sph.spacing_m=0.002"):
    """``--set SECTION.KEY=VALUE ...``: scene overrides, several after one flag or the flag repeated."""
    parser.add_argument(
        "--set",
        action="extend",
        nargs="+",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help=f"override scene values (SI units, as in the scene file), e.g. --set {example}",
    )


def default_out(command):
    """The one default of ``--out``: ``hybridgran_COMMAND`` in the current folder."""
    return Path(f"hybridgran_{command}")


def add_out(parser, command, what="output folder"):
    parser.add_argument(
        "--out",
        type=Path,
        default=default_out(command),
        metavar="DIR",
        help=f"{what}, made if missing (default {default_out(command)})",
    )


def positive_int(text):
    """An argparse type: an integer >= 1 (a count of ranks, jobs, grains)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be >= 1")
    return value


def positive_float(text):
    """An argparse type: a finite number > 0 (a speed, a time)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{value}: must be finite and > 0")
    return value


def add_np(parser):
    parser.add_argument(
        "--np", type=positive_int, default=1, metavar="N", help="MPI ranks of each DEM engine run (default 1)"
    )


def add_hostfile(parser):
    parser.add_argument(
        "--hostfile",
        type=Path,
        default=None,
        metavar="FILE",
        help="MPI host file the DEM ranks are placed by (mpich: 'host:ranks' a line; OpenMPI: 'host slots=N')",
    )


def add_jobs(parser, cases, default=1):
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=default,
        metavar="N",
        help=f"{cases} run side by side, one process each (default {default}); jobs x np should not exceed the cores",
    )


def add_quiet(parser):
    parser.add_argument(
        "--quiet", action="store_true", help="no progress bars or progress lines (results and warnings still print)"
    )


def add_dry_run(parser):
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the effective inputs and the estimated particles, memory and time; run nothing",
    )


def add_runner_options(parser):
    """``--quiet``, ``--dry-run`` and ``--yes``: every command that runs a simulation has them."""
    add_quiet(parser)
    add_dry_run(parser)
    parser.add_argument(
        "--yes", action="store_true", help="go ahead without the warning of a run estimated to take over 2 h"
    )


def plain(doc):
    """A docstring as help text: Sphinx roles and ``literals`` as plain words."""
    return _ROLE.sub(r"\1", doc).replace("``", "")
