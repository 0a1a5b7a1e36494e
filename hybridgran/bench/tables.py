"""CSV tables of a bench run and the short README table (Markdown)."""

from pathlib import Path

from hybridgran.bench.context import ROW_FIELDS
from hybridgran.bench.runs import ERROR_KEYS
from hybridgran.io.files import atomic_path, write_csv

RUN_EXTRAS = (
    "seed",
    "grain_diameter_m",
    "velocity_mps",
    "tau_over_p",
    "err_tau_over_p_rel",
    "lammps_time_s",
    "python_overhead_rel",
    *(f"err_A{k}_rel" for k in range(1, 7)),
)


def _columns(rows, names):
    return {name: [_cell(r.get(name)) for r in rows] for name in names}


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, (list, tuple, dict)):
        return str(value)
    return value


def write_tables(out_dir, data, stability_rows):
    """Write the CSV tables; returns their file names."""
    out_dir = Path(out_dir)
    written = []

    def put(name, rows, names):
        if rows:
            write_csv(out_dir / name, _columns(rows, names))
            written.append(name)

    put("runs.csv", data["rows"], ROW_FIELDS + RUN_EXTRAS)
    orders = []
    for section, solver in (("sph_convergence", "sph"), ("dem_convergence", "dem")):
        for series, metrics in (data.get(section) or {}).get("observed_order", {}).items():
            for metric, info in metrics.items():
                orders.append({"solver": solver, "series": series, "metric": metric, **info})
    put("convergence_order.csv", orders, ("solver", "series", "metric", "order", "n_points", "reason"))
    tp = [r for size in (data.get("throughput") or {}).get("sizes", []) for r in size.get("rows", [])]
    put(
        "throughput.csv",
        tp,
        (
            "solver",
            "order",
            "threads",
            "n_particles",
            "n_wall_particles",
            "n_steps",
            "pairs_per_step",
            "table_entries_per_step",
            "neighbours_per_particle",
            "wall_time_s",
            "step_time_s",
            "particle_steps_per_s",
            "pair_interactions_per_s",
            "bound_pair_interactions_per_s",
            "bound_particle_steps_per_s",
            "sph_vs_bound",
        ),
    )
    breakdown = []
    for size in (data.get("throughput") or {}).get("sizes", []):
        bd = size.get("step_breakdown") or {}
        n = size["rows"][0]["n_particles"] if size.get("rows") else None
        for name, sec in (bd.get("per_step_s") or {}).items():
            breakdown.append(
                {
                    "n_particles": n,
                    "threads": bd.get("threads"),
                    "part": name,
                    "seconds_per_step": sec,
                    "share": bd["share"][name],
                }
            )
        if bd.get("per_step_s"):
            breakdown.append(
                {
                    "n_particles": n,
                    "threads": bd.get("threads"),
                    "part": "python between the calls",
                    "seconds_per_step": bd["step_time_s"] * bd["python_between_calls_share"],
                    "share": bd["python_between_calls_share"],
                }
            )
    put("step_breakdown.csv", breakdown, ("n_particles", "threads", "part", "seconds_per_step", "share"))
    mem = data.get("memory") or {}
    put(
        "memory_sph.csv",
        mem.get("sph") or [],
        (
            "target_n_particles",
            "n_particles",
            "rss_peak_growth_bytes",
            "rss_bytes_per_particle",
            "tracemalloc_peak_bytes",
            "tracemalloc_bytes_per_particle",
            "solver_array_bytes_per_particle",
            "build_wall_time_s",
            "steps_wall_time_s",
            "meets_target_2kB",
            "reason",
        ),
    )
    put(
        "memory_postprocess.csv",
        (mem.get("postprocess") or {}).get("rows", []),
        (
            "n_frames",
            "n_atoms",
            "dump_bytes",
            "tracemalloc_peak_bytes",
            "rss_peak_growth_bytes",
            "wall_time_s",
            "reason",
        ),
    )
    put(
        "scaling.csv",
        (data.get("scaling") or {}).get("rows", []),
        (
            "dimension",
            "target_n_particles",
            "n_particles",
            "n_wall_particles",
            "threads",
            "n_steps",
            "ns_per_particle_step",
            "mean_ns_per_particle_step",
            "table_builds_in_window",
            "table_build_ns_per_particle",
            "all_awake",
            "bytes_per_particle",
            "table_bytes_per_particle",
            "particle_array_bytes_per_particle",
            "table_capacity",
            "reason",
        ),
    )
    put(
        "depth.csv",
        (data.get("depth") or {}).get("rows", []),
        (
            "depth_layers",
            "status",
            "n_particles",
            "n_steps",
            "wall_time_s",
            "peak_rss_bytes",
            "at_rest",
            "runout_m",
            "final_height_m",
            "angle_of_repose_deg",
            *ERROR_KEYS,
            "wall_time_over_reference",
            "peak_rss_over_reference",
            "reason",
        ),
    )
    put(
        "stability.csv",
        stability_rows,
        (
            "label",
            "axis",
            "dt_factor",
            "spacing_m",
            "aspect_ratio",
            "initial_packing",
            "law_stiffness",
            "long_run",
            "disorder",
            "status",
            "reason",
            "wall_time_s",
            "n_particles",
            "n_steps",
            "runout_m",
            "at_rest",
        ),
    )
    put(
        "skips.csv",
        (data.get("skips") or {}).get("rows", []),
        (
            "skip",
            "solver",
            "measured",
            "speedup",
            "err_runout_rel",
            "err_height_rel",
            "err_angle_deg",
            "err_profile_l2",
            "changes_answer",
            "wall_time_with_skip_s",
            "wall_time_without_skip_s",
            "timed_repeats",
            "repeats_identical",
            "reason",
        ),
    )
    return written


