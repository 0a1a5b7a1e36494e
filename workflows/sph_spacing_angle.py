"""The SPH deposit of the paper bed against the particle spacing, beside the friction its law form
carries: does the angle at rest approach the cone's friction angle as the flowing layer is resolved?

One-sided paper bed (the built-in scene, its law form), to rest, at each spacing from three starts
(the lattice, and two starts perturbed by 1e-3 spacings: the round-off spread of a single run).
2-D plane strain with the 5 mm channel's side-wall drag by default (cheap enough for 0.44 mm), and
the quasi-3-D scene as run by `validate` with --dimension 3. A folder of an earlier code version is
reused run by run (same command line): give each version its own --out. The cone's shear-plane friction angle is
atan of :func:`hybridgran.sph.state.shear_plane_friction` at the bed's density: what a uniform layer
of the material, sheared to steady flow, rests at.

    python workflows/sph_spacing_angle.py --out docs/sph_spacing             # 2-D
    python workflows/sph_spacing_angle.py --out DIR --dimension 3 --starts 1 --spacings 0.00123 0.00087
"""

import argparse
import math
import statistics
from pathlib import Path

from hybridgran.bench.runs import perturbed, run_collapse_case
from hybridgran.cli.options import add_set
from hybridgran.config.scene import SCHEMA, load_scene
from hybridgran.config.schema import parse_overrides
from hybridgran.io.files import write_json
from hybridgran.sph.state import make_setup, shear_plane_friction

SPACINGS_M = (0.00246, 0.00174, 0.00123, 0.00087, 0.000615, 0.000435)
SEEDS = (None, 1, 2)  # None: the unperturbed lattice
SETTINGS = {"output.vtu": False, "output.figures": False, "sph.checkpoint_every": 0}
MEASURES = ("runout_m", "final_height_m", "angle_of_repose_deg", "loose_fraction_at_rest")


def cone_angle_deg(form, dimension):
    setup = make_setup(load_scene("one-sided", {"law.form": form, "physics.dimension": dimension}))
    return math.degrees(math.atan(shear_plane_friction(setup.qs, setup.law, setup.rho0)))


def run_series(out, form, dimension, spacings, timeout_s, starts=3, extra=None):
    rows = []
    for dx in spacings:
        for seed in SEEDS[:starts]:
            settings = {**SETTINGS, **(extra or {}), "law.form": form, "physics.dimension": dimension}
            settings["sph.spacing_m"] = dx
            if seed is not None:
                settings = perturbed(settings, seed)
            label = f"{form}_{dimension}d_dx{dx * 1e3:.3g}mm" + ("" if seed is None else f"_seed{seed}")
            print(label, flush=True)
            r = run_collapse_case(label, "one-sided", settings, out / "runs" / label, timeout_s=timeout_s, resume=True)
            s = r.summary or {}
            rows.append(
                {
                    "form": form,
                    "dimension": dimension,
                    "spacing_m": dx,
                    "seed": seed,
                    "status": r.status,
                    "n_particles": s.get("n_particles"),
                    "wall_time_s": r.wall_time_s,
                    "at_rest": s.get("at_rest"),
                    **{k: s.get(k) for k in MEASURES},
                }
            )
    return rows


def by_spacing(rows):
    """Per spacing: mean and spread (max - min) of each measure over the starts that finished."""
    out = []
    for dx in sorted({r["spacing_m"] for r in rows}, reverse=True):
        ok = [r for r in rows if r["spacing_m"] == dx and r["status"] == "ok"]
        entry = {"spacing_m": dx, "runs": len(ok), "n_particles": ok[0]["n_particles"] if ok else None}
        entry["at_rest"] = sum(bool(r["at_rest"]) for r in ok)
        for k in MEASURES:
            values = [r[k] for r in ok if r.get(k) is not None]
            entry[k] = statistics.fmean(values) if values else None
            entry[k + "_spread"] = max(values) - min(values) if len(values) > 1 else None
        out.append(entry)
    return out


def fmt(value, digits):
    return "" if value is None else f"{value:.{digits}f}"


def markdown(table, cone_deg, form, dimension, settings=None):
    given = "".join(f", `{k}={v}`" for k, v in (settings or {}).items())
    lines = [
        f"SPH `{form}`, {dimension}-D, one-sided paper bed{given}; cone shear-plane friction angle {cone_deg:.1f}°.",
        "",
        "| spacing (mm) | particles | starts (at rest) | runout (mm) | height (mm) | angle (°) | spread (°) | loose |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in table:
        if not e["runs"]:
            lines.append(f"| {e['spacing_m'] * 1e3:.3g} | | 0 | | | | | |")
            continue
        spread = e["angle_of_repose_deg_spread"]
        lines.append(
            f"| {e['spacing_m'] * 1e3:.3g} | {e['n_particles']} | {e['runs']} ({e['at_rest']}) | "
            f"{e['runout_m'] * 1e3:.1f} | {e['final_height_m'] * 1e3:.1f} | {e['angle_of_repose_deg']:.1f} | "
            f"{'' if spread is None else f'{spread:.1f}'} | {fmt(e['loose_fraction_at_rest'], 3)} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--form", default="elastoplastic", help="law.form (default elastoplastic)")
    p.add_argument("--dimension", type=int, default=2, choices=(2, 3))
    p.add_argument("--spacings", type=float, nargs="+", default=SPACINGS_M, help="particle spacings, m")
    p.add_argument("--starts", type=int, default=len(SEEDS), choices=range(1, len(SEEDS) + 1),
                   help="starts per spacing: the lattice, then perturbed ones (default 3)")  # fmt: skip
    p.add_argument("--timeout", type=float, default=3600, help="per run, s")
    add_set(p, "sph.density_filter_every=0")
    args = p.parse_args(argv)
    extra = parse_overrides(args.set, SCHEMA)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_series(args.out, args.form, args.dimension, args.spacings, args.timeout, args.starts, extra)
    cone = cone_angle_deg(args.form, args.dimension)
    table = by_spacing(rows)
    stem = f"{args.form}_{args.dimension}d" + "".join(f"_{k.split('.')[-1]}{v}" for k, v in extra.items())
    result = {"cone_angle_deg": cone, "settings": extra, "by_spacing": table, "rows": rows}
    write_json(args.out / f"{stem}.json", result)
    text = markdown(table, cone, args.form, args.dimension, extra)
    (args.out / f"{stem}.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
