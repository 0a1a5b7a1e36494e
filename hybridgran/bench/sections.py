"""The bench's sections by name (:data:`SECTIONS`): the convergence studies
(:mod:`hybridgran.bench.convergence`), throughput (with the PySPH peer), memory, cost and memory
against size (scaling), the channel's depth resolved (depth), the DEM overhead, the SPH collapse on a
shared machine, the stability sweep and the skips."""

from dataclasses import asdict, replace

from hybridgran.bench.context import skipped
from hybridgran.bench.convergence import dem_convergence, shear_convergence, sph_convergence
from hybridgran.bench.specs import PLANE, QUIET, TOLERANCE


def throughput(ctx):
    from hybridgran.bench.throughput import sph_throughput

    s = ctx.suite
    out = {"sizes": []}
    for dx in s.throughput_spacings:
        ctx.say(f"SPH throughput at spacing {dx * 1e3:g} mm")
        out["sizes"].append(
            sph_throughput(s.scene, {**s.throughput_settings, "sph.spacing_m": dx}, n_steps=s.throughput_steps)
        )
    first = out["sizes"][0]
    out["best"] = first.get("best")
    if ctx.peer:
        from hybridgran.bench.peer import pysph_dam_break

        ctx.say("PySPH peer")
        out["peer"] = pysph_dam_break(ctx.work / "pysph", quick=ctx.suite.name != "full")
        one = [r for r in first["rows"] if r["order"] == "cell-sorted" and r["threads"] == 1]
        ours = one[0]["pair_interactions_per_s"] if one else None
        theirs = out["peer"].get("pair_interactions_per_s") if out["peer"].get("status") == "ok" else None
        out["ours_over_pysph"] = ours / theirs if ours and theirs else None
        out["ours_over_pysph_target"] = 1.5
        out["ours_over_pysph_definition"] = "our pair interactions/s at 1 thread over PySPH's (serial), same run"
    else:
        out["peer"] = {"status": "skipped", "reason": "pysph: not run in this suite (--peer runs it)"}
        out["ours_over_pysph"] = None
    return out


def memory(ctx):
    from hybridgran.bench.memory import MIN_3D_PARTICLES, postprocess_memory, sph_memory

    s = ctx.suite
    out = {}
    if s.memory_counts:
        ctx.say(f"SPH memory at {', '.join(f'{n:g}' for n in s.memory_counts)} particles")
        out["sph"] = sph_memory(s.scene, {**QUIET, **PLANE}, s.memory_counts, ctx.work, timeout_s=s.case_timeout_s)
        counts_3d = [n for n in s.memory_counts if n >= MIN_3D_PARTICLES]
        out["sph_3d"] = sph_memory(s.scene, QUIET, counts_3d, ctx.work, timeout_s=s.case_timeout_s)
    ctx.say("post-processor memory")
    out["postprocess"] = postprocess_memory(
        ctx.work / "postprocess_memory", s.postprocess_frames, s.postprocess_atoms, timeout_s=s.case_timeout_s
    )
    return out


def scaling(ctx):
    from hybridgran.bench.scaling import sph_scaling

    counts = ctx.suite.scaling_counts
    if not counts:
        return skipped("not in this suite")
    ctx.say(f"SPH cost and memory against size at {', '.join(f'{n:g}' for n in counts)} particles, 2-D and quasi-3-D")
    return sph_scaling(ctx.suite.scene, QUIET, counts, ctx.work, timeout_s=ctx.suite.case_timeout_s)


def depth(ctx):
    from hybridgran.bench.depth import depth_resolution

    layers = ctx.suite.depth_layers
    if not layers:
        return skipped("not in this suite")
    ctx.say(f"the channel's depth resolved: {', '.join(map(str, layers))} layers, run to rest")
    return depth_resolution(ctx.suite.scene, QUIET, layers, ctx.work / "depth", timeout_s=ctx.suite.case_timeout_s)


def dem_overhead(ctx):
    from hybridgran.bench.dem_overhead import dem_overhead as measure

    s = ctx.suite
    if not s.dem_overhead:
        return skipped("not in this suite")
    ctx.say("DEM overhead (hybridgran crosscheck vs bare lmp -in)")
    if s.name == "full":
        # what `hybridgran run` cross-checks: the quick preset (the half-size paper bed, 1.5 mm grains,
        # ~1,700 grains) with the default outputs (VTU series and figures)
        return {
            **measure(s.scene, {}, ctx.work / "dem_overhead", preset="quick", timeout_s=s.case_timeout_s, repeats=3),
            "representative": True,
        }
    # smaller suites: the tiny DEM bed (a few hundred grains, outputs off), where the fixed start-up dominates
    settings = {**s.dem_settings, "dem.grain_diameter_m": s.dem_default[0], "dem.dt_factor": s.dem_default[1]}
    return {
        **measure(s.scene, settings, ctx.work / "dem_overhead", preset="full", timeout_s=s.case_timeout_s),
        "representative": False,
    }


def shared_machine(ctx):
    from hybridgran.bench.shared_machine import shared_machine as measure

    s = ctx.suite
    ctx.say("SPH collapse alone and beside a busy process")
    return measure(
        s.shared_machine_scene,
        s.shared_machine_settings,
        ctx.work / "shared_machine",
        repeats=s.shared_machine_repeats,
        timeout_s=s.case_timeout_s,
        say=ctx.say,
    )


# ---- stability and skips ----------------------------------------------------------------------------------
def stability(ctx):
    from hybridgran.bench.stability import build_cases, map_cases, summarise
    from hybridgran.config.scene import load_scene

    s = ctx.suite
    base = load_scene(s.scene, s.stability_settings)
    grid = s.stability
    if grid.default_spacing is None:
        grid = replace(grid, default_spacing=grid.spacings[0])
    cases = build_cases(grid, s.stability_settings, base.width_m, base.height_m)
    ctx.say(f"stability sweep: {len(cases)} cases")
    rows, scheduler = map_cases(cases, s.scene, ctx.work / "stability", workers=ctx.workers, scheduler=ctx.scheduler)
    ctx.stability_rows = rows
    out = summarise(rows, s.default_dt_factor)
    out["scheduler"] = scheduler
    out["grid"] = asdict(grid)
    return out


def skips(ctx):
    from hybridgran.bench.skips import measure_skips

    if not ctx.suite.skips:
        return skipped("not in this suite")
    ctx.say("skips")
    # the smaller suites time the skips on the miniature bed, where a process's start-up dominates
    return {**measure_skips(ctx, TOLERANCE), "representative": ctx.suite.name == "full"}


SECTIONS = {
    "sph_convergence": sph_convergence,
    "dem_convergence": dem_convergence,
    "shear_convergence": shear_convergence,
    "throughput": throughput,
    "memory": memory,
    "scaling": scaling,
    "depth": depth,
    "dem_overhead": dem_overhead,
    "shared_machine": shared_machine,
    "stability": stability,
    "skips": skips,
}


SPH_SECTIONS = ("sph_convergence", "throughput", "memory", "scaling", "depth", "shared_machine", "stability", "skips")
