"""The ``hybridgran`` command line: one module per command in this package, each with ``add_cli``
(register its parser) and ``handler`` (run it). The conventions the commands share are in
:mod:`hybridgran.cli.options`; :func:`main` applies ``--quiet`` and writes ``run.log`` for the
commands that set ``run_log=True`` (:mod:`hybridgran.io.runlog`)."""

import argparse
import signal
import sys
import warnings

from hybridgran import __version__
from hybridgran.cli import bench, calibrate, collapse, crosscheck, law, postprocess, report, run, validate
from hybridgran.errors import HybridgranError, HybridgranWarning, InputError
from hybridgran.io import console, runlog
from hybridgran.io.children import stop_signals
from hybridgran.io.files import output_folder

COMMANDS = (run, calibrate, postprocess, collapse, crosscheck, report, bench, law, validate)
RESUMABLE = {  # what the one line of a stopped command adds
    "collapse": "; --resume continues from its last checkpoint",
    "crosscheck": "; with LAMMPS, --resume continues from its last restart file",
}


def build_parser():
    parser = argparse.ArgumentParser(
        prog="hybridgran", description="DEM-calibrated continuum mechanics for granular matter (SI units throughout)."
    )
    parser.add_argument("--version", action="version", version=f"hybridgran {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.add_cli(sub)
    return parser


_python_format = warnings.formatwarning


def one_line_warning(message, category, filename, lineno, line=None):
    """hybridgran's own warnings as one ``warning:`` line (no source location); others as Python prints them."""
    if issubclass(category, HybridgranWarning):
        return f"hybridgran: warning: {message}\n"
    return _python_format(message, category, filename, lineno, line)


def options_of(args):
    """The parsed options as the run log records them (without the argparse plumbing)."""
    return {k: v for k, v in vars(args).items() if k not in ("func", "run_log", "log_engines")}


def _run(args, argv):
    if not getattr(args, "run_log", False) or getattr(args, "dry_run", False):
        return args.func(args)
    engines = dict.fromkeys([*getattr(args, "log_engines", ()), *filter(None, [getattr(args, "engine", None)])])
    command = " ".join(["hybridgran", *argv])
    with runlog.run_log(output_folder(args.out), command, options_of(args), engines=engines):
        return args.func(args)


def main(argv=None):
    warnings.formatwarning = one_line_warning
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with stop_signals(), console.quiet(getattr(args, "quiet", False)):
            result = _run(args, argv)
    except InputError as exc:
        print(f"hybridgran {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except HybridgranError as exc:
        print(f"hybridgran {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP as Stopped: engines and temporaries are gone
        return _stopped(args, exc)
    except SystemError as exc:  # a stop raised inside a Numba dispatcher's C code comes out wrapped
        stop = _stop_behind(exc)
        if stop is None:
            raise
        return _stopped(args, stop)
    return int(result or 0)


def _stop_behind(exc):
    """The KeyboardInterrupt (or Stopped) that caused ``exc``, if one did."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _stopped(args, exc):
    signum = getattr(exc, "signum", signal.SIGINT)
    kept = RESUMABLE.get(args.command, "")
    print(f"hybridgran {args.command}: stopped by {signal.Signals(signum).name}{kept}", file=sys.stderr)
    return 128 + signum
