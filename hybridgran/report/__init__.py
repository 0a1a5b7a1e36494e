"""The comparison report of collapse runs (SPH, LAMMPS, LIGGGHTS): :func:`build_report`.

Calling the package, ``hybridgran.report(...)``, runs :func:`hybridgran.api.report` (run folders or results).
"""
from hybridgran.api import callable_package
from hybridgran.report.html import build_report

__all__ = ["build_report"]

callable_package(__name__)
