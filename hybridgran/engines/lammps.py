"""LAMMPS through the PyPI ``lammps`` wheel: its real ``lmp`` binary (``lammps/lmp`` in the package),
optionally under the wheel's own mpich ``mpirun`` (:data:`ENGINE`); and the in-process module for
tests and probes (:func:`open_lammps`).

The wheel's ``lmp`` on PATH is a Python launcher (``lammps.executable.lmp``) that sets up the
environment and runs the binary as its child: the kernel's parent-death signal that
:mod:`hybridgran.io.children` sets would reach only the launcher, and a SIGKILL of hybridgran would
leave the binary running. So the binary is started directly, with the environment the launcher sets
(:meth:`Lammps.environment`: mpich's library folder on ``LD_LIBRARY_PATH``, the ``lammps.plugins``
entry points on ``LAMMPS_PLUGIN_PATH``). mpich's ``mpirun`` (Hydra) is a binary too; its proxies and
ranks, each in a session of its own, end when ``mpirun`` does (tests/test_signals.py).
"""

import ctypes
import importlib.metadata
import importlib.util
import os
import shutil
import sys
from pathlib import Path

from hybridgran.engines.base import Engine
from hybridgran.errors import EngineError


def _venv_bin(name):
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else shutil.which(name)


def _wheel_binary():
    """The wheel's real ``lmp`` (beside the ``lammps`` package's modules; the package is not imported), or None."""
    spec = importlib.util.find_spec("lammps")
    for folder in (spec and spec.submodule_search_locations) or ():
        binary = Path(folder) / "lmp"
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    return None


def _mpich_libmpi():
    """mpich's ``libmpi.so.12`` as the mpich wheel lists it (then under sys.prefix/lib), or None."""
    candidates = []
    try:
        candidates = [f.locate() for f in importlib.metadata.files("mpich") or () if f.name == "libmpi.so.12"]
    except importlib.metadata.PackageNotFoundError:
        pass
    candidates.append(Path(sys.prefix) / "lib" / "libmpi.so.12")
    return next((Path(p).resolve() for p in candidates if Path(p).is_file()), None)


def _plugin_paths():
    """What the ``lammps.plugins`` entry points give (the launcher's LAMMPS_PLUGIN_PATH entries)."""
    return [str(ep.load()()) for ep in importlib.metadata.entry_points(group="lammps.plugins")]


def _joined(name, *entries):
    """``name``'s value in this environment with ``entries`` appended (the launcher's order)."""
    return ":".join([v for v in (os.environ.get(name), *entries) if v])


class Lammps(Engine):
    name, label, deck_name, log_name = "lammps", "LAMMPS", "collapse.in", "log.lammps"
    contact_model = "granular_model.in"
    options = ("-screen", "none")
    missing = "LAMMPS not found: pip install 'lammps[mpi]' (the Python module and its 'lmp' binary)"

    def executable(self):
        """The wheel's real binary; else an ``lmp`` beside Python or on PATH (another install's)."""
        return _wheel_binary() or _venv_bin("lmp")

    def environment(self):
        """The engine's environment as the wheel's launcher sets it for the binary."""
        env = super().environment()
        libmpi = _mpich_libmpi()
        if libmpi is not None:
            env["LD_LIBRARY_PATH"] = _joined("LD_LIBRARY_PATH", str(libmpi.parent))
        plugins = _plugin_paths()
        if plugins:
            env["LAMMPS_PLUGIN_PATH"] = _joined("LAMMPS_PLUGIN_PATH", *plugins)
        return env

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
    libmpi = _mpich_libmpi()
    if libmpi is not None:
        ctypes.CDLL(str(libmpi), mode=ctypes.RTLD_GLOBAL)


def open_lammps(*cmdargs):
    """An in-process ``lammps`` object (screen and log off unless given)."""
    ENGINE.require()
    _preload_mpich()
    from lammps import lammps  # lazy: the package imports without LAMMPS

    args = ["-screen", "none", "-log", "none", *cmdargs]
    return lammps(cmdargs=list(args))
