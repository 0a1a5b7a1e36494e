"""Checkpoint files that cannot run code: one ``.npz`` of plain numeric arrays, read back with
``allow_pickle=False``, whose entry ``meta`` holds JSON text: the format version, the caller's
metadata and a sha256 over both. A truncated, tampered or foreign file is refused with one line.

Nested state (dicts, lists, tuples, arrays, numbers, None) is split into its JSON part and its
arrays by :func:`pack` and joined back by :func:`unpack`; JSON writes floats as their shortest
repr, which reads back to the same double, so a restored state is bit-identical.
"""

import hashlib
import json

import numpy as np

from hybridgran.errors import InputError
from hybridgran.io.files import atomic_path

FORMAT = "hybridgran-checkpoint"
VERSION = 4
_ARRAY = "__array__"  # marks an array's place in the JSON part


def pack(state, arrays, prefix="a"):
    """The JSON part of ``state``; its arrays are moved into ``arrays`` under names from ``prefix``."""
    if isinstance(state, np.ndarray):
        name = f"{prefix}{len(arrays)}"
        arrays[name] = np.ascontiguousarray(state)
        return {_ARRAY: name}
    if isinstance(state, dict):
        return {str(k): pack(v, arrays, prefix) for k, v in state.items()}
    if isinstance(state, (list, tuple)):
        return [pack(v, arrays, prefix) for v in state]
    if isinstance(state, (np.bool_, np.integer, np.floating)):
        return state.item()
    return state


def unpack(obj, arrays):
    """Inverse of :func:`pack` (tuples come back as lists)."""
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY}:
            return arrays[obj[_ARRAY]]
        return {k: unpack(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [unpack(v, arrays) for v in obj]
    return obj


def digest(arrays, meta):
    """sha256 over ``meta`` as canonical JSON and the arrays' names, dtypes, shapes and bytes."""
    h = hashlib.sha256(json.dumps(meta, sort_keys=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def text_hash(obj):
    """sha256 of ``obj`` as canonical JSON (what a checkpoint records of its scene, law and materials)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def write(path, meta, arrays):
    """Write ``arrays`` and the JSON-able ``meta`` to ``path`` atomically (a kill leaves the old file)."""
    if "meta" in arrays:
        raise ValueError("'meta' is reserved for the checkpoint's metadata")
    arrays = {name: np.ascontiguousarray(a) for name, a in arrays.items()}  # read back C-ordered, as the kernels take
    head = {"format": FORMAT, "version": VERSION, "sha256": digest(arrays, meta), "meta": meta}
    blob = np.frombuffer(json.dumps(head, allow_nan=True).encode(), dtype=np.uint8)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, meta=blob, **arrays)


def read(path):
    """(meta, arrays) of the checkpoint at ``path``; InputError naming the file if it is not one
    this version wrote, or its arrays do not match their checksum."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        head = json.loads(arrays.pop("meta").tobytes().decode())
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib and numpy raise many types for a damaged file
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise InputError(f"{path}: not a hybridgran checkpoint")
    if head.get("version") != VERSION:
        raise InputError(f"{path}: checkpoint version {head.get('version')!r}, this hybridgran reads {VERSION}")
    numeric = all(a.dtype.kind in "biuf" for a in arrays.values())
    if not numeric or head.get("sha256") != digest(arrays, head.get("meta")):
        raise InputError(f"{path}: checkpoint does not match its checksum (damaged or edited)")
    return head.get("meta"), arrays
