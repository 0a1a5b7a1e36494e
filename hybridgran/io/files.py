"""Atomic output: every file is written to a temporary name in the same folder, then renamed."""

import csv
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from hybridgran.io.children import hold_stops


def output_folder(path, what="--out"):
    """``path`` as an output folder, made if missing and checked writable now, before any work: a
    file, a folder under a file or an unwritable folder is an :class:`InputError` naming it."""
    from hybridgran.errors import InputError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: {what} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except (FileExistsError, NotADirectoryError):
        raise InputError(f"{path}: {what} lies under a file, not a folder") from None
    except OSError as exc:
        raise InputError(f"{path}: {what} is not writable ({exc.strerror})") from None
    return path


def provenance_path(path):
    """``path`` as a run's provenance records it: a file shipped with the package as
    ``hybridgran/<path inside the package>`` (the same on every machine), any other file as given."""
    package = Path(__file__).resolve().parents[1]
    try:  # absolute but not resolved: the decks are reached through the package's link to lammps_inputs/
        return "hybridgran/" + Path(os.path.abspath(path)).relative_to(package).as_posix()
    except ValueError:
        return str(path)


TEMPORARY_MARK = ".tmp-"  # in the names of atomic_path's temporaries: .NAME.tmp-XXXXXXXX.SUFFIX


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds
    (a killed process can leave the temporary: :func:`remove_temporaries`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        with hold_stops():  # a SIGTERM between making the temporary and naming it would leave it behind
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMPORARY_MARK}", suffix=path.suffix, dir=path.parent)
            os.close(fd)
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; outputs are meant to be shared
        os.replace(tmp, path)
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def remove_temporaries(*folders):
    """Remove the temporaries :func:`atomic_path` left in ``folders`` (not below them) when a process
    was killed while writing; returns their paths."""
    stale = [p for folder in folders for p in Path(folder).glob(f".*{TEMPORARY_MARK}*") if p.is_file()]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        if not np.isfinite(value):
            return None  # JSON has no NaN/inf: write null rather than invalid JSON
        return value
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path, data):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")
    return Path(path)


def read_json(path):
    return json.loads(Path(path).read_text())


def write_csv(path, columns):
    """Write a dict of equal-length columns (names carry units, e.g. ``time_s``)."""
    names = list(columns)
    n = len(columns[names[0]]) if names else 0
    for name in names:
        if len(columns[name]) != n:
            raise ValueError(f"column {name!r} has {len(columns[name])} rows, expected {n}")
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        for i in range(n):
            writer.writerow([_csv_cell(columns[name][i]) for name in names])
    return Path(path)


def _csv_cell(value):
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return value


def read_csv(path):
    """Read a CSV into a dict of columns; numeric columns become float arrays."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    names, body = rows[0], rows[1:]
    out = {}
    for j, name in enumerate(names):
        values = [r[j] for r in body]
        try:
            out[name] = np.array([float(v) for v in values])
        except ValueError:
            out[name] = np.array(values)
    return out
