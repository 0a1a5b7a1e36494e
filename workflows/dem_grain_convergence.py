"""Grain-scale convergence of the direct-DEM collapse: the same scene with grains of decreasing size.

The coarse-grained DEM (scaled-up grains, the materials file's density, contacts and size spread)
is a fair stand-in for the 200 um beads once the deposit no longer depends on the grain size. This
script runs the scene at each diameter, then compares the final profiles h(x)/H0 against x/L0:
successive L2 differences over the deposit (``hybridgran.reporting.html.profile_difference``, normalised by
H0), and runout, final height and angle of repose against the number of grains in the column height.
Every line and figure states the grain size and the grain count.

    python workflows/dem_grain_convergence.py --out runs/dem_convergence   # half-size bed: 2, 1.5, 1 mm
    python workflows/dem_grain_convergence.py --preset full --diameters 1.5e-3 1e-3 --np 2 --out ...
    python workflows/dem_grain_convergence.py --smoke --out conv        # seconds

The bed is the scene as the preset runs it: ``quick`` (default) at half size (40 x 29.5 x 5 mm for
the paper bed: H0/d = 15-30 and 2.5-5 grains across the depth for 2-1 mm grains), ``full`` at full
size (80 x 59 x 5 mm, up to about 25,000 grains at 1 mm: hours on 2 cores). Writes OUT/d_<mm>mm/
(one cross-check each, as ``hybridgran crosscheck``), OUT/convergence.json, OUT/convergence.csv and
OUT/convergence.png.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from hybridgran.dem.collapse import run_crosscheck
from hybridgran.io.files import read_csv, write_csv, write_json
from hybridgran.reporting.compare import profile_difference

DEFAULT_DIAMETERS = (2.0e-3, 1.5e-3, 1.0e-3)
# smoke: a 16 x 12 mm column of 2.5 and 2 mm grains (about 60 grains), for the test suite
SMOKE = {
    "column.width_m": 0.016,
    "column.height_m": 0.012,
    "domain.length_m": 0.06,
    "dem.t_end_s": 0.3,
    "output.vtu": False,
    "output.figures": False,
}
SMOKE_DIAMETERS = (2.5e-3, 2.0e-3)


def final_profile(run_dir):
    """(x, h) of the last output time in run_dir/profiles.csv."""
    prof = read_csv(Path(run_dir) / "profiles.csv")
    last = prof["time_s"] == prof["time_s"].max()
    return prof["x_m"][last], prof["height_m"][last]


def run_convergence(
    out, diameters, *, engine="lammps", scene="one-sided", preset="quick", overrides=None, nprocs=1, log=print
):
    """Run the cross-check at each diameter (largest first) and write the comparison; return it."""
    out = Path(out)
    rows = []
    for d in sorted(diameters, reverse=True):
        run_dir = out / f"d_{d * 1e3:g}mm"
        sets = {**(overrides or {}), "dem.grain_diameter_m": d}
        s = run_crosscheck(engine, scene, preset, sets, run_dir, nprocs=nprocs, overwrite=True)
        x, h = final_profile(run_dir)
        rows.append(
            {
                "grain_diameter_m": d,
                "n_particles": s["n_particles"],
                "grains_high": s["grains_high"],
                "grains_across_depth": s["grains_across_depth"],
                "runout_m": s["runout_m"],
                "front_10pct_m": s.get("front_10pct_m", float("nan")),
                "final_height_m": s["final_height_m"],
                "angle_of_repose_deg": s["angle_of_repose_deg"],
                "n_scattered": s["n_scattered"],
                "at_rest": s["at_rest"],
                "wall_time_s": s["wall_time_s"],
                "n_steps": s["n_steps"],
                "L0_m": s["initial_width_m"],
                "H0_m": s["initial_height_m"],
                "dir": str(run_dir),
                "_x": x,
                "_h": h,
            }
        )
        log(
            f"d = {d * 1e3:g} mm: {s['n_particles']} grains ({s['grains_high']:.1f} high, "
            f"{s['grains_across_depth']:.1f} across the depth), runout {s['runout_m'] * 1e3:.1f} mm, "
            f"front at 10 % H0 {s.get('front_10pct_m', float('nan')) * 1e3:.1f} mm, "
            f"final height {s['final_height_m'] * 1e3:.1f} mm, angle {s['angle_of_repose_deg']:.1f} deg, "
            f"at rest {s['at_rest']}, {s['wall_time_s']:.0f} s"
        )
    for prev, row in zip(rows, rows[1:]):
        # profiles compared in the scaled frame x/L0, h/H0 (each run's measured H0)
        a = (prev["_x"] / prev["L0_m"], prev["_h"] / prev["H0_m"])
        b = (row["_x"] / row["L0_m"], row["_h"] / row["H0_m"])
        row["l2_vs_previous"] = profile_difference(a[0], a[1], b[0], b[1], 1.0)
        row["previous_grain_diameter_m"] = prev["grain_diameter_m"]
    result = {
        "engine": engine,
        "scene": scene,
        "preset": preset,
        "overrides": overrides or {},
        "runs": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows],
    }
    write_json(out / "convergence.json", result)
    keys = [k for k in result["runs"][-1] if k not in ("dir",)]
    write_csv(out / "convergence.csv", {k: [r.get(k, float("nan")) for r in result["runs"]] for k in keys})
    plot(out / "convergence.png", rows, engine)
    for r in result["runs"][1:]:
        log(
            f"L2 difference of h/H0 between {r['previous_grain_diameter_m'] * 1e3:g} mm and "
            f"{r['grain_diameter_m'] * 1e3:g} mm grains: {r['l2_vs_previous']:.3f}"
        )
    return result


def plot(path, rows, engine):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(
        1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [2, 1]}, constrained_layout=True
    )
    for r in rows:
        ax.plot(
            r["_x"] / r["L0_m"],
            r["_h"] / r["H0_m"],
            lw=1.2,
            label=f"d = {r['grain_diameter_m'] * 1e3:g} mm, {r['n_particles']} grains",
        )
    ax.plot([0, 1, 1], [1, 1, 0], "k:", lw=0.8, label="initial column")
    ax.set_xlabel("x / L0")
    ax.set_ylabel("h / H0")
    ax.set_title(f"{engine}: final profiles", fontsize=9)
    ax.legend(fontsize=7)
    n_high = [r["grains_high"] for r in rows]
    ax2.plot(n_high, [r["runout_m"] / r["L0_m"] for r in rows], "o-", label="runout (2 % H0) / L0")
    ax2.plot(n_high, [r["front_10pct_m"] / r["L0_m"] for r in rows], "v-", label="front at 10 % H0 / L0")
    ax2.plot(n_high, [r["final_height_m"] / r["H0_m"] for r in rows], "s-", label="final height / H0")
    ax2.plot(n_high, [np.tan(np.radians(r["angle_of_repose_deg"])) for r in rows], "^-", label="tan(angle)")
    ax2.set_xlabel("grains in the column height H0/d")
    ax2.legend(fontsize=7)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--engine", default="lammps", choices=("lammps", "liggghts"))
    p.add_argument("--scene", default="one-sided")
    p.add_argument("--diameters", type=float, nargs="+", default=None, help="grain diameters, m")
    p.add_argument(
        "--preset",
        default="quick",
        choices=("quick", "full"),
        help="the bed's size: quick = the scene at half size (default), full = as given",
    )
    p.add_argument("--np", type=int, default=1)
    p.add_argument("--smoke", action="store_true", help="a tiny column, two sizes: checks the workflow runs")
    args = p.parse_args(argv)
    overrides = dict(SMOKE) if args.smoke else {}
    diameters = args.diameters or (SMOKE_DIAMETERS if args.smoke else DEFAULT_DIAMETERS)
    run_convergence(
        args.out,
        diameters,
        engine=args.engine,
        scene=args.scene,
        preset=args.preset,
        overrides=overrides,
        nprocs=args.np,
        log=lambda m: print(m, flush=True),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
