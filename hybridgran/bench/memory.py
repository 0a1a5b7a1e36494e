"""Peak memory of the SPH solver and of the post-processor, each in a child process.

* SPH memory: peak memory per granular particle of a run of N particles, in a child process
  (``ru_maxrss`` growth over the process's footprint after a warm-up run, and tracemalloc's peak of
  the numpy/Python heap).
* Post-processor memory: :func:`hybridgran.dem.postprocess.postprocess_dumps` on synthetic dump series of
  few and many frames; the peak must not grow with the number of frames (a streaming reader).
"""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hybridgran.bench.runs import QUIET_OUTPUT, child_env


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
    """Bytes of the numpy arrays held as attributes of ``objects`` (a Particles, a NeighbourList), each
    buffer counted once (a view, such as a table's anchor positions, adds nothing)."""
    buffers = {}
    for v in (v for obj in objects for v in vars(obj).values() if isinstance(v, np.ndarray)):
        while isinstance(v.base, np.ndarray):
            v = v.base
        buffers[id(v)] = v.nbytes
    return sum(buffers.values())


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

    def traced():
        tracemalloc.start()
        out = one(n_particles)
        _, traced_peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return out, traced_peak

    one(200 if base.physics["dimension"] == 2 else MIN_3D_PARTICLES)
    (out, traced_peak), peak, peak_of = peak_rss_growth(traced)
    nf = out["n_particles"]
    out.update(
        target_n_particles=n_particles,
        rss_peak_growth_bytes=peak,
        rss_bytes_per_particle=peak / nf,
        rss_peak_of=peak_of,
        tracemalloc_peak_bytes=traced_peak,
        tracemalloc_bytes_per_particle=traced_peak / nf,
        solver_array_bytes_per_particle=out["solver_array_bytes"] / nf,
    )
    return out


def peak_rss_growth(measure):
    """(``measure()``, its peak RSS over the process's footprint before it, bytes; what that peak is of).
    The peak is that of ``measure`` alone where Linux lets it be reset: a warm-up that compiled kernels
    peaks higher than a 1e5-particle run."""
    rss0 = _rss_now_bytes()
    reset = _reset_peak_rss()
    out = measure()
    peak = max(0, _peak_rss_bytes() - rss0)
    return out, peak, "the measured run (VmHWM reset before it)" if reset else "the whole process (ru_maxrss)"


def probe_in_child(function, kwargs, timeout_s, cwd):
    """Run the probe ``function`` (:data:`hybridgran.bench.probe.PROBES`) with ``kwargs`` in a child
    whose working directory is ``cwd``; returns (its result, "") or (None, why)."""
    from hybridgran.bench.probe import RESULT_PREFIX

    Path(cwd).mkdir(parents=True, exist_ok=True)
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
        result, why = probe_in_child(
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
        result, why = probe_in_child(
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
