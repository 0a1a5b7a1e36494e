"""Errors and warnings a user sees as one line from the CLI (no traceback)."""


class HybridgranError(Exception):
    """Base class of errors reported to the user as one line."""


class InputError(HybridgranError, ValueError):
    """A scene, materials, law or dump file (or a CLI value) is invalid; the message names the field."""


class EngineError(HybridgranError, RuntimeError):
    """An external engine (LAMMPS, LIGGGHTS) is missing or failed; the message says which and why."""


class InstabilityError(HybridgranError, RuntimeError):
    """A solver detected a blow-up and stopped; the message is the diagnosis (term, particles, step)."""


class HybridgranWarning(UserWarning):
    """Base class of the warnings the CLI prints as one line."""


class LawRangeWarning(HybridgranWarning):
    """A run evaluated the law outside the bulk densities it was fitted to (clamped to the range's edge)."""
