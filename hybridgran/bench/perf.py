"""Throughput and memory of the solvers, measured near their limits.

* SPH throughput: particle-steps/s and pair interactions/s of the collapse step (time-step rule,
  step, blow-up check: what the solver's loop does) with 1 and 2 Numba threads
  (``numba.set_num_threads``), against a *bound* measured in the same process on the same state: a
  bare Numba density summation ``rho_i = sum_j m_j W_ij`` over the same neighbour table and particle
  order (:func:`hybridgran.sph.kernels.equations2d.summation_density_2d`, or ``summation_density_3d`` over
  the quasi-3-D table with its mirror images). A pair interaction is a moving
  particle and a neighbour closer than the kernel support, counted once per step (however many
  passes over the neighbours a step makes; the table's Verlet skin is not counted). ``sph_vs_bound`` = SPH pair
  interactions/s over the bound's (target >= 0.5). Steps and bound sums are timed in alternating
  blocks (THROUGHPUT_BLOCKS of each) and each side's fastest block counts: on the 2-core development
  VM the same kernel runs up to 3 x slower for minutes at a time, and one block of each timed one
  after the other gave ratios from 0.10 to 0.47 on the same code. The same two numbers with the
  granular particles in random order (the solver's periodic re-sort by cell switched off) show what
  locality is worth. The step breakdown (per kernel, at the most threads) adds
  ``pair_loops_cap_sph_vs_bound``: a bound sum over the time of the step's two pair loops alone, the
  ratio a step would reach if the law update, the table builds and the rest cost nothing.
* SPH memory: peak memory per granular particle of a run of N particles, in a child process
  (``ru_maxrss`` growth over the process's footprint after a warm-up run, and tracemalloc's peak of
  the numpy/Python heap).
* Post-processor memory: :func:`hybridgran.dem.postprocess.postprocess_dumps` on synthetic dump series of
  few and many frames; the peak must not grow with the number of frames (a streaming reader).
* DEM overhead: ``hybridgran crosscheck`` (deck generation, the engine, post-processing, outputs) over
  the same deck with the same ``-var`` values run bare with ``lmp -in`` (target <= 5 %).
"""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hybridgran.bench.runs import child_env, run_child, settings_args

QUIET_OUTPUT = {"output.vtu": False, "output.figures": False, "sph.checkpoint_every": 0}
THROUGHPUT_BLOCKS = 5  # alternating blocks of steps and of bound sums; each side's fastest counts
# the step's two passes over the neighbour table (velocity gradient, momentum equation): the step
# breakdown's bound time over theirs is the sph_vs_bound a step of these two loops alone would have
PAIR_LOOP_KERNELS = ("velocity_gradient_", "accelerations_")


# ---- SPH throughput ------------------------------------------------------------------------------
def _settled_run(scene, settings):
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import Run

    sc = load_scene(scene, {**settings, **QUIET_OUTPUT})
    run = Run(sc, out_dir=None, progress=False)
    run.settle()
    return run


def _time_steps(run, p, n_steps, timer=None):
    """Wall time of n_steps solver steps from state p; returns (seconds, new p, mean pair count).
    ``timer`` (a :class:`hybridgran.sph.stepper.KernelTimer`) books the time-step rule and the check."""
    st = run.stepper
    time_step, check = st.time_step, st.check
    if timer is not None:
        time_step, check = timer.wrap("Stepper.time_step", time_step), timer.wrap("Stepper.check", check)
    t = 0.0
    start = time.perf_counter()
    for k in range(n_steps):
        dt = time_step(p)
        p = st.step(p, dt)
        t += dt
        check(p, k, t, dt)
    wall = time.perf_counter() - start
    return wall, p, pairs_in_support(p, st.nl, run.setup.h)


