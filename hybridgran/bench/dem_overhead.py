"""The DEM cross-check's overhead over the bare engine.

* DEM overhead: ``hybridgran crosscheck`` (deck generation, the engine, post-processing, outputs) over
  the same deck with the same ``-var`` values run bare with ``lmp -in`` (target <= 5 %).
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hybridgran.bench.runs import run_child, settings_args


# ---- DEM overhead --------------------------------------------------------------------------------
def _children_cpu_s():
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def dem_overhead(scene, settings, work_dir, preset="quick", timeout_s=600, repeats=1):
    """``hybridgran crosscheck --engine lammps`` against the same deck with the same ``-var`` values
    (hence the same dumps) run bare with ``lmp -in``, in child processes, alternately ``repeats``
    times (the medians are reported: one pair of minute-long runs differs by a few per cent on a VM
    by itself).

    Reported: the wall-time overhead over the bare run (relative and in s); the same inside the
    cross-check's own run (its process wall time minus the wall time of its ``lmp`` child: immune to
    the load changing between the two runs); the CPU-time overhead (user + system of the child
    processes, ``lmp`` included); and the cross-check process's own CPU time (the Python side's whole
    work, wherever it ran) over the bare run's CPU time. ``settings`` decides the outputs: the
    scene's defaults (VTU and figures on) are what ``hybridgran run`` writes."""
    from hybridgran import engines

    lammps = engines.get("lammps")
    if not lammps.available():
        return {"status": "skipped", "reason": "LAMMPS Python module / lmp binary not installed"}
    work_dir = Path(work_dir)
    # the shared libraries into the page cache
    subprocess.run([lammps.executable(), "-h"], env=lammps.environment(), capture_output=True, timeout=60)
    runs = []
    for r in range(repeats):
        ours = _crosscheck_run(scene, settings, preset, work_dir / f"ours{r}", timeout_s)
        if ours.get("status") == "failed":
            return ours
        bare = _bare_lmp_run(scene, settings, preset, work_dir / f"bare{r}", timeout_s)
        if bare.get("status") == "failed":
            return bare
        runs.append({**ours, **bare})
    timed = ("ours_wall", "ours_cpu", "python_cpu", "engine_wall", "in_run", "bare_wall", "bare_cpu")
    med = {k: float(np.median([run[k] for run in runs])) for k in timed if all(run[k] is not None for run in runs)}
    summary, sc = runs[-1]["summary"], runs[-1]["scene"]
    ours_wall, bare_wall, engine_wall = med["ours_wall"], med["bare_wall"], med.get("engine_wall")
    bare_cpu, python_cpu = med["bare_cpu"], med.get("python_cpu")
    overhead = (ours_wall - bare_wall) / bare_wall
    in_run = med.get("in_run")
    return {
        "status": "ok",
        "engine": "lammps",
        "scene": scene,
        "preset": preset,
        "settings": settings,
        "repeats": repeats,
        "n_particles": summary.get("n_particles"),
        "grain_diameter_m": summary.get("grain_diameter_m"),
        "n_steps": summary.get("n_steps"),
        "bare_n_steps": runs[-1]["bare_steps"],
        "n_frames": summary.get("n_frames"),
        "outputs": {"vtu": sc.output["vtu"], "figures": sc.output["figures"]},
        "ours_wall_time_s": ours_wall,
        "bare_lmp_wall_time_s": bare_wall,
        "overhead_rel": overhead,
        "overhead_s": ours_wall - bare_wall,
        "ours_wall_times_s": [run["ours_wall"] for run in runs],
        "bare_lmp_wall_times_s": [run["bare_wall"] for run in runs],
        "crosscheck_engine_wall_time_s": engine_wall,
        "in_run_overhead_s": in_run,
        "in_run_overhead_rel": in_run / engine_wall if in_run is not None and engine_wall else None,
        "ours_cpu_time_s": med["ours_cpu"],
        "bare_lmp_cpu_time_s": bare_cpu,
        "cpu_overhead_rel": (med["ours_cpu"] - bare_cpu) / bare_cpu if bare_cpu else None,
        "python_cpu_time_s": python_cpu,
        "python_cpu_over_bare_lmp_cpu": python_cpu / bare_cpu if python_cpu is not None and bare_cpu else None,
        "load_average_after": list(os.getloadavg()),
        "target_overhead_rel": 0.05,
        "meets_target": overhead <= 0.05,
        "ours": "hybridgran crosscheck in a child process (interpreter start, imports, deck variables, lmp, "
        "dump reading, profiles, packing grid, VTU and figures as settings say)",
        "bare": "lmp -in lammps_inputs/collapse.in with the same -var values (the same dumps)",
    }


def _crosscheck_run(scene, settings, preset, out_dir, timeout_s):
    argv = [
        sys.executable,
        "-m",
        "hybridgran.bench.timed_cli",
        "crosscheck",
        "--engine",
        "lammps",
        "--scene",
        scene,
        "--preset",
        preset,
        *settings_args(settings),
        "--out",
        str(out_dir),
        "--overwrite",
    ]
    cpu0 = _children_cpu_s()
    rc, wall, text = run_child(argv, out_dir, timeout_s)
    cpu = _children_cpu_s() - cpu0
    if rc != 0:
        return {"status": "failed", "reason": f"crosscheck exit {rc}: {text.strip().splitlines()[-1:]}"}
    python_cpu = next(
        (float(line.split()[1]) for line in text.splitlines() if line.startswith("BENCH-SELF-CPU ")), None
    )
    with open(out_dir / "summary.json") as fh:
        summary = json.load(fh)
    engine_wall = summary.get("wall_time_s")
    return {
        "ours_wall": wall,
        "ours_cpu": cpu,
        "python_cpu": python_cpu,
        "engine_wall": engine_wall,
        "in_run": (wall - engine_wall) if engine_wall else None,
        "summary": summary,
    }


def _bare_lmp_run(scene, settings, preset, out_dir, timeout_s):
    from hybridgran import engines
    from hybridgran.config.materials import load_materials
    from hybridgran.dem.collapse import deck_variables, resolve_scene

    sc = resolve_scene(scene, preset, settings)
    lammps = engines.get("lammps")
    cmd = lammps.command(engines.deck_path(lammps.deck_name), deck_variables(sc, load_materials(), "lammps"))
    out_dir.mkdir(parents=True, exist_ok=True)
    cpu0 = _children_cpu_s()
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=out_dir, env=lammps.environment(), capture_output=True, text=True, timeout=timeout_s)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        return {"status": "failed", "reason": f"bare lmp exit {proc.returncode}"}
    return {
        "bare_wall": wall,
        "bare_cpu": _children_cpu_s() - cpu0,
        "bare_steps": _status_steps(out_dir / "collapse.txt"),
        "scene": sc,
    }


def _status_steps(path):
    """The collapse's step count from the deck's status line (the bare run's check that it ran the same)."""
    from hybridgran.engines import read_status
    from hybridgran.errors import EngineError

    try:
        return int(read_status(path)["step"])
    except (EngineError, KeyError, ValueError):
        return None
