"""Cost and memory against size: ns per particle-step and peak resident bytes per particle of a
collapsing bed from 1e4 to 1e6 particles, 2-D and quasi-3-D, each size in a process of its own.

A case is the scene at :func:`hybridgran.bench.memory.resolution_for` the count (the lattice's
aspect kept, so that a particle has the same neighbours at every size), its walls removed from the
geostatic start without settling (the bed collapses from the first step), sorted by cell as the
solver's periodic re-sort would leave it, then SCALING_STEPS steps in SCALING_BLOCKS blocks; the
fastest block's time per particle-step counts (the development VM runs the same kernel up to 3 x
slower for minutes at a time: :mod:`hybridgran.bench.throughput`). Sleep is off: only a collapse
run enables it (:meth:`hybridgran.sph.stepper.Stepper.enable_sleep`), and every row checks that
each particle was integrated at each step. So few steps of a bed starting from rest seldom need a
new neighbour table, so the table's build is timed on its own after them (fastest of
SCALING_BLOCKS builds, ns per particle). Memory is the peak RSS growth of the case over the
process's footprint after a small warm-up run (kernels loaded;
:func:`hybridgran.bench.memory.peak_rss_growth`) over the granular particles; the solver's arrays
are split into the neighbour table and the rest, to show which part grows.

Targets: ns per particle-step at the largest size within SCALING_COST_RATIO x that at the smallest;
bytes per particle at most BYTES_TARGET[dimension].
"""

import math
import time

import numpy as np

from hybridgran.bench.memory import array_bytes, peak_rss_growth, probe_in_child, resolution_for
from hybridgran.bench.runs import QUIET_OUTPUT
from hybridgran.bench.specs import WARM_UP_BED

SCALING_STEPS = 20
SCALING_BLOCKS = 4
SCALING_COST_RATIO = 1.5  # ns per particle-step, largest size over smallest
BYTES_TARGET = {2: 1000, 3: 2000}  # peak RSS growth per granular particle, by dimension


def _collapsing_case(scene, settings, n_particles=None):
    """(stepper, particles) of ~n_particles (None: the scene's resolution) with the removed walls
    gone, sorted by cell, table built."""
    from hybridgran.config.scene import load_scene
    from hybridgran.sph.run import Run
    from hybridgran.sph.state import initial_particles, remove_walls, reorder

    sc = load_scene(scene, {**settings, **QUIET_OUTPUT})
    if n_particles is not None:
        sc = load_scene(scene, {**settings, **QUIET_OUTPUT, **resolution_for(sc, n_particles)})
    run = Run(sc, out_dir=None, progress=False)
    st = run.stepper
    p = remove_walls(initial_particles(run.setup), sc.removed_walls)
    st.neighbours(p, force=True)
    p = reorder(p, np.argsort(st.nl.cell[: p.nf], kind="stable"))
    return st, st.neighbours(p, force=True)


