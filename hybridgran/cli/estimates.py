"""What ``--dry-run`` prints: the effective inputs of a command and rough estimates of its particles,
memory, disk and wall time, scaled from the measurements in docs/measurements.md (2-core VM). The
estimates are stated as such: the wall time of a run varies by a third on that machine alone.

The same estimates check a run against the machine before it starts (:func:`check_machine`): a run
whose memory exceeds the memory available is refused, one estimated longer than :data:`LONG_RUN_S`
is warned of unless ``--yes``.
"""

import math
import os
import warnings

from hybridgran.errors import HybridgranWarning, InputError

# docs/measurements.md, "Benchmark, quick suite": SPH throughput on the paper bed (9,360 particles,
# all awake) at 1 and 2 threads, and peak memory per particle at 2e4 particles (quasi-3-D, 2-D)
SPH_PARTICLE_STEPS_PER_S = {1: 6.19e5, 2: 9.26e5}
# docs/measurements.md, "cost and memory against size": the bench's scaling section, peak memory per
# particle of a collapsing bed at 1e4-1e6 particles (2-D 854-1,012 B, quasi-3-D 1,450-1,651 B: the
# largest), over the process's own footprint after the kernels are loaded (169-307 MB: the larger)
SPH_BYTES_PER_PARTICLE = {2: 1012, 3: 1651}
SPH_BASE_BYTES = 307e6
# docs/measurements.md, "Resource checks": the LAMMPS collapse deck's peak RSS per rank, 39.8 MB with
# 2,171 grains placed and 64.7 MB with 17,368 (the log's "Per MPI rank memory allocation" says 26.5 and
# 41.4 MiB, i.e. 1,027 B a grain: it leaves out the executable and MPI's buffers); a line through both
DEM_BYTES_PER_GRAIN = 1637
DEM_BASE_BYTES_PER_RANK = 36.2e6
DEM_OVERFILL = 1.2  # lammps_inputs/collapse.in's overfill: the grains placed per grain of the settled column
# docs/measurements.md, "hybridgran run": first compilation of the kernels (29 s run, 5.6 s from the cache)
SPH_FIRST_COMPILE_S = 25.0
# docs/measurements.md, the paper scene: 2.3 MB a VTU frame of 9,360 particles
VTU_BYTES_PER_PARTICLE = 2.3e6 / 9360
# measured LAMMPS cross-checks by MPI ranks: (grains, wall time s, grain diameter m, t_end s). 1 rank:
# docs/measurements.md, "hybridgran run", the quick bed; 2 ranks: docs/measurements.md, "validate
# --preset full", the paper bed at 1.0 mm (1.6 x what the quick bed's rate over 2 ranks gives)
DEM_WALL_REFERENCES = {1: (1729, 52.0, 1.5e-3, 2.0), 2: (24882, 1013.0, 1.0e-3, 2.0)}
DEM_PACKING = 0.6  # assumption: a poured bed of glass beads (the shear cell's settled packing is 0.59)
# docs/measurements.md, "Calibration": 4 packings x 3 normal stresses x 2 paths + 12 steady runs, 2 jobs
CALIBRATION_WALL_S = {"quick": 240.0, "paper": 3600.0}
# docs/measurements.md, "hybridgran run": calibration 99 s, SPH 33 s, LAMMPS 50 s, report 2 s
PIPELINE_WALL_S = 99.0 + 33.0 + 50.0 + 2.0
# hybridgran/bench/suite.py's module docstring: the sizes the suites are chosen for
BENCH_WALL = {"smoke": "a minute or two", "quick": "about 3 minutes", "full": "one to two hours"}
LONG_RUN_S = 2 * 3600.0  # a run estimated longer than this is warned of (unless --yes)


def duration(seconds):
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def sph_cost(scene):
    """(particles, steps to t_end, peak memory in bytes, wall time in s at most, threads) of an SPH
    collapse of ``scene``."""
    from hybridgran.sph.run import thread_count

    nx, nz = scene.lattice
    dim = scene.physics["dimension"]
    layers = scene.sph["depth_layers"] if dim == 3 else 1
    n = nx * nz * layers
    threads = thread_count(n)
    sp = scene.sph
    # time step of the stepper at rest with the initial sound speed unknown here: the paper scene's
    # mean, 1.96 s in 7,440 steps at spacing 1.23 mm and dt factor 1.5 (docs/measurements.md), scaled
    # by spacing and dt factor (dt ~ h / c)
    dt = (1.96 / 7440) * (scene.spacing_m / 1.23e-3) * (sp["dt_factor"] / 1.5)
    steps = sp["t_end_s"] / dt
    rate = SPH_PARTICLE_STEPS_PER_S[min(max(threads, 1), 2)]
    memory = SPH_BASE_BYTES + n * SPH_BYTES_PER_PARTICLE[dim]
    return n, steps, memory, n * steps / rate + SPH_FIRST_COMPILE_S, threads


def sph(scene):
    """Estimated particles, memory, disk and wall time of an SPH collapse of ``scene``."""
    n, steps, memory, wall, threads = sph_cost(scene)
    sp = scene.sph
    frames = int(sp["t_end_s"] / sp["output_interval_s"]) + 1
    disk = frames * n * VTU_BYTES_PER_PARTICLE if scene.output["vtu"] else 0.0
    return {
        "particles": n,
        "steps (to t_end; a run stopping at rest ends sooner)": round(steps),
        "peak memory (the process)": f"{memory / 1e6:.0f} MB",
        "VTU frames on disk (at most)": f"{frames} frames, {disk / 1e6:.0f} MB",
        "wall time (at most)": f"{duration(wall)} on {threads} thread(s)",
    }