def pairs_in_support(p, nl, h):
    """Pairs (i moving, j any) of the neighbour table closer than the kernel support 2h; in quasi-3-D
    an entry may be a mirror image of j (:mod:`hybridgran.sph.kernels.neighbours`), counted as its own pair."""
    from hybridgran.sph.kernels.neighbours import IMAGE_SHIFT, INDEX_MASK
    from hybridgran.sph.kernels.smoothing import SUPPORT

    nf = p.nf
    width = int(nl.nnb[:nf].max()) if nf else 0
    if width == 0:
        return 0
    idx = nl.nbr[:nf, :width]
    used = np.arange(width)[None, :] < nl.nnb[:nf, None]
    entry = np.where(used, idx, 0)
    j = entry & INDEX_MASK
    other = p.pos[j]
    depth = getattr(nl, "mirror_depth", 0.0)
    if depth > 0:
        img = entry >> IMAGE_SHIFT
        y = other[..., 1]
        other[..., 1] = np.where(img == 1, -y, np.where(img == 2, 2 * depth - y, y))
    d2 = ((p.pos[:nf, None, :] - other) ** 2).sum(-1)
    return int(np.count_nonzero(used & (d2 < (SUPPORT * h) ** 2)))


def _bound_kernel(run, p):
    """A bare density summation over the stepper's current neighbour table (the quasi-3-D one over
    the same entries, images included, in 3-D), compiled (cache) before it is returned."""
    from hybridgran.sph.kernels.equations2d import summation_density_2d
    from hybridgran.sph.kernels.equations3d import summation_density_3d

    nl = run.stepper.nl
    h = run.setup.h
    if run.setup.dim == 3:

        def bound():
            summation_density_3d(p.pos, p.mass, p.nf, nl.nbr, nl.nnb, h, nl.mirror_depth)
    else:

        def bound():
            summation_density_2d(p.pos, p.mass, p.nf, nl.nbr, nl.nnb, h)

    bound()
    return bound


