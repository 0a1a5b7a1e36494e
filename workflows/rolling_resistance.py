"""Does the rolling resistance set the DEM's angle of repose? The whole chain for a second material.

The glass beads' rolling friction mu_r = 0.1 (hybridgran/data/materials/glass_beads.toml) stands in
for bead shape; it is not a measured property. The DEM collapse with it rests steeper than the
paper's 25° (docs/measurements.md). This runs the same chain for the beads and for the beads with a
second value (default mu_r = 0.02), every other value the same: calibrate (the shear cell), then
``hybridgran validate`` (the SPH law forms with that law beside the DEM series of that material),
and tabulates the deposits side by side. It compares; it fits nothing to the paper's angle.

    python workflows/rolling_resistance.py --out runs/rolling --np 2
    python workflows/rolling_resistance.py --out runs/rolling --np 2 --calibration paper   # hours

OUT/mur<value>/ holds each material's calibration/ and validate/; OUT/rolling_resistance.json and
.md the table. Finished steps are reused (validate by its case hashes; a calibration whose law.json
exists is kept).
"""

import argparse
import json
import re
from pathlib import Path

from hybridgran import api, validation
from hybridgran.config.materials import load_materials
from hybridgran.io.files import provenance_path, write_json

DEFAULT_VARIANT = 0.02


def material_file(out, mur):
    """The packaged beads' file with rolling_friction = ``mur`` (its text, so every other value and
    comment is the packaged one); the packaged file itself for its own value."""
    source = Path(load_materials().source)
    if mur == load_materials().rolling_friction:
        return source
    text, n = re.subn(r"(?m)^rolling_friction = .*$", f"rolling_friction = {mur!r}", source.read_text())
    if n != 1:
        raise ValueError(f"{source}: expected one rolling_friction line, found {n}")
    path = Path(out) / f"glass_beads_mur{mur:g}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.replace('name = "glass-beads-200um"', f'name = "glass-beads-200um-mur{mur:g}"'))
    return path


def chain(out, mur, *, calibration_preset, validate_preset, nprocs, log):
    """Calibrate and validate for rolling friction ``mur``; the validation dict."""
    folder = Path(out) / f"mur{mur:g}"
    materials = material_file(folder, mur)
    law = folder / "calibration" / "law.json"
    if not law.is_file():
        log(f"mu_r = {mur:g}: calibrating ({calibration_preset})")
        api.calibrate(preset=calibration_preset, out=folder / "calibration", materials=str(materials), jobs=2)
    log(f"mu_r = {mur:g}: validating ({validate_preset})")
    return validation.validate(
        validate_preset, folder / "validate", law=law, materials=materials, nprocs=nprocs, log=log
    )


def table(results):
    """One row per material: the DEM reference and finest run, and each SPH form against them."""
    rows = []
    for mur, v in results.items():
        ref = v["reference"]
        dem = [r for r in v["rows"] if r["engine"] == validation.REFERENCE_ENGINE]
        finest = min(dem, key=lambda r: r["grain_diameter_m"])
        sph = {r["law_form"]: r for r in v["rows"] if r["engine"] == "sph"}
        rows.append(
            {
                "rolling_friction": mur,
                "reference_runout_m": ref["runout_m"],
                "reference_angle_deg": ref["angle_of_repose_deg"],
                "reference_uncertainty": ref["uncertainty"],
                "finest_dem_grain_diameter_m": finest["grain_diameter_m"],
                "finest_dem_runout_m": finest["runout_m"],
                "finest_dem_angle_deg": finest["angle_of_repose_deg"],
                "sph": {
                    form: {k: r[k] for k in ("runout_m", "angle_of_repose_deg", "err_profile_l2_final", "diagnosis")}
                    for form, r in sph.items()
                },
            }
        )
    return rows


def markdown(rows):
    forms = sorted({f for r in rows for f in r["sph"]})
    head = "| μr | DEM reference: runout (mm), angle (°) | finest DEM | " + " | ".join(
        f"SPH {f}: runout, angle, L2 final" for f in forms
    )
    lines = [head + " |", "|---" * (3 + len(forms)) + "|"]
    for r in rows:
        cells = [
            f"{r['rolling_friction']:g}",
            f"{r['reference_runout_m'] * 1e3:.1f}, {r['reference_angle_deg']:.1f}",
            f"{r['finest_dem_grain_diameter_m'] * 1e3:g} mm: {r['finest_dem_runout_m'] * 1e3:.1f}, "
            f"{r['finest_dem_angle_deg']:.1f}",
        ]
        for f in forms:
            s = r["sph"].get(f)
            cells.append(
                "stopped"
                if s is None or s["diagnosis"]
                else f"{s['runout_m'] * 1e3:.1f}, {s['angle_of_repose_deg']:.1f}, {s['err_profile_l2_final']:.3f}"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--variant", type=float, default=DEFAULT_VARIANT, help="the second rolling friction")
    p.add_argument("--calibration", default="quick", choices=("quick", "paper"))
    p.add_argument("--preset", default="quick", choices=sorted(validation.PRESETS), help="validate preset")
    p.add_argument("--np", type=int, default=1, help="MPI ranks of each DEM run")
    args = p.parse_args(argv)
    log = lambda m: print(m, flush=True)  # noqa: E731
    results = {
        mur: chain(
            args.out, mur, calibration_preset=args.calibration, validate_preset=args.preset, nprocs=args.np, log=log
        )
        for mur in (load_materials().rolling_friction, args.variant)
    }
    rows = table(results)
    write_json(
        args.out / "rolling_resistance.json",
        {
            "calibration_preset": args.calibration,
            "validate_preset": args.preset,
            "materials": {f"{m:g}": provenance_path(material_file(args.out / f"mur{m:g}", m)) for m in results},
            "rows": rows,
        },
    )
    (args.out / "rolling_resistance.md").write_text(markdown(rows), encoding="utf-8")
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
