"""Streaming reader of LAMMPS text dumps: ``dump custom`` (atoms) and ``dump local`` (contacts).

A frame is parsed as a block: the header line by line, the numeric body in one ``np.loadtxt`` call,
so peak memory is one frame. Columns are found by *role* from the ``ITEM: ATOMS ...`` /
``ITEM: ENTRIES ...`` header; a mapping ``{role: column name}`` overrides the default names (local
dumps name columns like ``c_pl[1]`` unless ``dump_modify colname`` renamed them).

Contact convention (ours, see :mod:`hybridgran.dem.cellstate`): ``dx dy dz`` = x(id1) - x(id2) (minimum
image), ``fx fy fz`` (+ ``ftx fty ftz``) = force on id1 from id2. LAMMPS ``compute pair/local dx dy dz
fx fy fz p1 p2 p3`` with ``pair granular`` already writes this: see ``lammps_inputs/dump_snippet``.
"""

from itertools import islice
from typing import NamedTuple

import numpy as np

from hybridgran.errors import InputError

ROLES = {
    "atoms": {"required": ("id", "x", "y", "z", "vx", "vy", "vz", "radius", "mass"), "optional": ()},
    "contacts": {"required": ("id1", "id2", "fx", "fy", "fz"), "optional": (("ftx", "fty", "ftz"), ("dx", "dy", "dz"))},
}
_BODY_ITEM = {
    "atoms": ("ITEM: ATOMS", "ITEM: NUMBER OF ATOMS"),
    "contacts": ("ITEM: ENTRIES", "ITEM: NUMBER OF ENTRIES"),
}


class Frame(NamedTuple):
    """One dump frame.

    timestep: int; box: (3, 2) float array [[xlo, xhi], [ylo, yhi], [zlo, zhi]] in m;
    periodic: (3,) bool array from ``ITEM: BOX BOUNDS pp pp ff``; columns: {role: (n,) float array}
    (optional contact roles only when present); time: ``ITEM: TIME`` value in s, or None.
    """

    timestep: int
    box: np.ndarray
    periodic: np.ndarray
    columns: dict
    time: float | None


def roles_of(kind):
    """All role names of ``kind`` ('atoms' or 'contacts')."""
    spec = ROLES[kind]
    return spec["required"] + tuple(r for group in spec["optional"] for r in group)


def split_mapping(mapping):
    """Split one ``{role: column}`` mapping into ``{'atoms': {...}, 'contacts': {...}}``."""
    out = {"atoms": {}, "contacts": {}}
    for role, column in (mapping or {}).items():
        kind = next((k for k in ROLES if role in roles_of(k)), None)
        if kind is None:
            raise InputError(
                f"--map {role}={column}: unknown role {role!r}; roles: "
                f"{list(roles_of('atoms')) + list(roles_of('contacts'))}"
            )
        out[kind][role] = column
    return out


def parse_map_items(items):
    """CLI ``ROLE=COLUMN`` strings -> ``{role: column}``."""
    mapping = {}
    for item in items or ():
        role, sep, column = item.partition("=")
        if not sep or not role.strip() or not column.strip():
            raise InputError(f"--map {item!r}: expected ROLE=COLUMN, e.g. fx=c_pl[4]")
        mapping[role.strip()] = column.strip()
    split_mapping(mapping)  # rejects unknown roles now, not at the first frame
    return mapping


def _column_index(names, kind, mapping, path):
    """{role: column position} for a header's column ``names``; InputError names a missing role."""
    want = {role: (mapping or {}).get(role, role) for role in roles_of(kind)}
    found = {role: names.index(col) for role, col in want.items() if col in names}
    for role in ROLES[kind]["required"]:
        if role not in found:
            raise InputError(
                f"{path}: no column for role {role!r} (looked for {want[role]!r}); "
                f"columns present: {names}; map one with --map {role}=COLUMN"
            )
    for group in ROLES[kind]["optional"]:
        present = [r for r in group if r in found]
        if present and len(present) != len(group):
            raise InputError(f"{path}: roles {list(group)} must come together; found only {present} in columns {names}")
    return found


