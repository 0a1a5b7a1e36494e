"""``hybridgran bench``: run time against error, throughput near the limit, memory, cost and memory
against size, the channel's depth resolved, numerical stability and the cost and effect of each
skip, for the SPH solver, the DEM cross-check and the shear-cell calibration. Writes
``DIR/bench.json`` (rows + sections + machine metadata), CSV tables, plots and ``DIR/README_table.md``.

Suites (what each runs is :data:`SUITES`; the sizes are chosen for a quiet 2-core machine):

* ``smoke``: the smallest version of every section (a minute or two; for development);
* ``quick``: a miniature of the paper bed (20 x 15 mm) at 4 resolutions x 2 safety factors, the SPH
  throughput on the paper scene, cost and memory of a collapsing bed at 1e4 and 1e5 particles (2-D
  and quasi-3-D), a small stability sweep, the skips, the post-processor's memory, a tiny DEM
  grain-size study and the DEM overhead: about 3 minutes (the test suite runs it once);
* ``full``: the paper bed at 5 resolutions x 2 safety factors, the DEM grain size and time step, the
  shear cell's particle count and Vs, SPH memory at 1e5 and 1e6 particles, cost and memory against
  size up to 1e6, the paper bed to rest with 3, 5 and 7 particle layers across the channel, the
  PySPH peer and the whole stability sweep (long runs, disordered starts; ~100 cases on the 20 x 15 mm
  miniature bed): one to two hours on 2 cores, run from ``workflows/bench.py``.

Errors are against the finest run of the same study (self-convergence, with the observed order) and,
given ``--dem-reference DIR`` (a ``hybridgran crosscheck`` output of the same scene), against the DEM.
Numbers that cannot be computed are ``null`` with a ``reason`` beside them, never NaN. A row's
``wall_time_s`` is the run's own wall time as its summary.json reports it (settling included, process
start and JIT loading not), ``process_wall_time_s`` the whole child process. Timings are only
meaningful on a quiet machine: ``metadata.machine.load_average`` records how quiet it was.
"""

import datetime
import importlib.metadata
import json
import os
import platform
import subprocess
import time
import traceback
from dataclasses import asdict
from pathlib import Path

from hybridgran.bench.context import Context
from hybridgran.bench.sections import SECTIONS, SPH_SECTIONS
from hybridgran.bench.specs import MINI_BED, QUIET, SUITES, TOLERANCE
from hybridgran.errors import InputError
from hybridgran.io.files import write_json

FORMAT = "hybridgran-bench"
VERSION = 1


# ---- metadata ----------------------------------------------------------------------------------------
def machine_info():
    """CPU count and model (/proc/cpuinfo), memory, platform and the load average when asked."""
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem = int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "cpu_count": os.cpu_count(),
        "cpu_model": model or platform.processor() or None,
        "memory_total_bytes": mem,
        "platform": platform.platform(),
        "hostname": platform.node(),
        "python": platform.python_version(),
        "load_average": load,
    }


def versions():
    out = {"python": platform.python_version()}
    for name in (
        "hybridgran",
        "numpy",
        "scipy",
        "numba",
        "matplotlib",
        "meshio",
        "lammps",
        "dask",
        "distributed",
        "pysph",
    ):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    try:
        from hybridgran import engines

        out["liggghts"] = engines.get("liggghts").version()
    except Exception:  # noqa: BLE001 - a version string is optional provenance
        out["liggghts"] = None
    try:
        out["git_commit"] = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent, timeout=10
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def warm_up(ctx):
    """Tiny SPH runs (kinetic stress on and off) that compile the Numba kernels into their on-disk cache
    before anything is timed: in a fresh checkout the first run of each kernel variant would otherwise
    carry its compile time. Returns the wall times (the cost of JIT compilation, or of loading the cache)."""
    from hybridgran.bench.runs import run_collapse_case

    out = {}
    tiny = {
        **MINI_BED,
        **QUIET,
        "sph.spacing_m": 4e-3,
        "sph.t_end_s": 0.01,
        "sph.output_interval_s": 0.01,
        "physics.settle_time_s": 0.005,
    }
    for kinetic in (True, False):
        label = f"warmup_kinetic_{'on' if kinetic else 'off'}"
        res = run_collapse_case(
            label,
            ctx.suite.scene,
            {**tiny, "physics.kinetic_stress": kinetic},
            ctx.work / label,
            timeout_s=ctx.suite.case_timeout_s,
        )
        out[label] = {"wall_time_s": res.wall_time_s, "status": res.status, "reason": res.message or None}
    return out


