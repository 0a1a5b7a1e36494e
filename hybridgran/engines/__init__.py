"""External DEM engines behind one interface: :func:`get` gives the engine object of a name in
:data:`ENGINES` (:class:`hybridgran.engines.base.Engine`: ``available()``, ``version()``,
``command(...)``, ``run(...)``), :func:`deck_path` a deck shipped with the package, and
:func:`read_status` / :func:`deck_parameters` what a deck writes besides its dumps.

Decks in ``lammps_inputs/`` (installed as ``hybridgran/engines/decks``) are the single source of the
physics; Python only substitutes ``-var`` values. Nothing here imports LAMMPS at module import time.
"""

import importlib
from pathlib import Path

from hybridgran.errors import EngineError, InputError

ENGINES = ("lammps", "liggghts")
DECK_DIR = Path(__file__).resolve().parent / "decks"  # a link to lammps_inputs/ in the source tree


def get(name):
    """The engine object of ``name`` (one of :data:`ENGINES`); its module is imported now."""
    if name not in ENGINES:
        raise InputError(f"engine {name!r}: unknown; engines: {', '.join(ENGINES)}")
    return importlib.import_module(f"hybridgran.engines.{name}").ENGINE


def deck_path(name):
    """Path of a deck shipped with the package (``lammps_inputs/`` of the source tree)."""
    path = DECK_DIR / name
    if not path.is_file():
        raise EngineError(f"deck {name!r} not found in {DECK_DIR}")
    return path


def _key_values(words):
    """['key', 'value', ...] -> {key: value as a float, or as written where it is not a number}."""
    out = {}
    for key, value in zip(words[::2], words[1::2]):
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def read_status(path):
    """A status file a deck writes ('key value' pairs: settle.txt, collapse.txt, geometry.txt) -> dict."""
    try:
        words = Path(path).read_text().split()
    except OSError:
        raise EngineError(f"{path}: the deck did not write its status line; see the log beside it") from None
    return _key_values(words)


def deck_parameters(log):
    """The derived contact parameters a deck prints on its 'HYBRIDGRAN' log line (kR, rest_liggghts, ...)."""
    try:
        text = Path(log).read_text(errors="replace")
    except OSError:
        return {}
    for line in text.splitlines():
        if line.startswith("HYBRIDGRAN "):
            return _key_values(line.split()[1:])
    return {}
