"""A collapse run's output folder, read back and validated: ``summary.json`` (the one summary schema
every engine writes, :data:`SUMMARY_SCHEMA`), ``profiles.csv`` and its packing-fraction PNGs."""

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridgran import engines
from hybridgran.errors import InputError

DEM_ENGINES = engines.ENGINES
ENGINES = ("sph", *DEM_ENGINES)  # the engines a collapse summary.json may name
PROFILE_COLUMNS = ("time_s", "x_m", "height_m")
SUMMARY_SCHEMA = {  # the fields every collapse summary.json carries (SPH and DEM alike): field -> kind
    "engine": "engine",
    "scene": "str",
    "n_particles": "count",
    "n_steps": "count",
    "t_end_s": "number",
    "wall_time_s": "number",
    "initial_width_m": "positive",
    "initial_height_m": "positive",
    "runout_m": "measure",
    "final_height_m": "measure",
    "angle_of_repose_deg": "measure",
    "at_rest": "bool",
}
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class CollapseRun:
    """One collapse run read from its output directory; lengths in m, times in s.

    profiles: {time_s: (x (M,), h (M,))} sorted by time, each profile sorted by x.
    ``measure`` fields written as null (NaN in the engine) read as NaN.
    """

    path: Path
    label: str
    summary: dict
    profiles: dict
    packing_maps: tuple
    two_sided: bool
    sidedness_assumed: bool
    L0_m: float

    @property
    def engine(self):
        return self.summary["engine"]

    @property
    def H0_m(self):
        return float(self.summary["initial_height_m"])

    @property
    def aspect_ratio(self):
        return self.H0_m / self.L0_m

    @property
    def times(self):
        return np.array(sorted(self.profiles))

    @property
    def final_profile(self):
        return self.profiles[max(self.profiles)]

    def measure(self, name):
        value = self.summary.get(name)
        return float("nan") if value is None else float(value)


def load_run(run_dir):
    """Read and validate one run directory; raise InputError naming the file and what is wrong."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a directory (each DIR is the output folder of one collapse run)")
    summary = _read_summary(run_dir / "summary.json")
    profiles = _read_profiles(run_dir / "profiles.csv")
    two_sided, assumed = _sidedness(summary)
    L0 = float(summary["initial_width_m"])
    maps = tuple(
        sorted(
            (
                p
                for p in run_dir.iterdir()
                if p.is_file() and p.suffix.lower() == ".png" and "packing" in p.name.lower()
            ),
            key=lambda p: _natural_key(p.name),
        )
    )
    return CollapseRun(run_dir, run_label(summary, run_dir), summary, profiles, maps, two_sided, assumed, L0)


ENGINE_NAMES = {"sph": "SPH", "lammps": "LAMMPS", "liggghts": "LIGGGHTS"}


def run_label(summary, run_dir):
    """What tells runs apart in a report: engine, scene, SPH spacing or DEM grain size, the SPH's law
    (its calibration preset, or its file name), e.g. 'SPH, one-sided, spacing 1.23 mm, law paper preset'."""
    engine = summary["engine"]
    parts = [ENGINE_NAMES.get(engine, engine), str(summary.get("scene") or Path(run_dir).resolve().name)]
    resolution = summary.get("resolution") if isinstance(summary.get("resolution"), dict) else {}
    spacing = resolution.get("spacing_m", summary.get("spacing_m"))
    if engine == "sph" and spacing:
        parts.append(f"spacing {float(spacing) * 1e3:.3g} mm")
    if engine != "sph" and summary.get("grain_diameter_m"):
        parts.append(f"grains {float(summary['grain_diameter_m']) * 1e3:.3g} mm")
    if engine == "sph" and summary.get("law"):
        parts.append(f"law {_law_name(summary['law'])}")
    return ", ".join(parts)


def _law_name(law):
    if isinstance(law, dict):
        preset = (law.get("provenance") or {}).get("preset")
        name = preset.get("name") if isinstance(preset, dict) else preset
        if name:
            return f"{name} preset"
        law = law.get("path") or "?"
    return Path(str(law)).stem


def _read_summary(path):
    if not path.is_file():
        raise InputError(
            f"{path}: missing (a run directory needs summary.json, profiles.csv and its packing-fraction PNGs)"
        )
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from None
    if not isinstance(summary, dict):
        raise InputError(f"{path}: must hold a JSON object, not {type(summary).__name__}")
    if summary.get("status") == "partial":  # written at a checkpoint of a run still going or stopped
        raise InputError(f"{path}: the run has not finished (status partial): continue it with --resume")
    missing = [k for k in SUMMARY_SCHEMA if k not in summary]
    if summary.get("engine") in DEM_ENGINES and "grain_diameter_m" not in summary:
        missing.append("grain_diameter_m")
    if missing:
        raise InputError(f"{path}: missing field(s) {', '.join(missing)}")
    for key, kind in SUMMARY_SCHEMA.items():
        _check_field(summary[key], kind, path, key)
    if summary["engine"] in DEM_ENGINES:
        _number(summary["grain_diameter_m"], path, "grain_diameter_m", positive=True)
    _check_sph_fields(summary, path)
    return summary


def _check_sph_fields(summary, path):
    """law_form one of the scene's law forms; loose_fraction_at_rest null or a fraction."""
    from hybridgran.config.scene import LAW_FORMS

    if "law_form" in summary and summary["law_form"] not in LAW_FORMS:
        raise InputError(f"{path}: law_form must be one of {', '.join(LAW_FORMS)}, got {summary['law_form']!r}")
    loose = summary.get("loose_fraction_at_rest")
    if loose is not None and not 0.0 <= _number(loose, path, "loose_fraction_at_rest") <= 1.0:
        raise InputError(f"{path}: loose_fraction_at_rest must lie in [0, 1], got {loose!r}")


