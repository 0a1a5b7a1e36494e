"""The comparison report of collapse runs (SPH, LAMMPS, LIGGGHTS): :func:`build_report`."""

from hybridgran.reporting.html import build_report

__all__ = ["build_report"]
