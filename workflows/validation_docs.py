"""Keep the small results of a ``hybridgran validate`` run in the repository (docs/validation/).

    hybridgran validate --preset full --np 2 --out runs/validation_full --yes
    python workflows/validation_docs.py runs/validation_full docs/validation

Copies validation.json and validation.html (self-contained: the profiles and every case's packing
maps are embedded in it) and, per case, summary.json and profiles.csv cut to the comparison's times
(the profile times of validation.json, every 0.1 s and the last frame), and writes README.md: the
reference, every run against it, the targets and the cost ratio, from validation.json alone. Paths
under the run folder become relative to the docs folder, packaged files read hybridgran/..., so no
machine's paths are kept. A partial validation (a series still running) is copied as it stands;
case folders of an earlier validation are removed.
"""

import argparse
import csv
import json
import shutil
from pathlib import Path

from hybridgran.io.files import provenance_path, write_json

CASE_FILES = ("summary.json",)  # the figures are in validation.html
KEPT_EVERY_S = 0.1  # besides the profile times and the last frame


def relative(value, run_dir):
    """``value`` with every path under ``run_dir`` made relative to it and packaged files as hybridgran/..."""
    if isinstance(value, dict):
        return {k: relative(v, run_dir) for k, v in value.items()}
    if isinstance(value, list):
        return [relative(v, run_dir) for v in value]
    if isinstance(value, str) and value.startswith("/"):
        path = Path(value)
        return path.relative_to(run_dir).as_posix() if path.is_relative_to(run_dir) else provenance_path(path)
    return value


def kept_times(times, profile_times):
    """The output times nearest each profile time, those nearest every KEPT_EVERY_S, and the last."""
    times = sorted(times)
    wanted = [*profile_times, *(k * KEPT_EVERY_S for k in range(int(times[-1] / KEPT_EVERY_S) + 1))]
    return {min(times, key=lambda t: abs(t - w)) for w in wanted} | {times[-1]}


