"""The channel's depth resolved: the scene run to rest with several particle layers across the
channel (``sph.depth_layers``, quasi-3-D) at the scene's in-plane spacing, so that the depth
resolution is the only change: each run's wall time, peak memory and deposit, and the deposit's
change against the scene's own layer count (the paper bed's 3).

Each run is ``hybridgran collapse`` called in a process of its own (:func:`collapse_probe`), whose
peak resident memory (``ru_maxrss``: the interpreter, Numba and the run) is the run's.
"""

from hybridgran.bench.memory import probe_in_child
from hybridgran.bench.runs import collect_result, deposit_errors, settings_args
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


def depth_resolution(scene, settings, layers, work_dir, timeout_s=3600):
    """One run to rest per layer count in ``layers``; their rows, each against the scene's own count
    (deposit errors, wall time and peak memory ratios) where that count is among them."""
    from hybridgran.config.scene import load_scene

    base = load_scene(scene, settings)
    rows, results = [], {}

    def collapse(label, case_settings):
        argv = ["collapse", "--scene", scene, *settings_args({**case_settings, "physics.dimension": 3})]
        argv += ["--out", str(work_dir / label), "--overwrite"]
        return probe_in_child("collapse_probe", {"argv": argv}, timeout_s, work_dir)

    # the quasi-3-D kernels loaded (compiled into the cache if need be) before any run is timed
    warm_up, _ = collapse("warm_up", {**settings, **WARM_UP_BED, "sph.t_end_s": 0.01, "physics.settle_time_s": 0.005})
    for n in layers:
        out_dir = work_dir / f"depth_layers_{n}"
        probe, why = collapse(out_dir.name, {**settings, "sph.depth_layers": n})
        probe = probe or {"returncode": None if why.startswith("timeout") else 1, "stderr_tail": why}
        results[n] = result = collect_result(
            f"depth_layers_{n}",
            out_dir,
            probe["returncode"],
            probe.get("process_wall_time_s", 0.0),
            probe["stderr_tail"],
        )
        rows.append(
            {
                "depth_layers": n,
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
        )
    ref_layers = base.sph["depth_layers"]
    ref = next((r for r in rows if r["depth_layers"] == ref_layers), None)
    for row in rows:
        if ref is not None and row is not ref:
            errors, reasons = deposit_errors(results[row["depth_layers"]], results[ref_layers])
            row.update(errors, error_reasons=reasons)
            row["wall_time_over_reference"] = _ratio(row["wall_time_s"], ref["wall_time_s"])
            row["peak_rss_over_reference"] = _ratio(row["peak_rss_bytes"], ref["peak_rss_bytes"])
    return {
        "rows": rows,
        "reference_layers": ref_layers,
        "in_plane_spacing_m": base.spacing_m,
        "warm_up_wall_time_s": (warm_up or {}).get("process_wall_time_s"),
    }


def _ratio(a, b):
    return a / b if a is not None and b else None