def _timed_blocks(st, p, steps, blocks):
    """Seconds of each of ``blocks`` blocks of ``steps // blocks`` steps, and the state after them."""
    walls = []
    for _ in range(blocks):
        start = time.perf_counter()
        for _ in range(steps // blocks):
            p = st.step(p, st.time_step(p))
        walls.append(time.perf_counter() - start)
    return walls, p


def _fastest_build(nl, p, repeats):
    """Seconds of the fastest of ``repeats`` neighbour-table builds on the state ``p``."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        nl.build(p.pos, p.nf)
        best = min(best, time.perf_counter() - start)
    return best


def warm_up_probe(scene, settings, steps=SCALING_STEPS):
    """In this process: the WARM_UP_BED case for ``steps`` steps; its dimension. Run in a process of
    its own first, it compiles the kernels into Numba's cache: memory freed by the compiler would
    otherwise be reused by the measured case and hide part of its growth."""
    st, p = _collapsing_case(scene, {**settings, **WARM_UP_BED})
    _timed_blocks(st, p, steps, 1)
    return st.setup.dim


def scaling_probe(scene, settings, n_particles, steps=SCALING_STEPS, blocks=SCALING_BLOCKS):
    """In this process: the warm-up case (kernels loaded from the cache, their memory in the
    baseline), then the timed case of ~n_particles (module docstring); its row."""
    import numba

    dim = warm_up_probe(scene, settings, steps)

    def case():
        st, p = _collapsing_case(scene, settings, n_particles)
        builds = st.nl.n_builds
        walls, p = _timed_blocks(st, p, steps, blocks)
        return st, p, walls, st.nl.n_builds - builds, _fastest_build(st.nl, p, blocks)

    (st, p, walls, builds, build_s), peak, how = peak_rss_growth(case)
    nf = p.nf
    per_block = (steps // blocks) * nf
    table = array_bytes(st.nl)
    return {
        "dimension": dim,
        "target_n_particles": int(n_particles),
        "n_particles": int(nf),
        "n_wall_particles": int(len(p.pos) - nf),
        "n_steps": (steps // blocks) * blocks,
        "timed_blocks": blocks,
        "threads": numba.get_num_threads(),
        "ns_per_particle_step": 1e9 * min(walls) / per_block,
        "mean_ns_per_particle_step": 1e9 * sum(walls) / (per_block * blocks),
        "table_builds_in_window": int(builds),
        "table_build_ns_per_particle": 1e9 * build_s / nf,
        "all_awake": st.sleep is None and st.awake_steps == nf * (steps // blocks) * blocks,
        "max_speed_mps": float(np.sqrt((p.vel[:nf] ** 2).sum(axis=1).max())),
        "bytes_per_particle": peak / nf,
        "rss_peak_growth_bytes": peak,
        "rss_peak_of": how,
        "table_capacity": int(st.nl.capacity),
        "table_bytes_per_particle": table / nf,
        "particle_array_bytes_per_particle": array_bytes(p) / nf,
    }


def sph_scaling(scene, settings, counts, work_dir, timeout_s=900, dimensions=(2, 3)):
    """scaling_probe for each dimension and count, each in its own process after a warm_up_probe
    process per dimension; rows (None + reason on failure) and the target checks per dimension."""
    rows = []
    for dim in dimensions:
        probe_in_child(
            "warm_up_probe", {"scene": scene, "settings": {**settings, "physics.dimension": dim}}, timeout_s, work_dir
        )
    for dim, n in ((dim, n) for dim in dimensions for n in counts):
        result, why = probe_in_child(
            "scaling_probe",
            {"scene": scene, "settings": {**settings, "physics.dimension": dim}, "n_particles": int(n)},
            timeout_s,
            work_dir,
        )
        row = {"dimension": dim, "target_n_particles": int(n), "n_particles": None, "ns_per_particle_step": None}
        row.update({"bytes_per_particle": None, "reason": why} if result is None else {**result, "reason": ""})
        rows.append(row)
    return {"rows": rows, "targets": [targets([r for r in rows if r["dimension"] == dim]) for dim in dimensions]}


def targets(rows):
    """The target checks of one dimension's rows (smallest to largest count); None where a row the
    check needs did not run."""
    small, large = rows[0], rows[-1]
    measured = all(r["ns_per_particle_step"] is not None for r in rows)

    def ratio(key):
        return large[key] / small[key] if len(rows) > 1 and small[key] and large[key] else None

    cost = ratio("ns_per_particle_step")
    largest_bytes = max(r["bytes_per_particle"] for r in rows) if measured else None
    bound = BYTES_TARGET[small["dimension"]]
    return {
        "dimension": small["dimension"],
        "cost_ratio_largest_over_smallest": cost,
        "table_build_cost_ratio_largest_over_smallest": ratio("table_build_ns_per_particle") if measured else None,
        "cost_ratio_target": SCALING_COST_RATIO,
        "meets_cost_target": cost <= SCALING_COST_RATIO if cost is not None else None,
        "largest_bytes_per_particle": largest_bytes,
        "bytes_per_particle_target": bound,
        "meets_bytes_target": largest_bytes <= bound if largest_bytes is not None else None,
        "all_awake": all(r["all_awake"] for r in rows) if measured else None,
    }