class _Lines:
    """A dump file read line by line with the line number, for messages that name file and line."""

    def __init__(self, fh, path):
        self.fh, self.path, self.lineno = fh, path, 0

    def next(self, expect=None):
        """The next line, stripped; at the end of the file None if ``expect`` is None, else InputError."""
        try:
            line = self.fh.readline()
        except UnicodeDecodeError:
            raise InputError(f"{self.path}: line {self.lineno + 1}: not text (a LAMMPS text dump expected)") from None
        self.lineno += 1
        if not line and expect is not None:
            raise InputError(f"{self.path}: truncated at line {self.lineno}: expected {expect}")
        return line.strip() if line else None

    def value(self, what, convert):
        text = self.next(what)
        try:
            return convert(text)
        except ValueError:
            raise InputError(f"{self.path}: line {self.lineno}: expected {what}, got {text!r}") from None

    def rows(self, n, timestep, ncol):
        """The next ``n`` rows as an (n, ncol) float array, parsed by numpy in one call."""
        first = self.lineno + 1
        try:
            lines = list(islice(self.fh, n))
        except UnicodeDecodeError:
            raise InputError(f"{self.path}: after line {self.lineno}: not text (a LAMMPS text dump expected)") from None
        self.lineno += len(lines)
        if len(lines) < n:
            raise InputError(
                f"{self.path}: truncated at line {self.lineno + 1}: timestep {timestep} "
                f"expects {n} rows from line {first}, found {len(lines)}"
            )
        if n == 0:
            return np.empty((0, ncol))
        try:
            data = np.loadtxt(lines, ndmin=2)
        except ValueError as exc:
            raise InputError(
                f"{self.path}: unreadable rows in lines {first}-{self.lineno} (timestep {timestep}): {exc}"
            ) from None
        if data.shape[1] != ncol:
            raise InputError(
                f"{self.path}: lines {first}-{self.lineno}: {data.shape[1]} values per row, "
                f"the header names {ncol} columns"
            )
        bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
        if bad.size:  # NaN or inf would drop out of the cell's sums unseen
            raise InputError(
                f"{self.path}: line {first + int(bad[0])}: non-finite value (timestep {timestep}); "
                f"{bad.size} row(s) of this frame hold NaN or inf"
            )
        return data


def _lo_hi(text):
    lo, hi = text.split()[:2]
    return float(lo), float(hi)


def _read_header(lines, kind):
    """(timestep, time or None, row count, box (3, 2), periodic (3,), column names); None at the end."""
    body_item, count_item = _BODY_ITEM[kind]
    item = ""
    while item == "":  # blank lines between frames
        item = lines.next()
    if item is None:
        return None
    timestep = time = n = box = periodic = None
    while not item.startswith(body_item):
        if item == "ITEM: UNITS":
            units = lines.next("a unit style")
            if units != "si":
                raise InputError(f"{lines.path}: line {lines.lineno}: units {units!r}; hybridgran reads SI dumps only")
        elif item == "ITEM: TIME":
            time = lines.value("a time", float)
        elif item == "ITEM: TIMESTEP":
            timestep = lines.value("a timestep", int)
        elif item == count_item:
            n = lines.value("a row count", int)
            if n < 0:
                raise InputError(f"{lines.path}: line {lines.lineno}: row count {n}; must be >= 0")
        elif item.startswith("ITEM: BOX BOUNDS"):
            flags = item.split()[3:]
            if len(flags) != 3:
                raise InputError(f"{lines.path}: line {lines.lineno}: only orthogonal boxes are supported: {item!r}")
            periodic = np.array([f == "pp" for f in flags])
            box = np.array([lines.value("box bounds 'lo hi'", _lo_hi) for _ in range(3)])
        else:
            raise InputError(f"{lines.path}: line {lines.lineno}: unexpected {item!r} in a {kind} dump")
        item = lines.next(body_item)
    if timestep is None or n is None or box is None:
        raise InputError(
            f"{lines.path}: line {lines.lineno}: frame header lacks TIMESTEP, {count_item[6:]} or BOX BOUNDS"
        )
    return timestep, time, n, box, periodic, item.split()[2:]


def iter_frames(path, kind, mapping=None):
    """Yield the :class:`Frame` s of a LAMMPS text dump one at a time (a generator).

    kind: 'atoms' (``dump custom``; roles id x y z vx vy vz radius mass) or 'contacts' (``dump local``;
    roles id1 id2 fx fy fz, optional ftx fty ftz, optional dx dy dz). mapping: {role: column name}.
    Raises InputError for a missing role, a triclinic box, non-SI units, or a truncated/unreadable
    file (naming the file and line).
    """
    if kind not in ROLES:
        raise InputError(f"dump kind must be one of {list(ROLES)}, got {kind!r}")
    stray = sorted(set(mapping or {}) - set(roles_of(kind)))
    if stray:
        raise InputError(f"{path}: roles {stray} are not {kind} roles; {kind} roles: {list(roles_of(kind))}")
    try:
        fh = open(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot open dump file ({exc.strerror})") from None
    with fh:
        lines, index = _Lines(fh, path), {}
        while (header := _read_header(lines, kind)) is not None:
            timestep, time, n, box, periodic, names = header
            if tuple(names) not in index:
                index[tuple(names)] = _column_index(names, kind, mapping, path)
            data = lines.rows(n, timestep, len(names))
            columns = {role: data[:, j].copy() for role, j in index[tuple(names)].items()}
            yield Frame(timestep, box, periodic, columns, time)
