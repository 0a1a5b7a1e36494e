"""hybridgran: DEM-calibrated continuum mechanics for granular matter.

``import hybridgran as hg``: the Python API (:mod:`hybridgran.api`) as ``hg.calibrate``, ``hg.collapse``,
``hg.crosscheck``, ``hg.report`` and ``hg.run``, with ``hg.Law``, ``hg.load_scene`` and the errors.
The package imports without Numba and LAMMPS; each name loads its module on first use.
"""

__version__ = "0.1.0"

from hybridgran.errors import EngineError, HybridgranError, InputError, InstabilityError

_LAZY = {  # name -> module that defines it
    "calibrate": "hybridgran.api",
    "collapse": "hybridgran.api",
    "crosscheck": "hybridgran.api",
    "report": "hybridgran.api",
    "run": "hybridgran.api",
    "CalibrationResult": "hybridgran.api",
    "CollapseResult": "hybridgran.api",
    "Profiles": "hybridgran.api",
    "Particles": "hybridgran.api",
    "Law": "hybridgran.constitutive.lawfile",
    "load_scene": "hybridgran.config.scene",
}

__all__ = [
    "__version__",
    "HybridgranError",
    "InputError",
    "EngineError",
    "InstabilityError",
    "calibrate",
    "collapse",
    "crosscheck",
    "report",
    "run",
    "CalibrationResult",
    "CollapseResult",
    "Profiles",
    "Particles",
    "Law",
    "load_scene",
]


def __getattr__(name):
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hybridgran' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
