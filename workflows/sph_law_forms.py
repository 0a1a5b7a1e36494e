"""The three SPH law forms (scene key ``law.form``) side by side on the paper's beds, and whether their
early packing maps converge in the time step.

For each built-in paper scene (one-sided, two-sided) and each form: the collapse run to rest, as a
user runs it. For the one-sided bed also a second run of each form to t = 0.05 s at a time-step factor
of 0.3 (the default is the scene's 1.5): the mean absolute packing difference, particle by particle
(by id), at t = 0.01 and 0.05 s. A form that stops with a diagnosed instability is recorded as such.

Writes into --out: ``law_forms.json`` (a row per scene and form), ``law_forms.md`` (the table),
``law_forms.png`` (per scene, the forms' packing maps at 0.05 s, 0.1 s and at rest side by side, and
their final profiles overlaid), and each run's ``summary.json`` and ``profiles.csv`` under
``<scene>/<form>/``. The runs, with their VTU frames, go to ``--work`` (a scratch folder; ``hybridgran
report WORK/*`` makes the interactive comparison page).

    python workflows/sph_law_forms.py --out docs/law_forms --work law_forms_runs   # ~12 min, 2 cores
"""

import argparse
import re
import sys
from pathlib import Path

import meshio
import numpy as np

from hybridgran.config.scene import LAW_FORMS, load_scene
from hybridgran.errors import InstabilityError
from hybridgran.io.files import atomic_path, read_csv, read_json, write_csv, write_json
from hybridgran.sph.run import run_collapse

SCENES = ("one-sided", "two-sided")
EARLY_TIMES_S = (0.01, 0.05)
FINE_DT_FACTOR = 0.3
PROFILE_TIMES_S = (0.0, 0.01, 0.05, 0.1, 0.2, 0.4)  # and the last: the profiles kept in --out
MAP_TIMES_S = (0.05, 0.1)  # and at rest
ROW_KEYS = (
    "at_rest",
    "t_end_s",
    "wall_time_s",
    "n_steps",
    "runout_m",
    "normalised_runout",
    "final_height_m",
    "angle_of_repose_deg",
    "loose_fraction_at_rest",
    "law_clamped_fraction",
    "diagnosis",
)


def run_case(scene_name, form, work, overrides=()):
    """One collapse into work/<scene>_<form>[...]: its summary (the diagnosis where it blew up)."""
    folder = work / f"{scene_name}_{form}{''.join('_' + o.split('=')[1] for o in overrides)}"
    scene = load_scene(scene_name, [f"law.form={form}", *overrides])
    try:
        run_collapse(scene, out_dir=folder, overwrite=True, progress=False)
    except InstabilityError:
        pass  # summary.json holds the diagnosis
    return folder, read_json(folder / "summary.json")


def packing_by_id(folder, t):
    """Packing fraction of every particle, by id, in the frame written at time t after release."""
    frame = meshio.read(folder / "frames" / f"frame_{round(t / 0.01):05d}.vtu")
    order = np.argsort(frame.point_data["id"])
    return frame.point_data["packing_fraction"][order]


def early_map_differences(default_run, fine_run):
    """{t: mean |phi_default - phi_fine|} at EARLY_TIMES_S; None where a frame is missing."""
    out = {}
    for t in EARLY_TIMES_S:
        try:
            out[f"{t:g}"] = float(np.mean(np.abs(packing_by_id(default_run, t) - packing_by_id(fine_run, t))))
        except FileNotFoundError:
            out[f"{t:g}"] = None
    return out


def keep_results(folder, kept):
    """summary.json (package paths relative to the repository) and profiles.csv at PROFILE_TIMES_S
    and the last output time, into ``kept``."""
    kept.mkdir(parents=True, exist_ok=True)
    root = Path(__file__).resolve().parents[1]
    text = (folder / "summary.json").read_text().replace(f"{root.as_posix()}/", "")
    with atomic_path(kept / "summary.json") as tmp:
        tmp.write_text(text)
    if (folder / "profiles.csv").exists():
        prof = read_csv(folder / "profiles.csv")
        t = prof["time_s"]
        times = [t[np.argmin(np.abs(t - s))] for s in PROFILE_TIMES_S if s <= t.max()] + [t.max()]
        keep = np.isin(t, times)
        write_csv(kept / "profiles.csv", {k: v[keep] for k, v in prof.items()})


def frame_at(folder, t):
    """(x, z, packing) of the frame written at t after release; the last frame where t is None."""
    frames = sorted((folder / "frames").glob("frame_*.vtu"))
    frame = meshio.read(frames[-1] if t is None else folder / "frames" / f"frame_{round(t / 0.01):05d}.vtu")
    return frame.points[:, 0], frame.points[:, 2], frame.point_data["packing_fraction"]


