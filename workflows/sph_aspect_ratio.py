"""Runout and final height of the SPH collapse against the aspect ratio a = H0/L0, in the channels
of the published quasi-2-D column-collapse experiments (hybridgran.column.experiments says what of each
source was confirmed, and where it was read).

One-sided collapse (the right wall removed) at a = 0.5, 1, 2, 3 with H0 fixed at 60 mm (about the
paper bed's 59 mm) and L0 = H0/a. H0 rather than L0 is fixed because (i) the spread L∞ − L0 is then
60-80 mm at every a, so one profile bin (the spacing) resolves it to about 3 % everywhere, whereas
at fixed L0 = 40 mm the a = 0.5 spread would be 24 mm; (ii) with side walls the drag scales with
h/W, and a fixed H0 keeps H0/W the same along a series, so a is the only thing that changes.

Series (2-D: the side-wall drag -2 mu_w sigma_yy/(rho_b W), with W = column.depth_m; 3-D: the
front/back walls resolved as boundaries with the wall friction, physics.dimension = 3):
  lube2005-channel  W = Lube et al.'s channel width (0.10 m, unconfirmed), 2-D, drag on;
  paper-5mm         W = 5 mm, the source paper's channel, 2-D, drag on: a narrow slot (H0/W = 12),
                    compared with Balmforth & Kerswell's narrow-slot exponents;
  paper-5mm-3d      the same 5 mm channel in quasi-3-D (3 particle layers across the depth);
  no-side-walls     plane strain, no drag: the W -> infinity limit.
Each series is also rerun at finer spacings (--check a:spacing; by default a = 0.5 at spacing/1.5,
a = 3 at spacing/1.5 and spacing/2) as a convergence check.

Writes into --out: aspect_ratio.csv (one row per run; lengths in m, times in s, angles in deg,
unsuffixed columns dimensionless), aspect_ratio.json (rows, fitted exponents, sources, settings),
aspect_ratio.png (runout and H∞ against a with the experiment curves), aspect_ratio.md (tables).

    python workflows/sph_aspect_ratio.py --out docs/aspect_ratio            # ~10 min on 2 cores
    python workflows/sph_aspect_ratio.py --out a --smoke               # coarse and short (tests)
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from hybridgran.column.experiments import (
    BALMFORTH_KERSWELL_2005,
    CHANNELS,
    LAJEUNESSE_2005_FINAL_HEIGHT,
    LAJEUNESSE_2005_RUNOUT,
    LUBE_2005_FINAL_HEIGHT,
    LUBE_2005_RUNOUT,
    PAPER_CHANNEL_WIDTH_M,
)

ASPECT_RATIOS = (0.5, 1.0, 2.0, 3.0)
H0_M = 0.060
SERIES = {  # name: (channel width W in m or None for no side walls, what it models, physics.dimension)
    "lube2005-channel": (CHANNELS["lube2005"].channel_width_m, "Lube et al. 2005 channel, W = 0.10 m (unconfirmed)", 2),
    "paper-5mm": (PAPER_CHANNEL_WIDTH_M, "source paper's 5 mm channel (narrow slot), 2-D drag", 2),
    "paper-5mm-3d": (PAPER_CHANNEL_WIDTH_M, "source paper's 5 mm channel, quasi-3-D walls", 3),
    "no-side-walls": (None, "plane strain, no side-wall drag (W -> infinity)", 2),
}
CURVES = (
    ("lube2005", LUBE_2005_RUNOUT, LUBE_2005_FINAL_HEIGHT),
    ("lajeunesse2005", LAJEUNESSE_2005_RUNOUT, LAJEUNESSE_2005_FINAL_HEIGHT),
)


def lube_runout(a):
    """(L∞ − L0)/L0 of Lube et al. 2005 (hybridgran.column.experiments)."""
    return LUBE_2005_RUNOUT(a)


def scene_overrides(a, series, spacing, t_end, extra=None):
    width, _, dimension = SERIES[series]
    l0 = H0_M / a
    longest = max(law(a) for _, law, _ in CURVES)
    over = {
        "column.width_m": l0,
        "column.height_m": H0_M,
        "domain.length_m": l0 * (1 + 1.5 * longest) + 0.03,
        "physics.side_wall_friction": width is not None,
        "physics.dimension": dimension,
        "sph.spacing_m": spacing,
        "sph.t_end_s": t_end,
        "output.vtu": False,
        "output.figures": False,
        "scene.name": f"{series}-a{a:g}",
    }
    if width is not None:
        over["column.depth_m"] = width
    return {**over, **(extra or {})}


def runout_change(run_dir, h0, window_s=0.1):
    """How far the front moved over the last ``window_s`` of the run (m), from profiles.csv."""
    from hybridgran.column.deposit import runout
    from hybridgran.io.files import read_csv

    prof = read_csv(Path(run_dir) / "profiles.csv")
    times = np.unique(prof["time_s"])
    fronts = []
    for t in (times[np.argmin(abs(times - (times[-1] - window_s)))], times[-1]):
        sel = prof["time_s"] == t
        fronts.append(runout(prof["x_m"][sel], prof["height_m"][sel], h0)[0])
    return fronts[1] - fronts[0]


def run_one(a, series, spacing, t_end, out_dir, role="sweep", law=None, extra=None):
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import run_collapse

    over = scene_overrides(a, series, spacing, t_end, extra)
    run_dir = Path(out_dir) / "runs" / f"{series}_a{a:g}_{1e3 * spacing:.3g}mm"
    # a sweep run again re-makes its runs (removing only their own files: hybridgran.io.runfiles)
    s = run_collapse(load_scene("one-sided", over), law=law, out_dir=run_dir, overwrite=True, progress=False)
    row = {
        "series": series,
        "role": role,
        "aspect_ratio": a,
        "aspect_ratio_run": s["aspect_ratio"],
        "channel_width_m": SERIES[series][0] or math.inf,
        "dimension": over["physics.dimension"],
        "side_wall_drag": bool(over["physics.side_wall_friction"]) and over["physics.dimension"] == 2,
        "spacing_m": spacing,
        "n_particles": s["n_particles"],
        "L0_m": s["initial_width_m"],
        "H0_m": s["initial_height_m"],
        "runout_m": s["runout_m"],
        "final_height_m": s["final_height_m"],
        "normalised_runout": s["normalised_runout"],
        "normalised_final_height": s["normalised_final_height"],
        "angle_of_repose_deg": s["angle_of_repose_deg"],
        "at_rest": s["at_rest"],
        "t_stop_s": s["t_end_s"],
        "runout_change_last_0.1s_m": runout_change(run_dir, s["initial_height_m"]),
        "floor_end_reached": s["runout_m"] >= over["domain.length_m"] - 2 * spacing,
        "wall_time_s": s["wall_time_s"],
    }
    for key, runout_law, height_law in CURVES:  # the fits at the nominal a (equal to the run's at H0 = 60 mm)
        ref_r, ref_h = runout_law(a), height_law(a)
        other = [b for b in runout_law.branches(a) if not math.isclose(b, ref_r)]
        alt = other[0] if runout_law.in_transition(a) else math.nan
        row.update(
            {
                f"{key}_normalised_runout": ref_r,
                f"{key}_normalised_runout_rel_err": row["normalised_runout"] / ref_r - 1,
                f"{key}_normalised_runout_other_branch": alt,
                f"{key}_normalised_runout_other_branch_rel_err": row["normalised_runout"] / alt - 1,
                f"{key}_normalised_final_height": ref_h,
                f"{key}_normalised_final_height_rel_err": row["normalised_final_height"] / ref_h - 1,
            }
        )
    return row


def code_version():
    """The commit the runs used and whether the solver or scene code differed from it."""
    import subprocess

    def git(*cmd):
        return subprocess.run(["git", *cmd], capture_output=True, text=True, cwd=Path(__file__).parent)

    commit = git("rev-parse", "HEAD").stdout.strip()
    dirty = git("diff", "--quiet", "HEAD", "--", "hybridgran/sph", "hybridgran/scene.py").returncode != 0
    return {"git_commit": commit, "solver_or_scene_modified": dirty}


def _run_packed(job):
    args, kw = job
    return run_one(*args, **kw)


def run_all(jobs_list, jobs=1, scheduler=None):
    """Every run through hybridgran.sweep (in process, a process pool, or a Dask cluster)."""
    from hybridgran import sweep

    return sweep.map_cases(_run_packed, jobs_list, workers=jobs, scheduler=scheduler)[0]


def fitted_exponents(rows):
    """Per series, the log-log slope of (L∞ − L0)/L0 over all a and of H∞/L0 over a >= 1 (below
    a ≈ 1 the top of the column is not reached and H∞ = H0 trivially)."""
    out = {}
    for series in dict.fromkeys(r["series"] for r in rows):
        sweep = [r for r in rows if r["series"] == series and r["role"] == "sweep"]
        tall = [r for r in sweep if r["aspect_ratio"] >= 1]
        out[series] = {
            "runout_exponent": _slope(sweep, "normalised_runout"),
            "final_height_exponent_a_ge_1": _slope(tall, "normalised_final_height"),
        }
    return out


def _slope(rows, key):
    if len(rows) < 2 or not all(r[key] > 0 for r in rows):
        return math.nan
    return float(np.polyfit(np.log([r["aspect_ratio"] for r in rows]), np.log([r[key] for r in rows]), 1)[0])


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    from hybridgran.io.files import atomic_path

    grid = np.geomspace(0.4, 4.0, 300)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, k, i in ((axes[0], "normalised_runout", 1), (axes[1], "normalised_final_height", 2)):
        for (_key, *laws), style in zip(CURVES, ("k-", "k--")):
            law = laws[i - 1]
            for j, branch in enumerate((grid < law.a_break, grid >= law.a_break)):
                ax.plot(
                    grid[branch],
                    law(grid[branch]),
                    style,
                    lw=1,
                    label=law.short + ("" if law.confirmed else " (unconfirmed)") if j == 0 else None,
                )
            if law.transition:
                ax.axvspan(*law.transition, color="0.9", zorder=0, label=f"{law.short}: transition")
        for n, series in enumerate(SERIES):
            for role, face in (("sweep", f"C{n}"), ("convergence", "none")):
                sel = [r for r in rows if r["series"] == series and r["role"] == role]
                if sel:
                    ax.plot(
                        [r["aspect_ratio"] for r in sel],
                        [r[k] for r in sel],
                        "o",
                        mec=f"C{n}",
                        mfc=face,
                        label=f"SPH {series}" + (" (finer spacing)" if role != "sweep" else ""),
                    )
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("a = H0/L0")
        ax.set_ylabel("(L∞ − L0)/L0" if i == 1 else "H∞/L0")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def markdown(rows, exponents, command, code):
    def pct(v):
        return "—" if not np.isfinite(v) else f"{100 * v:+.0f} %"

    moved = (
        " (HEAD moved during the run; the runs used the code imported at its start)"
        if code["changed_during_run"]
        else ""
    )
    lines = [
        "# SPH aspect-ratio sweep against the experiments\n",
        f"`{command}`\n",
        f"Code: commit {code['git_commit'][:7]}, solver/scene edits not committed: "
        f"{'yes' if code['solver_or_scene_modified'] else 'no'}{moved}.\n",
        "One-sided collapse, H0 = 60 mm, L0 = H0/a, SPH ("
        + ", ".join(sorted({f"{r['dimension']}-D" for r in rows}))
        + "), embedded default law. (L∞ − L0)/L0 and "
        "H∞/L0 with the relative error (SPH/fit − 1) against each fit; * = fit quoted via a secondary "
        "source, not confirmed (see `hybridgran/column/experiments.py`). At a = 2 Lube et al.'s fit is in its "
        "transition (1.8–2.8): the error against the other branch, 1.9 a^(2/3), is in brackets.\n",
        "| series | a | spacing (mm) | (L∞−L0)/L0 | Lube | err | Lajeunesse* | err | H∞/L0 | Lube* | err | "
        "Lajeunesse* | err | angle (°) | at rest (t, s) | front moved in last 0.1 s (mm) |",
        "|" + "---|" * 16,
    ]
    for r in rows:
        other = r["lube2005_normalised_runout_other_branch_rel_err"]
        lube_err = pct(r["lube2005_normalised_runout_rel_err"]) + (f" ({pct(other)})" if np.isfinite(other) else "")
        lines.append(
            f"| {r['series']} | {r['aspect_ratio']:g} | {1e3 * r['spacing_m']:.3g} | {r['normalised_runout']:.2f} | "
            f"{r['lube2005_normalised_runout']:.2f} | {lube_err} | {r['lajeunesse2005_normalised_runout']:.2f} | "
            f"{pct(r['lajeunesse2005_normalised_runout_rel_err'])} | {r['normalised_final_height']:.2f} | "
            f"{r['lube2005_normalised_final_height']:.2f} | {pct(r['lube2005_normalised_final_height_rel_err'])} | "
            f"{r['lajeunesse2005_normalised_final_height']:.2f} | "
            f"{pct(r['lajeunesse2005_normalised_final_height_rel_err'])} | "
            f"{r['angle_of_repose_deg']:.1f} | {'yes' if r['at_rest'] else 'no'} ({r['t_stop_s']:.2f}) | "
            f"{1e3 * r['runout_change_last_0.1s_m']:.1f} |"
        )
    bk = BALMFORTH_KERSWELL_2005
    lines += [
        "",
        f"Log-log slopes over the sweep against {bk['citation']} (abstract: exponents only, "
        "prefactors material dependent): runout n = 0.9 ± 0.1 (wide channel), 0.65 ± 0.05 (narrow slot); "
        "final height m = 0.4 (wide), 0.5 (narrow).\n",
        "| series | runout n (a = 0.5–3) | final height m (a = 1–3) |",
        "|---|---|---|",
    ]
    lines += [
        f"| {s} | {e['runout_exponent']:.2f} | {e['final_height_exponent_a_ge_1']:.2f} |" for s, e in exponents.items()
    ]
    flagged = [
        r
        for r in rows
        if r["floor_end_reached"] or not math.isclose(r["aspect_ratio"], r["aspect_ratio_run"], rel_tol=0.01)
    ]
    if flagged:
        lines += [
            "",
            "Warning: floor end reached or lattice a differs from the nominal a in: "
            + ", ".join(f"{r['series']} a={r['aspect_ratio']:g}" for r in flagged),
        ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--spacing", type=float, default=2e-3, help="particle spacing, m")
    parser.add_argument(
        "--t-end",
        type=float,
        default=3.0,
        help="collapse time limit, s, as the built-in scenes (runs stop earlier at rest)",
    )
    parser.add_argument("--law", default=None, help="law JSON (default: the embedded law)")
    parser.add_argument("--aspect", type=float, nargs="*", default=list(ASPECT_RATIOS))
    parser.add_argument("--series", nargs="*", default=list(SERIES), choices=list(SERIES))
    parser.add_argument(
        "--check",
        nargs="*",
        default=None,
        metavar="A:SPACING_M",
        help="convergence reruns in every series (default 0.5:s/1.5 3:s/1.5 3:s/2, s = --spacing)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="parallel runs (hybridgran.sweep)")
    parser.add_argument("--scheduler", help="a Dask scheduler address, or 'pool' for a process pool")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="extra scene override for every run, e.g. physics.kinetic_stress=false",
    )
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="coarse (8 mm), short, first series only, no convergence runs: a check that it runs",
    )
    args = parser.parse_args(argv)
    from hybridgran.config.scene import SCHEMA
    from hybridgran.config.schema import parse_overrides
    from hybridgran.io.files import write_csv, write_json

    extra = parse_overrides(args.set, SCHEMA)
    spacing, t_end = (8e-3, 0.05) if args.smoke else (args.spacing, args.t_end)
    series = args.series[:1] if args.smoke else args.series
    checks = (
        [(0.5, spacing / 1.5), (3.0, spacing / 1.5), (3.0, spacing / 2)]
        if args.check is None
        else [tuple(float(v) for v in item.split(":")) for item in args.check]
    )
    checks = [] if args.smoke else checks
    kw = {"law": args.law, "extra": extra}
    jobs = [((a, s, spacing, t_end, args.out), kw) for s in series for a in args.aspect]
    jobs += [((a, s, ds, t_end, args.out), {**kw, "role": "convergence"}) for s in series for a, ds in checks]
    code = code_version()
    rows = run_all(jobs, args.jobs, args.scheduler)
    code["changed_during_run"] = code_version() != code
    out = Path(args.out)
    write_csv(out / "aspect_ratio.csv", {k: [r[k] for r in rows] for k in rows[0]})
    exponents = fitted_exponents(rows)
    command = "python workflows/sph_aspect_ratio.py " + " ".join(argv if argv is not None else sys.argv[1:])
    write_json(
        out / "aspect_ratio.json",
        {
            "rows": rows,
            "fitted_exponents": exponents,
            "H0_m": H0_M,
            "t_end_s": t_end,
            "command": command,
            "code": code,
            "series": {
                k: {"channel_width_m": w, "models": m, "dimension": d} for k, (w, m, d) in SERIES.items() if k in series
            },
            "sources": [law.source for _, *laws in CURVES for law in laws]
            + [f"{BALMFORTH_KERSWELL_2005['citation']}: {BALMFORTH_KERSWELL_2005['note']}"],
            "channels": {k: c.__dict__ for k, c in CHANNELS.items()},
        },
    )
    plot(rows, out / "aspect_ratio.png")
    (out / "aspect_ratio.md").write_text(markdown(rows, exponents, command, code))
    for r in rows:
        print(
            f"{r['series']:17s} a = {r['aspect_ratio']:g} ({1e3 * r['spacing_m']:.3g} mm): (L-L0)/L0 = "
            f"{r['normalised_runout']:.2f} (Lube {r['lube2005_normalised_runout']:.2f}), H/L0 = "
            f"{r['normalised_final_height']:.2f} (Lube {r['lube2005_normalised_final_height']:.2f}), "
            f"angle {r['angle_of_repose_deg']:.1f} deg, at rest {r['at_rest']}"
        )
    print(out / "aspect_ratio.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