def dem_grains(scene):
    """Grains of the DEM cross-check's column of ``scene`` (the preset resolved), at :data:`DEM_PACKING`."""
    d = scene.dem["grain_diameter_m"]
    return DEM_PACKING * scene.width_m * scene.height_m * scene.depth_m / (math.pi * d**3 / 6)


def dem_wall_s(scene, np_ranks):
    """Estimated wall time (s, at most: the run stops at rest) of a DEM cross-check of ``scene``."""
    ranks = max(np_ranks, 1)
    measured = max(k for k in DEM_WALL_REFERENCES if k <= ranks)
    grains, wall, d_ref, t_end_ref = DEM_WALL_REFERENCES[measured]
    # wall time ~ grains x steps; steps ~ t_end / dt with dt ~ d (fixed stiffness and density)
    wall *= dem_grains(scene) / grains * (d_ref / scene.dem["grain_diameter_m"]) * scene.dem["t_end_s"] / t_end_ref
    return wall * measured / ranks  # beyond the ranks measured: assumed to scale perfectly


def dem_bytes(grains, np_ranks):
    """Peak memory (bytes, all ranks) of a LAMMPS run that places ``grains`` over ``np_ranks`` ranks."""
    return max(np_ranks, 1) * DEM_BASE_BYTES_PER_RANK + grains * DEM_BYTES_PER_GRAIN


def dem(scene, np_ranks):
    """Estimated grains, memory and wall time of a DEM cross-check of ``scene`` (the preset resolved)."""
    grains, wall = dem_grains(scene), dem_wall_s(scene, np_ranks)
    return {
        "grains": round(grains),
        "peak memory (all ranks)": f"{dem_bytes(DEM_OVERFILL * grains, np_ranks) / 1e6:.0f} MB",
        "wall time": f"{duration(wall)} with {np_ranks} MPI rank(s), at most (stops at rest)",
    }


def dem_cost(scene, materials, np_ranks):
    """(grains placed, peak memory in bytes, wall time in s at most) of a DEM cross-check of ``scene``
    (the preset resolved) with ``materials``' size spread."""
    from hybridgran.dem.collapse import estimated_grains

    placed = DEM_OVERFILL * estimated_grains(scene, materials)
    return placed, dem_bytes(placed, np_ranks), dem_wall_s(scene, np_ranks)


def calibration_wall_s(preset, packings, jobs, natoms, speed_ratio=1.0):
    """Estimated wall time (s) of a calibration: the measured one of ``preset`` scaled by the packings,
    the runs side by side (the measurements are of 2 on 2 cores), the grains and ``speed_ratio``, the
    preset's plate-speed-set run time over the one asked for (a run's steps ~ strain / plate speed)."""
    from hybridgran.dem.shearcell import PRESETS

    wall = CALIBRATION_WALL_S[preset] * len(packings) / 4 * 2 / min(max(jobs, 1), 2)
    return wall * natoms / PRESETS[preset].natoms * speed_ratio


def calibration(preset, packings, jobs, natoms, np_ranks=1, speed_ratio=1.0):
    wall = calibration_wall_s(preset, packings, jobs, natoms, speed_ratio)
    return {
        "grains per packing": natoms,
        # the shear cell's grains assumed as costly as the collapse deck's (the same contact model)
        "peak memory (runs side by side)": f"{jobs * dem_bytes(natoms, np_ranks) / 1e6:.0f} MB",
        "wall time": f"{duration(wall)} ({len(packings)} packings, {jobs} runs side by side)",
    }


def pipeline():
    return {"wall time": f"{duration(PIPELINE_WALL_S)} (calibration, SPH, LAMMPS, report)", "memory": "not measured"}


def bench(suite):
    return {"wall time": BENCH_WALL.get(suite, "not measured"), "memory": "not measured"}


def machine():
    """Total and available memory (bytes, /proc/meminfo's MemTotal and MemAvailable) and the CPU count."""
    fields = {}
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                fields[key] = int(value.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    total = fields.get("MemTotal", math.inf)
    return {"total_bytes": total, "available_bytes": fields.get("MemAvailable", total), "cpus": os.cpu_count() or 1}


def check_machine(what, memory_bytes, wall_s, yes=False):
    """Before a run: InputError when its estimated peak memory exceeds the memory available; a
    HybridgranWarning when its estimated wall time exceeds :data:`LONG_RUN_S`, unless ``yes``."""
    host = machine()
    if memory_bytes > host["available_bytes"]:
        raise InputError(
            f"{what}: needs about {memory_bytes / 1e9:.2f} GB of memory, this machine has "
            f"{host['available_bytes'] / 1e9:.2f} GB available of {host['total_bytes'] / 1e9:.2f} GB; "
            "use a coarser resolution or larger grains"
        )
    if wall_s > LONG_RUN_S and not yes:
        warnings.warn(
            f"{what}: estimated to take about {duration(wall_s)} (over {duration(LONG_RUN_S)}) on "
            f"{host['cpus']} CPU(s); --dry-run shows the estimate, --yes silences this",
            HybridgranWarning,
            stacklevel=2,
        )


def print_dry_run(command, inputs, estimates):
    """The dry run's text: the effective inputs, then the estimates, one ``key: value`` a line."""
    print(f"hybridgran {command} --dry-run: nothing is run")
    print("effective inputs:")
    for key, value in inputs.items():
        print(f"  {key} = {value}")
    print("estimates (rough, scaled from docs/measurements.md):")
    for key, value in estimates.items():
        print(f"  {key}: {value}")
