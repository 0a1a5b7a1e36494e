"""Targets of the SPH collapse on the paper's own bed: the built-in one-sided scene (80 x 59 mm,
5 mm deep, 65 x 48 x 3 = 9,360 particles, quasi-3-D) run as a user runs it, and its numbers set
against the targets: wall time to rest on 2 cores (<= 60 s), particle-steps per second, the angle
of repose against the paper's 25 deg, the runout against Lube et al. 2005 (hybridgran.column.experiments),
and whether and when the deposit came to rest (kinetic energy below 1e-4 of the potential energy
released, energy.csv).

Writes into --out the collapse's own outputs (summary.json, profiles.csv, energy.csv, figures),
targets.json, targets.md and energy.png (the kinetic over the released potential energy against
time, with the at-rest threshold).

    python workflows/sph_paper_scene.py --out docs/paper_scene --set output.vtu=false   # ~3 min, 2 cores
    python workflows/sph_paper_scene.py --out paper_check --set sph.t_end_s=0.05   # a short check
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from hybridgran.column.deposit import AT_REST_ENERGY_RATIO
from hybridgran.column.experiments import LUBE_2005_RUNOUT
from hybridgran.config.scene import load_scene
from hybridgran.io.figures import pyplot, save_png
from hybridgran.io.files import atomic_path, read_csv, write_json
from hybridgran.sph.run import run_collapse

PAPER_ANGLE_DEG = 25.0
TARGET_WALL_S = 60.0


def energy_ratio(energy):
    """Kinetic over released potential energy at each output time (energy.csv columns)."""
    return energy["kinetic_energy_J"] / np.maximum(energy["released_potential_energy_J"], 1e-300)


def targets(summary, energy):
    """The target table: (quantity, measured, target, met) rows."""
    ratio = energy_ratio(energy)
    below = np.nonzero((energy["time_s"] > 0.02) & (ratio < AT_REST_ENERGY_RATIO))[0]
    a = summary["aspect_ratio"]
    lube = LUBE_2005_RUNOUT(a)
    wall = summary["wall_time_s"]
    return [
        (
            "wall time to rest, 2 cores (s)",
            f"{wall:.0f}" if summary["at_rest"] else f"{wall:.0f} to t_max, not at rest",
            f"<= {TARGET_WALL_S:g}",
            bool(summary["at_rest"] and wall <= TARGET_WALL_S),
        ),
        ("particles, steps", f"{summary['n_particles']}, {summary['n_steps']}", "9360", summary["n_particles"] == 9360),
        (
            "particle-steps per second: all particles, awake ones",
            f"{summary['particle_steps_per_s']:.3g}, {summary['awake_particle_steps_per_s']:.3g}",
            "",
            None,
        ),
        (
            "kinetic / released potential energy at the end",
            f"{ratio[-1]:.2g}",
            f"< {AT_REST_ENERGY_RATIO:g}",
            bool(ratio[-1] < AT_REST_ENERGY_RATIO),
        ),
        (
            "first output time below the at-rest ratio (s)",
            f"{energy['time_s'][below[0]]:.2f}" if len(below) else "never",
            "",
            None,
        ),
        (
            "angle of repose (deg)",
            f"{summary['angle_of_repose_deg']:.1f}",
            f"{PAPER_ANGLE_DEG:g} (paper)",
            bool(abs(summary["angle_of_repose_deg"] - PAPER_ANGLE_DEG) <= 2.0),
        ),
        (
            f"(L_inf - L0)/L0 at a = {a:.2f}",
            f"{summary['normalised_runout']:.2f}",
            f"{lube:.2f} (Lube et al. 2005)",
            None,
        ),
        ("final height H_inf/L0", f"{summary['normalised_final_height']:.2f}", "", None),
    ]


def write_outputs(out, summary, energy, rows):
    write_json(
        out / "targets.json",
        {
            "rows": [dict(zip(("quantity", "measured", "target", "met"), r)) for r in rows],
            "summary": {
                k: summary[k]
                for k in (
                    "runout_m",
                    "final_height_m",
                    "angle_of_repose_deg",
                    "at_rest",
                    "wall_time_s",
                    "n_steps",
                    "t_end_s",
                )
            },
        },
    )
    lines = ["| quantity | measured | target | met |", "| --- | --- | --- | --- |"]
    lines += [f"| {q} | {m} | {t} | {'' if ok is None else ('yes' if ok else 'no')} |" for q, m, t, ok in rows]
    with atomic_path(out / "targets.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    plt = pyplot()
    t = energy["time_s"]
    ratio = energy_ratio(energy)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.semilogy(t[t > 0], ratio[t > 0], lw=1.4, label="SPH, paper bed")
    ax.axhline(AT_REST_ENERGY_RATIO, color="k", ls=":", lw=1, label="at rest below")
    ax.set_xlabel("time after the wall is removed (s)")
    ax.set_ylabel("kinetic / released potential energy")
    ax.legend(fontsize=8)
    save_png(fig, out / "energy.png", dpi=120, tight=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override")
    args = ap.parse_args(argv)
    scene = load_scene("one-sided", args.set)
    summary = run_collapse(scene, out_dir=args.out, overwrite=True, progress=None)  # re-made when run again
    energy = read_csv(args.out / "energy.csv")
    rows = targets(summary, energy)
    write_outputs(args.out, summary, energy, rows)
    print((args.out / "targets.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
