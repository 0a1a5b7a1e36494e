"""What ``--dry-run`` prints: the effective inputs of a command and rough estimates of its particles,
memory, disk and wall time, scaled from the measurements in docs/measurements.md (2-core VM). The
estimates are stated as such: the wall time of a run varies by a third on that machine alone.
"""

import math

# docs/measurements.md, "Benchmark, quick suite": SPH throughput on the paper bed (9,360 particles,
# all awake) at 1 and 2 threads, and peak memory per particle at 2e4 particles (quasi-3-D, 2-D)
SPH_PARTICLE_STEPS_PER_S = {1: 6.19e5, 2: 9.26e5}
SPH_BYTES_PER_PARTICLE = {3: 972, 2: 784}
# docs/measurements.md, "hybridgran run": first compilation of the kernels (29 s run, 5.6 s from the cache)
SPH_FIRST_COMPILE_S = 25.0
# docs/measurements.md, the paper scene: 2.3 MB a VTU frame of 9,360 particles
VTU_BYTES_PER_PARTICLE = 2.3e6 / 9360
# docs/measurements.md, "hybridgran run": the quick LAMMPS cross-check, 1,729 grains in 52 s
DEM_QUICK_GRAINS, DEM_QUICK_WALL_S, DEM_QUICK_D_M, DEM_QUICK_T_END_S = 1729, 52.0, 1.5e-3, 2.0
DEM_PACKING = 0.6  # assumption: a poured bed of glass beads (the shear cell's settled packing is 0.59)
# docs/measurements.md, "Calibration": 4 packings x 3 normal stresses x 2 paths + 12 steady runs, 2 jobs
CALIBRATION_WALL_S = {"quick": 240.0, "paper": 3600.0}
# docs/measurements.md, "hybridgran run": calibration 70 s, SPH 29 s, LAMMPS 52 s (the report: seconds)
PIPELINE_WALL_S = 70.0 + 29.0 + 52.0
# hybridgran/bench/suite.py's module docstring: the sizes the suites are chosen for
BENCH_WALL = {"smoke": "a minute or two", "quick": "about 3 minutes", "full": "one to two hours"}


def duration(seconds):
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def sph(scene):
    """Estimated particles, memory, disk and wall time of an SPH collapse of ``scene``."""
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
    frames = int(sp["t_end_s"] / sp["output_interval_s"]) + 1
    disk = frames * n * VTU_BYTES_PER_PARTICLE if scene.output["vtu"] else 0.0
    return {
        "particles": n,
        "steps (to t_end; a run stopping at rest ends sooner)": round(steps),
        "solver memory (beyond the Python process)": f"{n * SPH_BYTES_PER_PARTICLE[dim] / 1e6:.1f} MB",
        "VTU frames on disk (at most)": f"{frames} frames, {disk / 1e6:.0f} MB",
        "wall time (at most)": f"{duration(n * steps / rate + SPH_FIRST_COMPILE_S)} on {threads} thread(s)",
    }


def dem_grains(scene):
    """Grains of the DEM cross-check's column of ``scene`` (the preset resolved), at :data:`DEM_PACKING`."""
    d = scene.dem["grain_diameter_m"]
    return DEM_PACKING * scene.width_m * scene.height_m * scene.depth_m / (math.pi * d**3 / 6)


def dem_wall_s(scene, np_ranks):
    """Estimated wall time (s, at most: the run stops at rest) of a DEM cross-check of ``scene``."""
    d = scene.dem["grain_diameter_m"]
    # wall time ~ grains x steps; steps ~ t_end / dt with dt ~ d (fixed stiffness and density)
    wall = DEM_QUICK_WALL_S * dem_grains(scene) / DEM_QUICK_GRAINS * (DEM_QUICK_D_M / d)
    return wall * scene.dem["t_end_s"] / DEM_QUICK_T_END_S / max(np_ranks, 1)


def dem(scene, np_ranks):
    """Estimated grains and wall time of a DEM cross-check of ``scene`` (the preset resolved)."""
    grains, wall = dem_grains(scene), dem_wall_s(scene, np_ranks)
    return {
        "grains": round(grains),
        "memory": "not measured",
        "wall time": f"{duration(wall)} with {np_ranks} MPI rank(s), at most (stops at rest)",
    }


def calibration(preset, packings, jobs, natoms):
    # the measured wall times are of all 4 packings with 2 runs side by side; the runs share the cores
    wall = CALIBRATION_WALL_S[preset] * len(packings) / 4 * 2 / min(max(jobs, 1), 2)
    return {
        "grains per packing": natoms,
        "memory": "not measured",
        "wall time": f"{duration(wall)} ({len(packings)} packings, {jobs} runs side by side)",
    }


def pipeline():
    return {"wall time": f"{duration(PIPELINE_WALL_S)} (calibration, SPH, LAMMPS, report)", "memory": "not measured"}


def bench(suite):
    return {"wall time": BENCH_WALL.get(suite, "not measured"), "memory": "not measured"}


def print_dry_run(command, inputs, estimates):
    """The dry run's text: the effective inputs, then the estimates, one ``key: value`` a line."""
    print(f"hybridgran {command} --dry-run: nothing is run")
    print("effective inputs:")
    for key, value in inputs.items():
        print(f"  {key} = {value}")
    print("estimates (rough, scaled from docs/measurements.md):")
    for key, value in estimates.items():
        print(f"  {key}: {value}")