def _fmt(value, spec=".3g", unit=""):
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:{spec}}{unit}"


def readme_table(data):
    """The README table (Markdown) of a bench run's bench.json dict."""
    suite = data["suite"]
    meta = data["metadata"]["machine"]
    lines = [
        f"Benchmark (`hybridgran bench --suite {suite}`), {meta.get('cpu_count')} x "
        f"{meta.get('cpu_model') or 'unknown CPU'}, {data['metadata']['date']}"
        + (f", load average at start {meta['load_average'][0]:.2f}" if meta.get("load_average") else "")
        + ".",
        "",
        "| quantity | value | target |",
        "| --- | --- | --- |",
    ]
    rows = data["rows"]
    for solver, what in (("sph", "SPH"), ("dem", "DEM (LAMMPS)")):
        default = [r for r in rows if r["solver"] == solver and r["is_default"]]
        if default:
            r = default[0]
            lines.append(
                f"| {what} default ({_fmt(r['resolution'] * 1e3, '.3g', ' mm')}, dt factor "
                f"{_fmt(r['dt_factor'], 'g')}): wall time, particles | {_fmt(r['wall_time_s'], '.1f', ' s')}, "
                f"{_fmt(r['n_particles'], '.0f')} | |"
            )
            lines.append(
                f"| {what} default vs finest run: runout, height, angle, profile L2 | "
                f"{_fmt(r['err_runout_rel'], '.1%')}, {_fmt(r['err_height_rel'], '.1%')}, "
                f"{_fmt(r['err_angle_deg'], '.1f', '°')}, {_fmt(r['err_profile_l2'], '.3f')} | |"
            )
            if solver == "sph" and r.get("err_profile_l2_dem") is not None:
                lines.append(
                    f"| SPH default vs DEM: runout, height, angle, profile L2 | "
                    f"{_fmt(r['err_runout_rel_dem'], '.1%')}, {_fmt(r['err_height_rel_dem'], '.1%')}, "
                    f"{_fmt(r['err_angle_deg_dem'], '.1f', '°')}, {_fmt(r['err_profile_l2_dem'], '.3f')} | |"
                )
    refs = (data.get("shear_convergence") or {}).get("references") or {}
    for r in rows:
        if r["solver"] == "shearcell" and not r["is_reference"] and r["status"] == "ok":
            study = r["study"].replace("shear cell ", "")
            lines.append(
                f"| shear cell, {study}: {r['label']} against {refs.get(study, 'the reference')}: change in "
                f"tau/P, A1, A4 (wall time) | {_fmt(r.get('err_tau_over_p_rel'), '.1%')}, "
                f"{_fmt(r.get('err_A1_rel'), '.1%')}, {_fmt(r.get('err_A4_rel'), '.1%')} "
                f"({_fmt(r['wall_time_s'], '.0f', ' s')}) | |"
            )
    sc = data.get("sph_convergence") or {}
    spread = sc.get("reference_spread")
    if spread:
        lines.append(
            f"| SPH finest run repeated {sc['reference_repeats']}x from starts perturbed by "
            f"{sc['reference_repeat_disorder']:g} spacings: largest change in runout, height, angle, "
            f"profile L2 (errors below it are round-off chaos) | "
            f"{_fmt(spread['err_runout_rel'], '.1%')}, {_fmt(spread['err_height_rel'], '.1%')}, "
            f"{_fmt(spread['err_angle_deg'], '.1f', '°')}, {_fmt(spread['err_profile_l2'], '.3f')} | |"
        )
    orders = sc.get("observed_order", {})
    for series, metrics in orders.items():
        p = metrics.get("err_profile_l2", {}).get("order")
        lines.append(f"| SPH observed order (profile L2, {series}) | {_fmt(p, '.2f')} | |")
    tp = data.get("throughput") or {}
    for size in tp.get("sizes", []):
        for r in size.get("rows", []):
            if r["order"] == "cell-sorted":
                lines.append(
                    f"| SPH throughput, {r['n_particles']} particles, {r['threads']} thread(s): "
                    f"particle-steps/s, pair interactions/s | {_fmt(r['particle_steps_per_s'], '.3g')}, "
                    f"{_fmt(r['pair_interactions_per_s'], '.3g')} | |"
                )
                lines.append(
                    f"| sph_vs_bound ({r['n_particles']} particles, {r['threads']} thread(s)) | "
                    f"{_fmt(r['sph_vs_bound'], '.2f')} | >= 0.5 |"
                )
    for size in tp.get("sizes", []):
        share = (size.get("step_breakdown") or {}).get("share") or {}
        if share:
            top = sorted(share.items(), key=lambda kv: -kv[1])[:3]
            lines.append(
                f"| SPH step time by kernel ({size['rows'][0]['n_particles']} particles) | "
                + ", ".join(f"{k.split('.')[-1]} {v:.0%}" for k, v in top)
                + " | |"
            )
        bd = size.get("step_breakdown") or {}
        if bd.get("pair_loops_vs_bound_per_entry") is not None:
            loops = " + ".join(f"{v:.2f}" for v in bd["pair_loop_ns_per_entry"].values())
            lines.append(
                f"| the two pair loops per table entry over the bound ({size['rows'][0]['n_particles']} particles, "
                f"{bd['threads']} thread(s); ns per entry; sph_vs_bound of the loops alone) | "
                f"{bd['pair_loops_vs_bound_per_entry']:.2f} x ({loops} against {bd['bound_ns_per_entry']:.2f}; "
                f"{bd['pair_loops_cap_sph_vs_bound']:.2f}) | <= {bd['pair_loops_vs_bound_per_entry_target']:g} x |"
            )
    peer = tp.get("peer") or {}
    if peer.get("status") == "ok":
        lines.append(
            f"| PySPH {peer.get('version')} 2-D dam break, {peer.get('n_particles')} particles, 1 thread: "
            f"particle-steps/s, pair interactions/s | {_fmt(peer.get('particle_steps_per_s'), '.3g')}, "
            f"{_fmt(peer.get('pair_interactions_per_s'), '.3g')} | |"
        )
        lines.append(
            f"| ours / PySPH {peer.get('version')} pair interactions/s (1 thread) | "
            f"{_fmt(tp.get('ours_over_pysph'), '.2f')} | >= 1.5 |"
        )
    else:
        lines.append(f"| ours / PySPH pair interactions/s | n/a: {peer.get('reason', 'not run')} | >= 1.5 |")
    mem = data.get("memory") or {}
    for key, form in (("sph", "2-D"), ("sph_3d", "quasi-3-D")):
        for r in mem.get(key) or []:
            lines.append(_memory_row(r, form))
    pp = mem.get("postprocess") or {}
    if pp.get("rows"):
        frames = [r["n_frames"] for r in pp["rows"]]
        lines.append(
            f"| post-processor peak memory, {frames[-1]} frames / {frames[0]} frames | "
            f"{_fmt(pp.get('peak_ratio_many_over_few'), '.2f')} | ~1 (independent of frames) |"
        )
    lines += _scaling_rows(data.get("scaling") or {}) + _depth_rows(data.get("depth") or {})
    oh = data.get("dem_overhead") or {}
    if oh.get("overhead_rel") is not None:
        extra = "".join(
            f", {label} {_fmt(oh.get(key), '.1%')}"
            for label, key in (("in-run", "in_run_overhead_rel"), ("CPU", "cpu_overhead_rel"))
            if oh.get(key) is not None
        )
        size = (
            f"{oh.get('n_particles')} grains"
            + (f", median of {oh['repeats']} alternating pairs" if oh.get("repeats", 1) > 1 else "")
            + (
                ""
                if oh.get("representative", True)
                else ", tiny bed: start-up dominates; the full suite's is the real size"
            )
        )
        lines.append(
            f"| DEM overhead of hybridgran crosscheck over bare `lmp -in` ({size}) | "
            f"{_fmt(oh['overhead_rel'], '.1%')} ({_fmt(oh.get('overhead_s'), '.1f', ' s')} of "
            f"{_fmt(oh.get('bare_lmp_wall_time_s'), '.0f', ' s')}{extra}) | <= 5 % |"
        )
    sm = data.get("shared_machine") or {}
    if sm.get("ratio") is not None:
        lines.append(
            f"| SPH collapse beside one CPU-bound process / alone ({sm['n_particles']:.0f} particles, "
            f"{sm['threads']} threads, median of {sm['repeats']} alternating pairs) | {_fmt(sm['ratio'], '.2f', ' x')} "
            f"({_fmt(sm['wall_beside_s'], '.1f', ' s')} / {_fmt(sm['wall_alone_s'], '.1f', ' s')}) | "
            f"<= {sm['ratio_target']:g} x |"
        )
    st = data.get("stability") or {}
    if st.get("counts"):
        c = st["counts"]
        lines.append(
            f"| stability sweep: stable / unstable-diagnosed / crashed of {st['n_cases']} | "
            f"{c['stable']} / {c['unstable-diagnosed']} / {c['crashed']} | 0 crashed |"
        )
        margin = st.get("margin")
        lines.append(
            f"| stability margin of the default dt factor {st['default_dt_factor']:g} | "
            + (
                ("≥ " if st.get("margin_censored") else "") + _fmt(margin, ".2g", " x")
                if margin
                else f"n/a ({st.get('margin_reason')})"
            )
            + " | > 1 |"
        )
    sk = data.get("skips") or {}
    base = sk.get("baseline_spread") or {}
    if base.get("spread"):
        sp = base["spread"]
        lines.append(
            f"| SPH skips' baseline repeated {base['repeats']}x from starts perturbed by "
            f"{base['disorder_spacings']:g} spacings: largest change in runout, height, angle, profile L2 | "
            f"{_fmt(sp['err_runout_rel'], '.1%')}, {_fmt(sp['err_height_rel'], '.1%')}, "
            f"{_fmt(sp['err_angle_deg'], '.1f', '°')}, {_fmt(sp['err_profile_l2'], '.3f')} | |"
        )
    for r in sk.get("rows", []):
        if r.get("measured"):
            spread = " (within the round-off spread)" if r.get("within_reference_spread") else ""
            runs = r.get("timed_repeats")  # None: timed inside one process (the wall loops)
            how = [] if sk.get("representative", True) or not runs else ["miniature bed: start-up dominates"]
            how += [f"fastest of {runs} runs each"] if (runs or 1) > 1 else []
            how = f" ({'; '.join(how)})" if how else ""
            lines.append(
                f"| skip {r['skip']}{how}: speedup, changes the answer | {_fmt(r['speedup'], '.2f', ' x')}, "
                f"{_fmt(r['changes_answer'])}{spread} | no change beyond tolerance |"
            )
    lines += [
        "",
        f"Regenerate: `hybridgran bench --suite {suite} --out DIR` (full tables in DIR/bench.json and DIR/*.csv).",
    ]
    return "\n".join(lines) + "\n"