# ---- the run ----------------------------------------------------------------------------------------
def run_bench(
    suite="quick",
    out_dir="bench",
    *,
    dem_reference=None,
    peer=None,
    only=None,
    workers=2,
    scheduler=None,
    progress=True,
    command=None,
    resume=False,
):
    """Run a suite's sections (all, or those in ``only``) and write the outputs; returns bench.json's dict.
    ``resume``: the convergence studies (SPH, DEM, shear cell) reuse the cases an earlier bench into
    the same folder finished with the same settings (:func:`hybridgran.bench.runs.run_collapse_case`).

    A section that raises is recorded as ``failed`` with its traceback's last line; the others still run."""
    if suite not in SUITES:
        raise InputError(f"--suite {suite!r}: allowed {sorted(SUITES)}")
    unknown = sorted(set(only or ()) - set(SECTIONS))
    if unknown:
        raise InputError(f"--only {','.join(unknown)}: unknown section(s); sections: {', '.join(SECTIONS)}")
    spec = SUITES[suite]
    if dem_reference is not None and not (Path(dem_reference) / "summary.json").is_file():
        raise InputError(f"--dem-reference {dem_reference}: no summary.json there (a hybridgran crosscheck output)")
    # absolute: sections run child processes in other working directories
    out_dir = Path(out_dir).resolve()
    dem_reference = Path(dem_reference).resolve() if dem_reference is not None else None
    ctx = Context(
        spec,
        out_dir,
        dem_reference=dem_reference,
        peer=peer,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        resume=resume,
    )
    ctx.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    meta = {
        "machine": machine_info(),
        "versions": versions(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command or f"hybridgran bench --suite {suite} --out {out_dir}",
    }
    results = {}
    order = [name for name in SECTIONS if not only or name in only]
    # DEM first so that its converged run can serve as the SPH's DEM reference when none was given
    order.sort(key=lambda n: 0 if n == "dem_convergence" else 1)
    if any(name in SPH_SECTIONS for name in order):
        ctx.say("warm-up: compiling the SPH kernels (not timed)")
        meta["jit_warmup"] = warm_up(ctx)
    for name in order:
        t0 = time.perf_counter()
        if name == "sph_convergence" and ctx.dem_reference is None and ctx.dem_reference_run:
            ctx.dem_reference = ctx.dem_reference_run.out_dir
        try:
            section = SECTIONS[name](ctx) or {}
            status = section.pop("status", "ok") if isinstance(section, dict) else "ok"
            reason = section.pop("reason", "") if isinstance(section, dict) else ""
        except Exception as exc:  # noqa: BLE001 - record and go on with the other sections
            section, status = {}, "failed"
            reason = f"{type(exc).__name__}: {exc}"
            (ctx.out / f"{name}.traceback.txt").write_text(traceback.format_exc())
        ctx.sections[name] = {"status": status, "reason": reason or None, "wall_time_s": time.perf_counter() - t0}
        results[name] = section
    meta["machine"]["load_average_end"] = machine_info()["load_average"]
    data = {
        "format": FORMAT,
        "version": VERSION,
        "suite": suite,
        "suite_description": spec.description,
        "suite_spec": _spec_dict(spec),
        "metadata": meta,
        "tolerance": TOLERANCE,
        "sections": ctx.sections,
        "rows": ctx.rows,
        **results,
        "wall_time_s": time.perf_counter() - started,
    }
    from hybridgran.bench.plots import write_figures
    from hybridgran.bench.tables import write_readme_table, write_tables

    data["files"] = {
        "tables": write_tables(ctx.out, data, ctx.stability_rows),
        "figures": write_figures(ctx.out, data, ctx.stability_rows),
        "readme_table": str(write_readme_table(ctx.out / "README_table.md", data).name),
    }
    write_json(ctx.out / "bench.json", data)
    return data


def _spec_dict(spec):
    d = asdict(spec)
    return json.loads(json.dumps(d, default=str))
