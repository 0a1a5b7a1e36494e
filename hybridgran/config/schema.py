"""Validated TOML configuration shared by materials and scene files.

A schema maps ``section.key`` to a :class:`Field` (type, allowed range, default, unit). Unknown keys,
missing required keys and values out of range raise :class:`InputError` naming the field.
"""

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from hybridgran.errors import InputError

REQUIRED = object()


@dataclass(frozen=True)
class Field:
    kind: type
    default: object = REQUIRED
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None
    lo_open: bool = False
    help: str = ""

    def check(self, name, value, where):
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if self.kind is list:
            if not isinstance(value, list):
                raise InputError(f"{where}: '{name}' must be a list, got {value!r}")
            bad = [v for v in value if self.choices and v not in self.choices]
            if bad:
                raise InputError(f"{where}: '{name}' has {bad}; allowed: {list(self.choices)}")
            return value
        if not isinstance(value, self.kind) or (self.kind is not bool and isinstance(value, bool)):
            raise InputError(f"{where}: '{name}' must be {self.kind.__name__}, got {value!r}")
        if self.kind is float and not math.isfinite(value):  # NaN fails every range comparison
            raise InputError(f"{where}: '{name}' = {value!r}; must be a finite number{self._range()}")
        if self.choices is not None and value not in self.choices:
            raise InputError(f"{where}: '{name}' = {value!r}; allowed: {list(self.choices)}")
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            op = ">" if self.lo_open else ">="
            raise InputError(
                f"{where}: '{name}' = {value!r} out of range; must be {op} {self.lo}"
                + (f" and <= {self.hi}" if self.hi is not None else "")
            )
        if self.hi is not None and value > self.hi:
            raise InputError(f"{where}: '{name}' = {value!r} out of range; must be <= {self.hi}")
        return value

    def _range(self):
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo}")
        if self.hi is not None:
            parts.append(f"<= {self.hi}")
        return f" ({' and '.join(parts)})" if parts else ""


def read_toml(path):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (TOML expected)") from None


def validate(raw, schema, where):
    """Flatten ``raw`` (nested TOML dict) against ``schema`` {'section.key': Field}; return a flat dict."""
    flat = {}
    for section, body in raw.items():
        if not isinstance(body, dict):
            raise InputError(f"{where}: top-level key '{section}' must be a [section]")
        for key, value in body.items():
            flat[f"{section}.{key}"] = value
    unknown = sorted(set(flat) - set(schema))
    if unknown:
        raise InputError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(schema)}")
    out = {}
    for name, field in schema.items():
        if name in flat:
            out[name] = field.check(name, flat[name], where)
        elif field.default is REQUIRED:
            raise InputError(f"{where}: missing required key '{name}'")
        else:
            out[name] = field.default
    return out


def parse_overrides(items, schema):
    """Turn CLI ``--set section.key=value`` strings into typed values (TOML syntax for the value)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise InputError(f"--set {item!r}: expected key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if key not in schema:
            raise InputError(f"--set {key}: unknown key; known keys: {sorted(schema)}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word such as one-sided
        out[key] = value
    return out


def nest(flat):
    """Inverse of the flattening in :func:`validate` (for writing provenance)."""
    out = {}
    for name, value in flat.items():
        section, key = name.split(".", 1)
        out.setdefault(section, {})[key] = value
    return out