def _time_interleaved(run, p, n_steps, blocks=THROUGHPUT_BLOCKS):
    """Steps and bound sums in ``blocks`` alternating blocks of ``n_steps / blocks`` each; returns
    (fastest step block, fastest bound block, each scaled to ``n_steps`` calls, s; new p; mean pair
    count of the step blocks)."""
    per_block = max(1, n_steps // blocks)
    step_best = bound_best = math.inf
    pairs = []
    for _ in range(blocks):
        wall, p, n_pairs = _time_steps(run, p, per_block)
        step_best = min(step_best, wall)
        pairs.append(n_pairs)
        bound = _bound_kernel(run, p)  # over the table the steps left
        start = time.perf_counter()
        for _ in range(per_block):
            bound()
        bound_best = min(bound_best, time.perf_counter() - start)
    scale = n_steps / per_block
    return step_best * scale, bound_best * scale, p, float(np.mean(pairs))


def step_breakdown(run, p, n_steps):
    """Where a step's time goes: every Numba kernel the stepper calls (:mod:`hybridgran.sph.kernel_calls`),
    the neighbour-table builds, the time-step rule and the blow-up check, booked by a
    :class:`hybridgran.sph.stepper.KernelTimer` for ``n_steps`` steps (exclusive times). Returns
    ({name: s per step}, total s per step, state); the remainder is Python between the calls."""
    from hybridgran.sph.stepper import KernelTimer

    timer = KernelTimer()
    run.stepper.time_kernels(timer)
    try:
        wall, p, _ = _time_steps(run, p, n_steps, timer)
    finally:
        run.stepper.time_kernels(None)
    per_step = {k: v / n_steps for k, v in sorted(timer.spent.items(), key=lambda kv: -kv[1])}
    return per_step, wall / n_steps, p


def _fastest_bound_sum(run, p, repeats=10):
    """Seconds of the fastest of ``repeats`` bound sums over the stepper's current table."""
    bound = _bound_kernel(run, p)
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        bound()
        best = min(best, time.perf_counter() - start)
    return best


def sph_throughput(scene, settings, *, threads=(1, 2), n_steps=200, warm_steps=20, unsorted=True, seed=1):
    """Throughput of the SPH step against the bare-kernel bound (module docstring). Returns a dict
    with one entry per (order, threads) in ``rows``."""
    import numba

    from hybridgran.sph.state import reorder

    run = _settled_run(scene, settings)
    p = run.p
    _, p, _ = _time_steps(run, p, warm_steps)  # compile / load kernels, leave the settled transient
    max_threads = numba.config.NUMBA_NUM_THREADS
    usable = [t for t in threads if t <= max_threads]
    rows = []
    orders = ["cell-sorted"] + (["random"] if unsorted else [])
    saved_resort = run.stepper.resort_every
    try:
        for order in orders:
            if order == "random":
                # the bench's only intervention in the solver: turn its periodic re-sort off so that a
                # shuffled particle order stays shuffled during the measurement
                run.stepper.resort_every = 10**12
                rng = np.random.default_rng(seed)
                p = reorder(p, rng.permutation(p.nf))
                run.stepper.nl.build(p.pos, p.nf)
            for nt in usable:
                numba.set_num_threads(nt)
                _time_steps(run, p, 3)
                wall, bound_wall, p, pairs = _time_interleaved(run, p, n_steps)
                table = int(run.stepper.nl.nnb[: p.nf].sum())
                sph_pairs_per_s = pairs * n_steps / wall
                bound_pairs_per_s = pairs * n_steps / bound_wall
                rows.append(
                    {
                        "solver": "sph",
                        "order": order,
                        "threads": nt,
                        "n_particles": int(p.nf),
                        "n_wall_particles": int(len(p.pos) - p.nf),
                        "n_steps": n_steps,
                        "pairs_per_step": pairs,
                        "table_entries_per_step": table,
                        "neighbours_per_particle": pairs / max(1, p.nf),
                        "wall_time_s": wall,
                        "step_time_s": wall / n_steps,
                        "timed_blocks": THROUGHPUT_BLOCKS,
                        "particle_steps_per_s": p.nf * n_steps / wall,
                        "pair_interactions_per_s": sph_pairs_per_s,
                        "bound_wall_time_s": bound_wall,
                        "bound_pair_interactions_per_s": bound_pairs_per_s,
                        "bound_particle_steps_per_s": p.nf * n_steps / bound_wall,
                        "sph_vs_bound": sph_pairs_per_s / bound_pairs_per_s,
                    }
                )
    finally:
        run.stepper.resort_every = saved_resort
        numba.set_num_threads(max_threads)
    breakdown = None
    try:
        p = reorder(p, np.argsort(run.stepper.nl.cell[: p.nf], kind="stable")) if unsorted else p
        run.stepper.nl.build(p.pos, p.nf)
        per_kernel, step_s, p = step_breakdown(run, p, max(10, n_steps // 2))
        bound_s = _fastest_bound_sum(run, p)
        loops_s = sum(v for k, v in per_kernel.items() if k.split(".")[-1].startswith(PAIR_LOOP_KERNELS))
        breakdown = {
            "threads": max_threads,
            "step_time_s": step_s,
            "per_step_s": per_kernel,
            "share": {k: v / step_s for k, v in per_kernel.items()},
            "python_between_calls_share": 1.0 - sum(per_kernel.values()) / step_s,
            "bound_sum_s": bound_s,
            "pair_loops_s": loops_s,
            "pair_loops_cap_sph_vs_bound": bound_s / loops_s if loops_s > 0 else None,
        }
    except Exception as exc:  # noqa: BLE001 - a diagnostic only
        breakdown = {"reason": f"{type(exc).__name__}: {exc}"}
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = None
    out = {
        "rows": rows,
        "step_breakdown": breakdown,
        "threading_layer": layer,
        "numba_num_threads": max_threads,
        "skipped_threads": [t for t in threads if t not in usable],
        "definition": "pair interaction = a moving particle and a neighbour closer than the kernel support 2h, "
        "counted once per step (the table also holds the skin); "
        "bound = bare Numba density summation over the same table and particle order",
        "target_sph_vs_bound": 0.5,
    }
    sorted_rows = [r for r in rows if r["order"] == "cell-sorted"]
    if sorted_rows:
        best = max(sorted_rows, key=lambda r: r["pair_interactions_per_s"])
        out["best"] = {
            k: best[k]
            for k in (
                "threads",
                "particle_steps_per_s",
                "pair_interactions_per_s",
                "sph_vs_bound",
                "bound_pair_interactions_per_s",
            )
        }
        if len(sorted_rows) > 1:
            one = next((r for r in sorted_rows if r["threads"] == 1), None)
            if one:
                out["thread_speedup"] = {
                    r["threads"]: r["pair_interactions_per_s"] / one["pair_interactions_per_s"] for r in sorted_rows
                }
        rnd = {r["threads"]: r for r in rows if r["order"] == "random"}
        out["unsorted_cost"] = {
            nt: sr["pair_interactions_per_s"] / rnd[nt]["pair_interactions_per_s"]
            for nt, sr in ((r["threads"], r) for r in sorted_rows)
            if nt in rnd
        }
    return out


# ---- SPH memory ----------------------------------------------------------------------------------
def _rss_now_bytes():
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE")


def _maxrss_bytes():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _reset_peak_rss():
    """Reset the process's peak RSS (Linux >= 4.0: VmHWM); False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_rss_bytes():
    """Peak RSS since the last :func:`_reset_peak_rss` (VmHWM), else of the whole process (ru_maxrss)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return _maxrss_bytes()


def array_bytes(*objects):
    """Bytes of the numpy arrays held as attributes of ``objects`` (a Particles, a NeighbourList)."""
    return sum(v.nbytes for obj in objects for v in vars(obj).values() if isinstance(v, np.ndarray))


MIN_3D_PARTICLES = 20_000  # fewer on the paper bed leave the kernel support wider than its 5 mm depth


def resolution_for(scene, n_particles):
    """Scene overrides that put about n_particles in the scene's bed: the spacing in 2-D; in
    quasi-3-D the spacing and the depth layers, keeping the scene's lattice aspect (depth spacing
    over plane spacing), so that a particle has the same neighbours at every count."""
    area = scene.width_m * scene.height_m
    if scene.physics["dimension"] == 2:
        return {"sph.spacing_m": math.sqrt(area / n_particles)}
    aspect = scene.depth_m / scene.sph["depth_layers"] / scene.spacing_m
    spacing = (area * scene.depth_m / (aspect * n_particles)) ** (1.0 / 3.0)
    layers = max(1, round(scene.depth_m / (aspect * spacing)))
    return {"sph.spacing_m": math.sqrt(area * layers / n_particles), "sph.depth_layers": layers}


def memory_probe(scene, settings, n_particles, steps=3):
    """In this process: a warm-up run of ~200 particles (quasi-3-D: MIN_3D_PARTICLES; Numba kernels
    loaded or compiled, so the compiler's memory is in the baseline, not in the measurement), then a
    run of ~n_particles on the same bed (:func:`resolution_for` the count; walls in place, no
    settling) for a few steps and one output frame (VTU and figures off: no meshio or matplotlib).
    Returns the peak memory of the big run over the baseline, as RSS growth and as tracemalloc's peak
    (numpy and Python allocations),
    the bytes of the solver's own arrays at the end (particles and neighbour table), per granular
    particle, and the wall time of building the setup and of the steps. The RSS peak is that of the
    big run alone where Linux lets the peak be reset (else the process's, warm-up included)."""
    import tracemalloc

    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import Run
    from hybridgran.sph.state import initial_particles

    base = load_scene(scene, {**settings, **QUIET_OUTPUT})

    def one(n):
        start = time.perf_counter()
        sc = load_scene(scene, {**settings, **QUIET_OUTPUT, **resolution_for(base, n)})
        run = Run(sc, out_dir=None, progress=False)
        p = initial_particles(run.setup)
        p = run.stepper.neighbours(p, force=True)
        built = time.perf_counter()
        for _ in range(steps):
            p = run.stepper.step(p, run.stepper.time_step(p))
        stepped = time.perf_counter()
        run.p = p
        run.output()
        return {
            "n_particles": p.nf,
            "n_wall_particles": len(p.pos) - p.nf,
            "solver_array_bytes": array_bytes(p, run.stepper.nl),
            "build_wall_time_s": built - start,
            "steps_wall_time_s": stepped - built,
            "n_steps": steps,
        }

    one(200 if base.physics["dimension"] == 2 else MIN_3D_PARTICLES)
    rss0 = _rss_now_bytes()
    # the peak of the big run alone: a warm-up that compiled kernels peaks higher than a 1e5 run
    peak_reset = _reset_peak_rss()
    tracemalloc.start()
    out = one(n_particles)
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    peak = max(0, _peak_rss_bytes() - rss0)
    nf = out["n_particles"]
    out.update(
        target_n_particles=n_particles,
        rss_peak_growth_bytes=peak,
        rss_bytes_per_particle=peak / nf,
        rss_peak_of="the big run (VmHWM reset before it)" if peak_reset else "the whole process (ru_maxrss)",
        tracemalloc_peak_bytes=traced_peak,
        tracemalloc_bytes_per_particle=traced_peak / nf,
        solver_array_bytes_per_particle=out["solver_array_bytes"] / nf,
        baseline_rss_bytes=rss0,
    )
    return out


def _probe_in_child(function, kwargs, timeout_s, cwd):
    """Run ``function`` of this module with ``kwargs`` in a child (:mod:`hybridgran.bench.probe`);
    returns (its result, "") or (None, why)."""
    from hybridgran.bench.probe import RESULT_PREFIX

    try:
        proc = subprocess.run(
            [sys.executable, "-m", "hybridgran.bench.probe", function, json.dumps(kwargs)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=child_env(),
            cwd=cwd,
        )
    except subprocess.TimeoutExpired:
        return None, f"timeout after {timeout_s:g} s"
    for line in proc.stdout.splitlines():
        if line.startswith(RESULT_PREFIX):
            return json.loads(line[len(RESULT_PREFIX) :]), ""
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return None, f"exit {proc.returncode}: {tail[0][:300]}"


def sph_memory(scene, settings, counts, work_dir, timeout_s=900):
    """memory_probe for each particle count, each in its own process. Returns rows (None + reason on
    failure) with the target 2 kB/particle."""
    rows = []
    for n in counts:
        result, why = _probe_in_child(
            "memory_probe", {"scene": scene, "settings": settings, "n_particles": int(n)}, timeout_s, work_dir
        )
        row = {
            "solver": "sph",
            "target_n_particles": int(n),
            "n_particles": None,
            "rss_bytes_per_particle": None,
            "tracemalloc_bytes_per_particle": None,
            "reason": why,
        }
        if result:
            row.update(result)
            row["reason"] = ""
        row["meets_target_2kB"] = (row["rss_bytes_per_particle"] <= 2048) if row["rss_bytes_per_particle"] else None
        rows.append(row)
    return rows


# ---- post-processor memory ---------------------------------------------------------------------------
def write_dump_series(folder, n_frames, n_atoms, seed=7):
    """Synthetic LAMMPS text dumps (atoms and contacts, SI, periodic x-y) of ``n_frames`` frames of a
    grain bed of ``n_atoms``: random positions, small velocities, contacts between nearby pairs
    (dx = x1 - x2, repulsive forces). Returns (atoms path, contacts path, box (3, 2))."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    d = 2e-4
    side = (n_atoms * d**3 / 0.6) ** (1 / 3)
    box = np.array([[0.0, side], [0.0, side], [0.0, side]])
    pos = rng.random((n_atoms, 3)) * side
    radius = np.full(n_atoms, 0.5 * d)
    mass = 2500.0 * math.pi / 6 * d**3 * np.ones(n_atoms)
    ids = np.arange(1, n_atoms + 1)
    order = np.argsort(pos[:, 0] + 1e-3 * pos[:, 1])
    i1 = order[:-1]
    i2 = order[1:]
    header_box = "ITEM: BOX BOUNDS pp pp ff\n" + "".join(f"{float(lo)!r} {float(hi)!r}\n" for lo, hi in box)
    atoms_path, contacts_path = folder / "atoms.dump", folder / "contacts.dump"
    with open(atoms_path, "w") as fa, open(contacts_path, "w") as fc:
        for f in range(n_frames):
            step = 1000 * f
            vel = 1e-3 * rng.standard_normal((n_atoms, 3))
            frame_pos = np.mod(pos + vel * 1e-3 * f, side)
            fa.write(
                f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n_atoms}\n{header_box}"
                "ITEM: ATOMS id x y z vx vy vz radius mass\n"
            )
            np.savetxt(fa, np.column_stack([ids, frame_pos, vel, radius, mass]), fmt="%.9g")
            dx = frame_pos[i1] - frame_pos[i2]
            dx -= side * np.round(dx / side)
            force = 1e-4 * dx / np.maximum(np.linalg.norm(dx, axis=1, keepdims=True), 1e-12)
            fc.write(
                f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(i1)}\n{header_box}"
                "ITEM: ENTRIES id1 id2 fx fy fz dx dy dz\n"
            )
            np.savetxt(fc, np.column_stack([ids[i1], ids[i2], force, dx]), fmt="%.9g")
    return atoms_path, contacts_path, box


def postprocess_probe(atoms, contacts, box, out_dir):
    """Run the post-processor on a dump series in this process; its peak memory."""
    import tracemalloc

    from hybridgran.dem.cellstate import Cell
    from hybridgran.dem.postprocess import postprocess_dumps

    box = np.asarray(box)
    cell = Cell(box[:, 0], box[:, 1])
    rss0 = _rss_now_bytes()
    _reset_peak_rss()
    tracemalloc.start()
    start = time.perf_counter()
    summary = postprocess_dumps(atoms, contacts, cell, out_dir, dt=1e-6, progress=False)
    wall = time.perf_counter() - start
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "n_frames": summary["n_frames"],
        "tracemalloc_peak_bytes": traced_peak,
        "rss_peak_growth_bytes": max(0, _peak_rss_bytes() - rss0),
        "wall_time_s": wall,
    }


def postprocess_memory(work_dir, frame_counts, n_atoms, timeout_s=900):
    """Peak memory of the post-processor against the number of frames (each count in a child process)."""
    rows = []
    for n_frames in frame_counts:
        folder = Path(work_dir) / f"dumps_{n_frames}"
        atoms, contacts, box = write_dump_series(folder, n_frames, n_atoms)
        size = atoms.stat().st_size + contacts.stat().st_size
        result, why = _probe_in_child(
            "postprocess_probe",
            {"atoms": str(atoms), "contacts": str(contacts), "box": box.tolist(), "out_dir": str(folder / "post")},
            timeout_s,
            work_dir,
        )
        row = {
            "n_frames": n_frames,
            "n_atoms": n_atoms,
            "dump_bytes": size,
            "tracemalloc_peak_bytes": None,
            "rss_peak_growth_bytes": None,
            "wall_time_s": None,
            "reason": why,
        }
        if result:
            row.update(result)
            row["reason"] = ""
        rows.append(row)
        for path in (atoms, contacts):
            path.unlink(missing_ok=True)  # the series can be large; the numbers are what we keep
    peaks = [r["tracemalloc_peak_bytes"] for r in rows if r["tracemalloc_peak_bytes"]]
    ratio = peaks[-1] / peaks[0] if len(peaks) == len(rows) and len(peaks) > 1 else None
    frames_ratio = frame_counts[-1] / frame_counts[0] if len(frame_counts) > 1 else None
    return {
        "rows": rows,
        "peak_ratio_many_over_few": ratio,
        "frame_ratio": frames_ratio,
        "independent_of_frames": (ratio is not None and ratio < 1.25),
        "criterion": "peak(many frames) / peak(few frames) < 1.25 (tracemalloc peak of the post-processor)",
    }


# ---- DEM overhead --------------------------------------------------------------------------------
def _children_cpu_s():
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


# ``python -m hybridgran.cli ARGS`` that also prints its own CPU time (user + system, without its
# children: the engine) when it exits
_SELF_CPU = (
    "import atexit, resource, runpy, sys\n"
    "def report():\n"
    "    u = resource.getrusage(resource.RUSAGE_SELF)\n"
    "    print(f'BENCH-SELF-CPU {u.ru_utime + u.ru_stime!r}', file=sys.stderr)\n"
    "atexit.register(report)\n"
    "runpy.run_module('hybridgran.cli', run_name='__main__', alter_sys=True)\n"
)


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
        return {"status": "skipped", "reason": "LAMMPS Python module / lmp launcher not installed"}
    work_dir = Path(work_dir)
    subprocess.run([lammps.executable(), "-h"], capture_output=True, timeout=60)  # shared libraries into the page cache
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
        "-c",
        _SELF_CPU,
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
    proc = subprocess.run(
        cmd, cwd=out_dir, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True, timeout=timeout_s
    )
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
