"""The SPH collapse on a shared machine: its wall time beside one CPU-bound process over its time
alone, the target being at most :data:`RATIO_TARGET` (the solver's threads, as many as there are
cores, then share them with the other process; :mod:`hybridgran.jit` chooses the OpenMP wait policy
for it at import).

Each run is a child ``hybridgran collapse`` with every core as a thread; "beside" runs it while a
``python -c "while True: pass"`` child spins (started first, so that it is runnable when the solver
imports). The two kinds alternate, ``repeats`` of each, so that a change of the machine's load during
the section falls on both; the medians are compared. An untimed run first compiles the kernels of
the case (the bench's warm-up compiles those of its miniature bed only). The wall time is the run's
own (summary.json's ``wall_time_s``: settling and collapse, not the process start). Each run records
the runnable processes besides the bench as it started (``others_running_at_start``): "alone" is only
as alone as the machine is.
"""

import os
import statistics
import sys
import time

from hybridgran.bench.runs import run_collapse_case
from hybridgran.io import children
from hybridgran.jit import others_running

RATIO_TARGET = 2.0  # one other process on the cores: at most twice the time alone
BUSY = (sys.executable, "-c", "while True: pass")
BUSY_START_S = 0.5  # the busy child running before the solver starts (and reads /proc/stat)


def shared_machine(scene, settings, work_dir, *, repeats=2, timeout_s=600, say=print):
    """Run the collapse of ``scene`` with ``settings`` alone and beside a busy process, alternately,
    ``repeats`` times each; returns the section's dict (wall times, ratio, target met or not)."""
    threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    say("shared machine: warm-up (not timed)")
    warmup, _ = _run(("warmup", scene, settings, work_dir / "warmup"), timeout_s, threads)
    if not warmup.ok:
        return {"status": "failed", "reason": f"warm-up: {warmup.status}: {warmup.message}"}
    runs = []
    for r in range(repeats):
        for beside in (False, True):
            label = f"{'beside' if beside else 'alone'}{r}"
            say(f"shared machine: {label}")
            case = (label, scene, settings, work_dir / label)
            result, running = _beside_busy(case, timeout_s, threads) if beside else _run(case, timeout_s, threads)
            if not result.ok:
                return {"status": "failed", "reason": f"{label}: {result.status}: {result.message}"}
            runs.append(
                {
                    "beside": beside,
                    "others_running_at_start": running,
                    "wall_time_s": result.value("wall_time_s"),
                    "process_wall_time_s": result.wall_time_s,
                    "n_particles": result.value("n_particles"),
                    "n_steps": result.value("n_steps"),
                }
            )
    return {
        **summarise(runs),
        "threads": threads,
        "scene": scene,
        "settings": settings,
        "warmup_wall_time_s": warmup.value("wall_time_s"),
    }


def _run(case, timeout_s, threads):
    """One case's result and the runnable processes besides the bench as it started (the busy child,
    and whatever else shares the machine)."""
    running = others_running()
    return run_collapse_case(*case, timeout_s=timeout_s, threads=threads), running


def _beside_busy(case, timeout_s, threads):
    busy = children.start(list(BUSY))
    try:
        time.sleep(BUSY_START_S)
        return _run(case, timeout_s, threads)
    finally:
        children.stop(busy)


def summarise(runs):
    """The medians of the runs alone and beside, their ratio and whether it meets :data:`RATIO_TARGET`."""
    alone = statistics.median(r["wall_time_s"] for r in runs if not r["beside"])
    beside = statistics.median(r["wall_time_s"] for r in runs if r["beside"])
    ratio = beside / alone
    return {
        "wall_alone_s": alone,
        "wall_beside_s": beside,
        "ratio": ratio,
        "ratio_target": RATIO_TARGET,
        "target_met": ratio <= RATIO_TARGET,
        "repeats": sum(1 for r in runs if r["beside"]),
        "n_particles": runs[0]["n_particles"],
        "runs": runs,
        "definition": "median wall time beside one CPU-bound process over the median alone, alternating runs",
    }
