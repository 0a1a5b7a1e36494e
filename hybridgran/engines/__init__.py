"""External DEM engines behind one interface: :func:`get` gives the engine object of a name in
:data:`ENGINES` (:class:`hybridgran.engines.base.Engine`: ``available()``, ``version()``,
``command(...)``, ``run(...)``), :func:`deck_path` a deck shipped with the package, and
:func:`read_status` / :func:`deck_parameters` what a deck writes besides its dumps, and
:func:`contact_model` the record of the contact model (``lammps_inputs/granular_model.in``) a run used.

Decks in ``lammps_inputs/`` (installed as ``hybridgran/engines/decks``) are the single source of the
physics; Python only substitutes ``-var`` values. Nothing here imports LAMMPS at module import time.
"""

import importlib
from pathlib import Path

from hybridgran.errors import EngineError, InputError

ENGINES = ("lammps", "liggghts")
DECK_DIR = Path(__file__).resolve().parent / "decks"  # a link to lammps_inputs/ in the source tree


def check_name(name):
    """``name`` if it is one of :data:`ENGINES`, else an InputError listing them (imports no engine)."""
    if name not in ENGINES:
        raise InputError(f"engine {name!r}: unknown; engines: {', '.join(ENGINES)}")
    return name


def get(name):
    """The engine object of ``name`` (one of :data:`ENGINES`); its module is imported now."""
    return importlib.import_module(f"hybridgran.engines.{check_name(name)}").ENGINE


def deck_path(name):
    """Path of a deck shipped with the package (``lammps_inputs/`` of the source tree)."""
    path = DECK_DIR / name
    if not path.is_file():
        raise EngineError(f"deck {name!r} not found in {DECK_DIR}")
    return path


def _key_values(words):
    """['key', 'value', ...] -> {key: value as a float, or as written where it is not a number}."""
    return {key: _number(value) for key, value in zip(words[::2], words[1::2])}


def read_status(path):
    """A status file a deck writes ('key value' pairs: settle.txt, collapse.txt, geometry.txt) -> dict."""
    try:
        words = Path(path).read_text().split()
    except OSError:
        raise EngineError(f"{path}: the deck did not write its status line; see the log beside it") from None
    return _key_values(words)


def deck_parameters(log):
    """The derived parameters a deck and its contact model print on 'HYBRIDGRAN' log lines (grains, Fref,
    kR, xgt, ...), merged; the first value of a key printed twice counts."""
    try:
        text = Path(log).read_text(errors="replace")
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        if line.startswith("HYBRIDGRAN "):
            out = {**_key_values(line.split()[1:]), **out}
    return out


# the -var inputs of lammps_inputs/granular_model.in (and of its LIGGGHTS mapping), and what it prints
CONTACT_INPUTS = ("E", "rest", "nu", "mu", "muw", "mur", "sigref", "d")
CONTACT_DERIVED = ("Fref", "kR", "xgt")


def contact_model(engine, variables, log):
    """A summary's record of the contact model a run used: its file, the inputs passed to it and the
    values it derived (its 'HYBRIDGRAN' log lines: Fref, kR, xgt in LAMMPS)."""
    return {
        "file": get(engine).contact_model,
        "inputs": {k: _number(variables[k]) for k in CONTACT_INPUTS if k in variables},
        "derived": {k: v for k, v in deck_parameters(log).items() if k in CONTACT_DERIVED},
    }


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return value