def cut_profiles(src, dst, profile_times):
    with open(src, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    keep = kept_times({float(r["time_s"]) for r in rows}, profile_times)
    with open(dst, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(r for r in rows if float(r["time_s"]) in keep)


def fmt(value, scale=1.0, digits=1):
    return "" if value is None else f"{value * scale:.{digits}f}"


def pm(ref, unc, key, scale=1.0):
    """The reference value with its uncertainty, or marked as the finest run's where it has none."""
    if unc[key] is None:
        return f"{fmt(ref[key], scale)} (finest run)"
    return f"{fmt(ref[key], scale)} ± {fmt(unc[key], scale)}"


def readme(v, note=None):
    """docs/validation/README.md from the validation dict ``v``; ``note``: a paragraph under the title
    (what the run left out, e.g.)."""
    lines = [
        f"# `hybridgran validate --preset {v['preset']}`: the SPH law forms against the DEM",
        "",
        "Written by `workflows/validation_docs.py` from [validation.json](validation.json) (the page:",
        "[validation.html](validation.html): profiles and packing maps); each case's summary.json and",
        "profiles.csv are under [cases/](cases/).",
    ]
    if note:
        lines += ["", note]
    if v["status"] == "partial":
        lines += ["", f"**Partial**: {len(v['pending'])} case(s) still to run: {', '.join(v['pending'])}."]
    for scene, ref in v["references"].items():
        unc = ref["uncertainty"]
        lines += [
            "",
            f"## {scene}: the DEM reference",
            "",
            f"{len(ref['series'])} grain sizes down to {fmt(ref['finest_grain_diameter_m'], 1e3, 2)} mm; target "
            f"{fmt(ref['target_grain_diameter_m'], 1e3, 2)} mm (channel/grain {ref['channel_to_grain_ratio']:g}).",
            "",
            "| grains | runout (mm) | final height (mm) | angle (°) |",
            "|---|---|---|---|",
            *(
                f"| {fmt(s['grain_diameter_m'], 1e3, 2)} mm | {fmt(s['runout_m'], 1e3)} | "
                f"{fmt(s['final_height_m'], 1e3)} | {fmt(s['angle_of_repose_deg'])} |"
                for s in ref["series"]
            ),
            f"| **reference** | {pm(ref, unc, 'runout_m', 1e3)} | {pm(ref, unc, 'final_height_m', 1e3)} | "
            f"{pm(ref, unc, 'angle_of_repose_deg')} |",
            "",
            "How: " + "; ".join(f"{k}: {m}" for k, m in ref["method"].items()) + ".",
        ]
    lines += [
        "",
        "## Every run against its scene's reference",
        "",
        "| engine | scene | form / grains | particles | wall (s) | runout (mm) | angle (°) | ΔL/L | Δangle (°) "
        "| L2 0.05 s / 0.1 s / final (H0) | stopped |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in v["rows"]:
        what = r["law_form"] or f"{fmt(r['grain_diameter_m'], 1e3, 2)} mm"
        l2 = " / ".join(
            fmt(r[k], digits=3) for k in ("err_profile_l2_t0.05", "err_profile_l2_t0.1", "err_profile_l2_final")
        )
        lines.append(
            f"| {r['engine']} | {r['scene']} | {what} | {r['n_particles'] or ''} | {fmt(r['wall_time_s'], digits=0)} | "
            f"{fmt(r['runout_m'], 1e3)} | {fmt(r['angle_of_repose_deg'])} | {fmt(r['err_runout_rel'], digits=3)} | "
            f"{fmt(r['err_angle_deg'])} | {l2} | {(r['diagnosis'] or '')[:60]} |"
        )
    lines += ["", "## Targets (final profile, angle, runout, early profiles)", ""]
    lines += [f"- {t['scene']}, {t['law_form']}: meets {', '.join(t['met']) or 'none'}" for t in v["targets"]]
    cost = v["cost_ratio"]
    if cost:
        lines += [
            "",
            "## Cost",
            "",
            f"DEM / SPH time to rest on {cost['scene']}: **{cost['ratio']:.1f} ×** (DEM "
            f"{fmt(cost['dem_grain_diameter_m'], 1e3, 2)} mm, {cost['dem_n_particles']} grains, "
            f"{cost['dem_wall_time_s']:.0f} s; SPH {cost['law_form']}, {cost['sph_wall_time_s']:.0f} s). "
            f"{cost['definition']}.",
        ]
    full = v["full_resolution_cost"]
    if full:
        lines += [
            "",
            f"The full bed at {full['grain_diameter_m'] * 1e6:.0f} µm: about {full['grains']:.3g} grains, "
            f"{full['core_hours']:.3g} core-hours ({full['assumptions']}).",
        ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="the --out folder of hybridgran validate")
    parser.add_argument("docs", type=Path, help="where to keep the results (docs/validation)")
    parser.add_argument("--note", help="a paragraph for the README, under its title")
    args = parser.parse_args(argv)
    run_dir = args.run.resolve()
    v = json.loads((run_dir / "validation.json").read_text())
    args.docs.mkdir(parents=True, exist_ok=True)
    names = {Path(case["dir"]).name for case in v["cases"]}
    for old in (args.docs / "cases").glob("*"):
        if old.is_dir() and old.name not in names:  # a case of an earlier validation, this tool's copy
            shutil.rmtree(old)
    for case in v["cases"]:
        src = Path(case["dir"])
        dst = args.docs / "cases" / src.name
        dst.mkdir(parents=True, exist_ok=True)
        for name in CASE_FILES:
            if (src / name).is_file():
                shutil.copyfile(src / name, dst / name)
        if (dst / "summary.json").is_file():
            write_json(dst / "summary.json", relative(json.loads((dst / "summary.json").read_text()), src))
        if (src / "profiles.csv").is_file():
            cut_profiles(src / "profiles.csv", dst / "profiles.csv", v["profile_times_s"])
    kept = relative(v, run_dir)
    write_json(args.docs / "validation.json", kept)
    shutil.copyfile(run_dir / "validation.html", args.docs / "validation.html")
    (args.docs / "README.md").write_text(readme(kept, args.note), encoding="utf-8")
    print(args.docs / "README.md")


if __name__ == "__main__":
    main()
