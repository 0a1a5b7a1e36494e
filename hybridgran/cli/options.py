"""Options and help text shared by the commands, so each is spelt one way and means one thing:

* ``--out DIR``: where every command that writes files writes them, by default ``hybridgran_COMMAND``
  in the current folder;
* ``--np N``: MPI ranks of each DEM engine run (LAMMPS, LIGGGHTS); the SPH solver has none;
* ``--hostfile FILE``: the MPI host file those ranks are placed by (the engine's mpirun's format);
* ``--jobs N``: cases run side by side, as separate processes;
* ``--quiet``: no progress bars or progress lines (results, warnings and errors still print);
* ``--dry-run``: on every command that runs a simulation, print the effective inputs and the
  estimated size and cost, and run nothing;
* ``--set SECTION.KEY=VALUE``: scene overrides, repeatable, several after one flag.

A command that runs something writes ``run.log`` into ``--out`` (:mod:`hybridgran.io.runlog`).
"""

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


def add_np(parser):
    parser.add_argument("--np", type=int, default=1, metavar="N", help="MPI ranks of each DEM engine run (default 1)")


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
        type=int,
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
    """``--quiet`` and ``--dry-run``: every command that runs a simulation has both."""
    add_quiet(parser)
    add_dry_run(parser)


def plain(doc):
    """A docstring as help text: Sphinx roles and ``literals`` as plain words."""
    return _ROLE.sub(r"\1", doc).replace("``", "")
