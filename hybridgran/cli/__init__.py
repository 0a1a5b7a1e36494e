"""The ``hybridgran`` command line: one module per command in this package, each with ``add_cli``
(register its parser) and ``handler`` (run it)."""

import argparse
import sys
import warnings

from hybridgran import __version__
from hybridgran.cli import bench, calibrate, collapse, crosscheck, postprocess, report, run
from hybridgran.errors import HybridgranError, HybridgranWarning, InputError

COMMANDS = (run, calibrate, postprocess, collapse, crosscheck, report, bench)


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


def main(argv=None):
    warnings.formatwarning = one_line_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        result = args.func(args)
    except InputError as exc:
        print(f"hybridgran {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except HybridgranError as exc:
        print(f"hybridgran {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(result or 0)