def _memory_row(r, form):
    arrays = r.get("solver_array_bytes_per_particle")
    return (
        f"| SPH peak memory per particle ({form}) at {r['target_n_particles']:.0e} particles | "
        f"{_fmt(r.get('rss_bytes_per_particle'), '.0f', ' B')}"
        + (f" (solver arrays {arrays:.0f} B)" if arrays else "")
        + (f" ({r['reason']})" if r.get("reason") else "")
        + " | <= 2 kB |"
    )


def _scaling_rows(section):
    """Per dimension: ns per particle-step and peak bytes per particle at each size, with the targets."""
    lines = []
    for t in section.get("targets") or []:
        rows = [r for r in section["rows"] if r["dimension"] == t["dimension"]]
        form = "2-D" if t["dimension"] == 2 else "quasi-3-D"
        sizes = " / ".join(f"{r['target_n_particles']:.0e}" for r in rows)
        cost = " / ".join(_fmt(r["ns_per_particle_step"], ".0f") for r in rows)
        mem = " / ".join(_fmt(r["bytes_per_particle"], ".0f") for r in rows)
        lines += [
            f"| SPH cost against size ({form}, collapsing bed, {rows[0].get('threads') or '?'} thread(s)): ns per "
            f"particle-step at {sizes} particles; largest over smallest | {cost}; "
            f"{_fmt(t['cost_ratio_largest_over_smallest'], '.2f', ' x')} | <= {t['cost_ratio_target']:g} x |",
            f"| SPH peak memory per particle against size ({form}) at {sizes} particles | {mem} B "
            f"| <= {t['bytes_per_particle_target']:,} B |",
        ]
    return lines


