"""LAMMPS through the PyPI ``lammps`` wheel: its ``lmp`` launcher (the Python module's executable),
optionally under the wheel's own mpich ``mpirun`` (:data:`ENGINE`); and the in-process module for
tests and probes (:func:`open_lammps`).
"""

import ctypes
import importlib.metadata
import shutil
import sys
from pathlib import Path

from hybridgran.engines.base import Engine
from hybridgran.errors import EngineError


def _venv_bin(name):
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else shutil.which(name)


class Lammps(Engine):
    name, label, deck_name, log_name = "lammps", "LAMMPS", "collapse.in", "log.lammps"
    contact_model = "granular_model.in"
    options = ("-screen", "none")
    missing = "LAMMPS not found: pip install 'lammps[mpi]' (the Python module and its 'lmp' launcher)"

    def executable(self):
        return _venv_bin("lmp")

    def available(self):
        return self.version() is not None and self.executable() is not None

    def version(self):
        try:
            return importlib.metadata.version("lammps")
        except importlib.metadata.PackageNotFoundError:
            return None

    def launcher(self, ranks, hostfile=None):
        mpirun = _venv_bin("mpirun")
        if mpirun is None:
            raise EngineError("mpich 'mpirun' not found beside the LAMMPS wheel: pip install 'lammps[mpi]'")
        hosts = ["-f", hostfile] if hostfile else []  # mpich (Hydra): one 'host[:ranks]' a line
        return [mpirun, *hosts, "-np", str(ranks)]


ENGINE = Lammps()


def _preload_mpich():
    """The wheel's liblammps needs libmpi.so.12, which mpich puts outside its RPATH; preload it."""
    candidates = []
    try:
        candidates = [f.locate() for f in importlib.metadata.files("mpich") or () if f.name == "libmpi.so.12"]
    except importlib.metadata.PackageNotFoundError:
        pass
    candidates.append(Path(sys.prefix) / "lib" / "libmpi.so.12")
    for path in candidates:
        if Path(path).is_file():
            ctypes.CDLL(str(Path(path).resolve()), mode=ctypes.RTLD_GLOBAL)
            return


def open_lammps(*cmdargs):
    """An in-process ``lammps`` object (screen and log off unless given)."""
    ENGINE.require()
    _preload_mpich()
    from lammps import lammps  # lazy: the package imports without LAMMPS

    args = ["-screen", "none", "-log", "none", *cmdargs]
    return lammps(cmdargs=list(args))
