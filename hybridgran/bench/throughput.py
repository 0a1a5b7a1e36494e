"""SPH throughput, measured near its limit.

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
  ratio a step would reach if the law update, the table builds and the rest cost nothing; and its
  inverse per table entry, ``pair_loops_vs_bound_per_entry`` (the two loops' ns per entry of the
  moving particles' rows over the bound's; target <= PAIR_LOOPS_PER_ENTRY_TARGET), with each loop's
  and the bound's ns per entry beside it.
"""

import math
import time

import numpy as np

from hybridgran.bench.runs import QUIET_OUTPUT

THROUGHPUT_BLOCKS = 5  # alternating blocks of steps and of bound sums; each side's fastest counts
# the step's two passes over the neighbour table (velocity gradient, momentum equation): the step
# breakdown's bound time over theirs is the sph_vs_bound a step of these two loops alone would have
PAIR_LOOP_KERNELS = ("velocity_gradient_", "accelerations_")
# the two pair loops' time per table entry over the bound's: what they read per entry (4 values the
# bound, 7 the gradient, 16-19 the momentum loop), each pair visited from both sides
PAIR_LOOPS_PER_ENTRY_TARGET = 3.5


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
        loops = {k: v for k, v in per_kernel.items() if k.split(".")[-1].startswith(PAIR_LOOP_KERNELS)}
        loops_s = sum(loops.values())
        entries = int(run.stepper.nl.nnb[: p.nf].sum())
        breakdown = {
            "threads": max_threads,
            "step_time_s": step_s,
            "per_step_s": per_kernel,
            "share": {k: v / step_s for k, v in per_kernel.items()},
            "python_between_calls_share": 1.0 - sum(per_kernel.values()) / step_s,
            "bound_sum_s": bound_s,
            "pair_loops_s": loops_s,
            "pair_loops_cap_sph_vs_bound": bound_s / loops_s if loops_s > 0 else None,
            "table_entries": entries,
            "bound_ns_per_entry": 1e9 * bound_s / entries,
            "pair_loop_ns_per_entry": {k: 1e9 * v / entries for k, v in loops.items()},
            "pair_loops_vs_bound_per_entry": loops_s / bound_s,
            "pair_loops_vs_bound_per_entry_target": PAIR_LOOPS_PER_ENTRY_TARGET,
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