def _depth_rows(section):
    """Each layer count against the reference count: cost, memory and the deposit's change."""
    lines = []
    ref = section.get("reference_layers")
    for r in section.get("rows") or []:
        if r["status"] != "ok":
            lines.append(f"| paper bed to rest, {r['depth_layers']} layers | n/a: {r['status']}: {r['reason']} | |")
        if r["depth_layers"] == ref or r["status"] != "ok":
            continue
        lines.append(
            f"| paper bed to rest, {r['depth_layers']} layers across the channel against {ref} "
            f"({_fmt(r['n_particles'], '.0f')} particles): wall time, peak memory; change in runout, "
            f"height, angle, profile L2 | {_fmt(r.get('wall_time_over_reference'), '.2f', ' x')}, "
            f"{_fmt(r.get('peak_rss_over_reference'), '.2f', ' x')}; {_fmt(r.get('err_runout_rel'), '.1%')}, "
            f"{_fmt(r.get('err_height_rel'), '.1%')}, {_fmt(r.get('err_angle_deg'), '.1f', '°')}, "
            f"{_fmt(r.get('err_profile_l2'), '.3f')}"
            + (" (within the round-off spread)" if r.get("within_reference_spread") else "")
            + " | |"
        )
    spread = section.get("reference_spread")
    if spread and all(spread.get(k) is not None for k in ERROR_KEYS):
        lines.append(
            f"| paper bed to rest, {ref} layers, repeated {section['reference_spread_repeats']}x from perturbed "
            f"starts: largest change in runout, height, angle, profile L2 | {_fmt(spread['err_runout_rel'], '.1%')}, "
            f"{_fmt(spread['err_height_rel'], '.1%')}, {_fmt(spread['err_angle_deg'], '.1f', '°')}, "
            f"{_fmt(spread['err_profile_l2'], '.3f')} | |"
        )
    return lines


def write_readme_table(path, data):
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(readme_table(data))
    return path
