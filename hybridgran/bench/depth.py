"""The channel's depth resolved: the scene run to rest with several particle layers across the
channel (``sph.depth_layers``, quasi-3-D) at the scene's in-plane spacing, so that the depth
resolution is the only change: each run's wall time, peak memory and deposit, and the deposit's
change against the scene's own layer count (the paper bed's 3).

Each run is ``hybridgran collapse`` called in a process of its own (:func:`collapse_probe`), whose
peak resident memory (``ru_maxrss``: the interpreter, Numba and the run) is the run's.
"""

from hybridgran.bench.memory import probe_in_child
from hybridgran.bench.runs import (
    ERROR_KEYS,
    REPEAT_DISORDER,
    collect_result,
    deposit_errors,
    largest_errors,
    perturbed,
    settings_args,
)
from hybridgran.bench.specs import WARM_UP_BED


def collapse_probe(argv):
    """In this process: ``hybridgran ARGV``; its exit code, wall time, the process's peak RSS and the
    end of what it wrote to stderr (a failure's reason)."""
    import contextlib
    import io
    import resource
    import time

    from hybridgran.cli import main

    err = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stderr(err):
        rc = main(argv)
    return {
        "returncode": rc,
        "process_wall_time_s": time.perf_counter() - start,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "stderr_tail": "\n".join(err.getvalue().splitlines()[-20:]),
    }


def depth_resolution(scene, settings, layers, work_dir, timeout_s=3600, spread_repeats=2):
    """One run to rest per layer count in ``layers``; their rows, each against the scene's own count
    (deposit errors, wall time and peak memory ratios) where that count is among them, and whether
    each change is within the spread of that count's run repeated ``spread_repeats`` times from
    perturbed starts (:func:`hybridgran.bench.runs.perturbed`: what round-off alone does)."""
    from hybridgran.config.scene import load_scene

    base = load_scene(scene, settings)

    def run(label, case_settings):
        argv = ["collapse", "--scene", scene, *settings_args({**case_settings, "physics.dimension": 3})]
        argv += ["--out", str(work_dir / label), "--overwrite"]
        probe, why = probe_in_child("collapse_probe", {"argv": argv}, timeout_s, work_dir)
        probe = probe or {"returncode": None if why.startswith("timeout") else 1, "stderr_tail": why}
        rc, wall = probe["returncode"], probe.get("process_wall_time_s", 0.0)
        return collect_result(label, work_dir / label, rc, wall, probe["stderr_tail"]), probe

    # the quasi-3-D kernels loaded (compiled into the cache if need be) before any run is timed
    _, warm_up = run("warm_up", {**settings, **WARM_UP_BED, "sph.t_end_s": 0.01, "physics.settle_time_s": 0.005})
    results, rows = {}, []
    for n in layers:
        results[n], probe = run(f"depth_layers_{n}", {**settings, "sph.depth_layers": n})
        rows.append(_row(n, results[n], probe))
    ref_layers = base.sph["depth_layers"]
    spread = None
    if ref_layers in results:
        reference = results[ref_layers]
        ref_settings = {**settings, "sph.depth_layers": ref_layers}
        repeats = [
            run(f"depth_layers_{ref_layers}_repeat_{seed}", perturbed(ref_settings, seed))[0]
            for seed in range(1, spread_repeats + 1)
        ]
        spread = largest_errors([deposit_errors(rep, reference)[0] for rep in repeats]) if repeats else None
        ref = rows[list(results).index(ref_layers)]
        for row in (r for r in rows if r is not ref):
            errors, reasons = deposit_errors(results[row["depth_layers"]], reference)
            row.update(errors, error_reasons=reasons)
            row["wall_time_over_reference"] = _ratio(row["wall_time_s"], ref["wall_time_s"])
            row["peak_rss_over_reference"] = _ratio(row["peak_rss_bytes"], ref["peak_rss_bytes"])
            row["within_reference_spread"] = _within(errors, spread)
    return {
        "rows": rows,
        "reference_layers": ref_layers,
        "reference_spread": spread,
        "reference_spread_repeats": spread_repeats,
        "reference_spread_disorder": REPEAT_DISORDER,
        "in_plane_spacing_m": base.spacing_m,
        "warm_up_wall_time_s": warm_up.get("process_wall_time_s"),
    }


def _row(layers, result, probe):
    return {
        "depth_layers": layers,
        "status": result.status,
        "reason": result.message,
        "n_particles": result.value("n_particles"),
        "n_steps": result.value("n_steps"),
        "wall_time_s": result.value("wall_time_s"),
        "peak_rss_bytes": probe.get("peak_rss_bytes"),
        "at_rest": result.summary.get("at_rest"),
        "runout_m": result.value("runout_m"),
        "final_height_m": result.value("final_height_m"),
        "angle_of_repose_deg": result.value("angle_of_repose_deg"),
    }


def _within(errors, spread):
    """Whether every measure's change is no larger than the round-off spread (None: not computable)."""
    if not spread or any(errors.get(k) is None or spread.get(k) is None for k in ERROR_KEYS):
        return None
    return all(errors[k] <= spread[k] for k in ERROR_KEYS)


def _ratio(a, b):
    return a / b if a is not None and b else None