def _check_field(value, kind, path, key):
    if kind == "engine":
        if value not in ENGINES:
            raise InputError(f"{path}: engine must be one of {', '.join(ENGINES)}, got {value!r}")
    elif kind == "str":
        if not isinstance(value, str) or not value:
            raise InputError(f"{path}: {key} must be a non-empty string, got {value!r}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise InputError(f"{path}: {key} must be true or false, got {value!r}")
    elif kind == "count":
        whole = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        if isinstance(value, bool) or not whole or value < 0:
            raise InputError(f"{path}: {key} must be a whole number >= 0, got {value!r}")
    elif kind == "measure":  # null allowed: the engine found no value (written NaN)
        if value is not None:
            _number(value, path, key)
    else:
        _number(value, path, key, positive=(kind == "positive"))


def _number(value, path, key, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{path}: {key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"{path}: {key} must be > 0, got {value!r}")
    if not positive and key.endswith(("_s", "_m")) and value < 0:
        raise InputError(f"{path}: {key} must be >= 0, got {value!r}")
    return float(value)


def _read_profiles(path):
    if not path.is_file():
        raise InputError(f"{path}: missing (columns {', '.join(PROFILE_COLUMNS)} expected)")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise InputError(f"{path}: empty (header {', '.join(PROFILE_COLUMNS)} expected)")
    header = [name.strip() for name in rows[0]]
    missing = [c for c in PROFILE_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (header: {', '.join(header)})")
    index = [header.index(c) for c in PROFILE_COLUMNS]
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        try:
            values.append([float(row[i]) for i in index])
        except (IndexError, ValueError):
            raise InputError(
                f"{path}: line {line}: expected numbers in {', '.join(PROFILE_COLUMNS)}, got {row}"
            ) from None
    if not values:
        raise InputError(f"{path}: no profile rows")
    data = np.array(values)
    if not np.all(np.isfinite(data)):
        line = 2 + int(np.nonzero(~np.all(np.isfinite(data), axis=1))[0][0])
        raise InputError(f"{path}: non-finite value near line {line}")
    profiles = {}
    for t in np.unique(data[:, 0]):
        sel = data[:, 0] == t
        x, h = data[sel, 1], data[sel, 2]
        order = np.argsort(x, kind="stable")
        profiles[float(t)] = (x[order], h[order])
    return profiles


def _sidedness(summary):
    """(two_sided, assumed): geometry.kind, else ``sides``, else the scene name, else one-sided (assumed)."""
    geometry = summary.get("geometry")
    kind = geometry.get("kind") if isinstance(geometry, dict) else summary.get("sides")
    if kind in ("one-sided", "two-sided", "static"):
        return kind == "two-sided", False
    scene = str(summary.get("scene", "")).lower().replace("_", "-")
    if "two-sided" in scene or "one-sided" in scene:
        return "two-sided" in scene, False
    return False, True


def is_png(path):
    with open(path, "rb") as fh:
        return fh.read(8) == _PNG_MAGIC


def _natural_key(name):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]