def plot_forms(runs, path):
    """Per scene a row per map time (0.05 s, 0.1 s, at rest) and a column per form, then the final
    profiles overlaid."""
    from hybridgran.io.figures import pyplot, save_png

    plt = pyplot()
    scenes = sorted({s for s, _ in runs}, key=SCENES.index)
    forms = sorted({f for _, f in runs}, key=LAW_FORMS.index)
    n_rows = len(scenes) * (len(MAP_TIMES_S) + 2)
    fig, axes = plt.subplots(
        n_rows, len(forms), figsize=(4.2 * len(forms), 1.7 * n_rows), squeeze=False, layout="constrained"
    )
    row = 0
    for scene in scenes:
        for t in (*MAP_TIMES_S, None):
            for col, form in enumerate(forms):
                ax = axes[row, col]
                if (scene, form) in runs:
                    x, z, phi = frame_at(runs[(scene, form)], t)
                    order = np.argsort(-phi)
                    im = ax.scatter(x[order] * 1e3, z[order] * 1e3, c=phi[order], s=0.4, vmin=0.45, vmax=0.65)
                ax.set_title(f"{scene}, {form}, {'at rest' if t is None else f't = {t:g} s'}", fontsize=8)
                ax.set_aspect("equal")
                ax.tick_params(labelsize=6)
            row += 1
        ax = axes[row, 0]
        for form in forms:
            if (scene, form) in runs:
                prof = read_csv(runs[(scene, form)] / "profiles.csv")
                last = prof["time_s"] == prof["time_s"].max()
                ax.plot(prof["x_m"][last] * 1e3, prof["height_m"][last] * 1e3, lw=1, label=form)
        ax.set_title(f"{scene}: the forms' final profiles (mm)", fontsize=8)
        ax.set_aspect("equal")
        ax.legend(fontsize=6)
        ax.tick_params(labelsize=6)
        for col in range(1, len(forms)):
            axes[row, col].axis("off")
        row += 1
    fig.colorbar(im, ax=axes, shrink=0.3, label="packing fraction")
    save_png(fig, path, dpi=80)


def table(rows):
    head = (
        "| scene | form | at rest | to (s) | wall (s) | steps | runout (mm) | (L∞−L0)/L0 | angle | loose | clamped "
        "| 0.01 s / 0.05 s map vs dt 0.3 |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        if r.get("diagnosis"):
            why = re.split(r" x in|:| at x", r["diagnosis"].split(": ", 1)[-1])[0]
            lines.append(f"| {r['scene']} | {r['form']} | stopped: {why} | {r['t_end_s']:.3f} |" + " |" * 8)
            continue
        early = r.get("early_map_mean_abs_dphi") or {}
        e = " / ".join("-" if early.get(k) is None else f"{early[k]:.1e}" for k in (f"{t:g}" for t in EARLY_TIMES_S))
        lines.append(
            f"| {r['scene']} | {r['form']} | {'yes' if r['at_rest'] else 'no'} | {r['t_end_s']:.2f} | "
            f"{r['wall_time_s']:.0f} | {r['n_steps']} | {r['runout_m'] * 1e3:.1f} | {r['normalised_runout']:.2f} | "
            f"{r['angle_of_repose_deg']:.1f}° | {r['loose_fraction_at_rest']:.3f} | {r['law_clamped_fraction']:.3f} | "
            f"{e if early else ''} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder (small results)")
    ap.add_argument("--work", required=True, type=Path, help="scratch folder for the runs and their frames")
    ap.add_argument("--forms", default=",".join(LAW_FORMS), help="comma-separated law forms")
    args = ap.parse_args(argv)
    rows, runs = [], {}
    for scene_name in SCENES:
        for form in args.forms.split(","):
            folder, s = run_case(scene_name, form, args.work)
            row = {"scene": scene_name, "form": form, **{k: s.get(k) for k in ROW_KEYS}}
            if scene_name == "one-sided":
                fine, _ = run_case(
                    scene_name,
                    form,
                    args.work,
                    (f"sph.dt_factor={FINE_DT_FACTOR}", "sph.t_end_s=0.051", "sph.stop_at_rest=false"),
                )
                row["early_map_mean_abs_dphi"] = early_map_differences(folder, fine)
            rows.append(row)
            kept = args.out / scene_name / form
            kept.mkdir(parents=True, exist_ok=True)
            keep_results(folder, kept)
            if s.get("at_rest"):
                runs[(scene_name, form)] = folder
            print(table([row]).splitlines()[-1], flush=True)
    write_json(args.out / "law_forms.json", {"rows": rows, "fine_dt_factor": FINE_DT_FACTOR})
    with atomic_path(args.out / "law_forms.md") as tmp:
        tmp.write_text(table(rows))
    plot_forms(runs, args.out / "law_forms.png")
    print((args.out / "law_forms.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
