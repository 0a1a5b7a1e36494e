"""LAMMPS through the PyPI ``lammps`` wheel: its ``lmp`` launcher (the Python module's executable),
optionally under the wheel's own mpich ``mpirun``; and the in-process module for tests and probes.

Decks in ``lammps_inputs/`` (installed as ``hybridgran/engines/decks``) are the single source of the
physics; Python only substitutes ``-var`` values.
"""
import ctypes
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from hybridgran.errors import EngineError

DECK_DIR = Path(__file__).resolve().parent / "decks"  # a link to lammps_inputs/ in the source tree


def deck_path(name):
    """Path of a deck shipped with the package (``lammps_inputs/`` of the source tree)."""
    path = DECK_DIR / name
    if not path.is_file():
        raise EngineError(f"LAMMPS deck {name!r} not found in {DECK_DIR}")
    return path


def _venv_bin(name):
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else shutil.which(name)


def lammps_available():
    try:
        importlib.metadata.version("lammps")
    except importlib.metadata.PackageNotFoundError:
        return False
    return _venv_bin("lmp") is not None


def lammps_version():
    try:
        return importlib.metadata.version("lammps")
    except importlib.metadata.PackageNotFoundError:
        return None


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
    if not lammps_available():
        raise EngineError("LAMMPS Python module not installed: pip install 'lammps[mpi]'")
    _preload_mpich()
    from lammps import lammps  # lazy: the package imports without LAMMPS

    args = ["-screen", "none", "-log", "none", *cmdargs]
    return lammps(cmdargs=list(args))


def run_deck(deck, variables, workdir, *, nprocs=1, progress=None, log_name="log.lammps"):
    """Run ``lmp -in deck -var k v ...`` in ``workdir`` (under mpirun when ``nprocs > 1``).

    ``progress(step)`` is called as thermo lines appear in the log. Returns the wall time in s.
    A failed run raises :class:`EngineError` with the deck's ERROR line (lost atoms, bad input, ...).
    """
    lmp = _venv_bin("lmp")
    if lmp is None:
        raise EngineError("LAMMPS 'lmp' launcher not found: pip install 'lammps[mpi]'")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    cmd = [lmp, "-in", str(Path(deck).resolve()), "-log", log_name, "-screen", "none"]
    for key, value in variables.items():
        cmd += ["-var", key, str(value)]
    if nprocs > 1:
        mpirun = _venv_bin("mpirun")
        if mpirun is None:
            raise EngineError("mpich 'mpirun' not found beside the LAMMPS wheel: pip install 'lammps[mpi]'")
        cmd = [mpirun, "-np", str(int(nprocs)), *cmd]
    returncode, stderr, wall = run_logged(cmd, workdir, workdir / log_name, progress)
    if returncode != 0:
        raise EngineError(f"LAMMPS failed in {workdir}: {deck_error(workdir / log_name, stderr)}")
    return wall


def run_logged(cmd, workdir, log, progress=None, screen=None):
    """Run an engine command in ``workdir``, calling ``progress(step)`` from its log's thermo lines.

    Screen output goes to the file ``screen`` (or is discarded). Returns (exit code, stderr, wall s).
    An exception raised by ``progress`` stops the engine and propagates.
    """
    env = dict(os.environ, OMP_NUM_THREADS="1")
    start = time.perf_counter()
    with open(screen or os.devnull, "w") as out:
        proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdout=out, stderr=subprocess.PIPE, text=True)
        try:
            while True:
                try:
                    proc.wait(timeout=0.5)  # returns as soon as the engine exits
                    break
                except subprocess.TimeoutExpired:
                    pass
                if progress is not None:
                    step = last_thermo_step(log)
                    if step is not None:
                        progress(step)
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        wall = time.perf_counter() - start
        stderr = proc.stderr.read()
    return proc.returncode, stderr, wall


_STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]")


def last_thermo_step(log):
    """The last thermo step number written to a LAMMPS log (None if none yet)."""
    try:
        with open(log, "rb") as fh:
            fh.seek(max(0, os.path.getsize(log) - 4096))
            tail = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(tail):
        match = _STEP_LINE.match(line)
        if match:
            return int(match.group(1))
    return None


def deck_error(log, stderr=""):
    text = ""
    try:
        text = Path(log).read_text(errors="replace")
    except OSError:
        pass
    for line in (text + "\n" + (stderr or "")).splitlines():
        if line.startswith("ERROR"):
            return line.strip()
    tail = (stderr or text).strip().splitlines()[-3:]
    return " | ".join(tail) or "no ERROR line; see the log"
