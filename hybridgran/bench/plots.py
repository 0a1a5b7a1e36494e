"""Figures of a bench run: Pareto (error vs wall time per solver, defaults marked), self-convergence
with the observed order, throughput against the bound and the peer, and the stability map."""

from pathlib import Path

import numpy as np

from hybridgran.bench.runs import ERROR_KEYS, REPEAT_STUDY
from hybridgran.io.figures import pyplot, save_png

LABELS = {
    "err_runout_rel": "runout (rel.)",
    "err_height_rel": "final height (rel.)",
    "err_angle_deg": "angle of repose (deg)",
    "err_profile_l2": "profile L2 / H0",
}
CLASS_STYLE = {"stable": ("o", "tab:green"), "unstable-diagnosed": ("s", "tab:orange"), "crashed": ("X", "tab:red")}


def _save(fig, path):
    return save_png(fig, path).name


def _positive(v):
    return v is not None and np.isfinite(v) and v > 0


def _spread_line(ax, spread, key):
    """The reference's round-off spread as a shaded floor: errors below it are not resolved."""
    value = (spread or {}).get(key)
    if _positive(value):
        ax.axhspan(
            ax.get_ylim()[0] if ax.get_yscale() == "log" else 0.0,
            value,
            color="0.85",
            zorder=0,
            label="spread of the reference (perturbed starts)",
        )


def pareto(rows, solver, path, keys=ERROR_KEYS, spread=None):
    """Each error measure against wall time, one marker per dt factor, the default starred, the Pareto
    front drawn, the reference's round-off spread shaded; the reference run (error 0) is listed in
    the title."""
    plt = pyplot()
    rows = [r for r in rows if r["solver"] == solver and r["wall_time_s"] and r["study"] != REPEAT_STUDY]
    keys = [k for k in keys if any(_positive(r.get(k)) for r in rows)]
    if not keys:
        return None
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), squeeze=False)
    ref = [r["label"] for r in rows if r["is_reference"]]
    for ax, key in zip(axes[0], keys):
        pts = [(r["wall_time_s"], r[key], r) for r in rows if _positive(r.get(key))]
        for dt in sorted({r["dt_factor"] for _, _, r in pts}):
            sel = [(t, e) for t, e, r in pts if r["dt_factor"] == dt]
            ax.plot(*zip(*sel), "o", label=f"dt factor {dt:g}")
        for t, e, r in pts:
            ax.annotate(
                f"{r['resolution'] * 1e3:.3g}" if r["resolution"] < 1 else f"{r['resolution']:g}",
                (t, e),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
        default = [(t, e) for t, e, r in pts if r["is_default"]]
        if default:
            ax.plot(*zip(*default), "*", ms=16, mfc="none", mec="k", label="default")
        front, best = [], np.inf
        for t, e, _ in sorted(pts, key=lambda p: p[0]):
            if e < best:
                front.append((t, e))
                best = e
        if len(front) > 1:
            ax.plot(*zip(*front), "k--", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _spread_line(ax, spread, key)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(f"error: {LABELS[key]}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(
        f"{solver}: error vs wall time (labels: resolution{' mm' if solver != 'shearcell' else ''}; "
        f"reference {', '.join(ref) or 'n/a'})",
        fontsize=9,
    )
    fig.tight_layout()
    return _save(fig, path)


def convergence(rows, orders, solver, path, spread=None):
    """Error against resolution (log-log) per measure with the observed order in the legend and the
    reference's round-off spread shaded."""
    plt = pyplot()
    rows = [r for r in rows if r["solver"] == solver and not r["is_reference"] and r["study"] != REPEAT_STUDY]
    keys = [k for k in ERROR_KEYS if any(_positive(r.get(k)) for r in rows)]
    if not keys:
        return None
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), squeeze=False)
    for ax, key in zip(axes[0], keys):
        for dt in sorted({r["dt_factor"] for r in rows}):
            sel = sorted((r["resolution"], r[key]) for r in rows if r["dt_factor"] == dt and _positive(r.get(key)))
            if not sel:
                continue
            p = orders.get(f"dt_factor={dt:g}", {}).get(key, {}).get("order")
            x, y = np.array(sel).T
            ax.plot(x * 1e3, y, "o-", label=f"dt factor {dt:g}: order {p:.2f}" if p is not None else f"dt {dt:g}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _spread_line(ax, spread, key)
        ax.set_xlabel("resolution (mm)")
        ax.set_ylabel(f"error vs finest: {LABELS[key]}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{solver} self-convergence (errors against the finest run)", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def throughput(tp, path):
    """Pair interactions/s of the SPH step, of the bare bound and of the peer."""
    plt = pyplot()
    bars = []
    for size in tp.get("sizes", []):
        for r in size.get("rows", []):
            tag = f"{r['n_particles']} p, {r['threads']} thr, {r['order']}"
            bars.append((f"SPH {tag}", r["pair_interactions_per_s"], "tab:blue"))
            bars.append((f"bound {tag}", r["bound_pair_interactions_per_s"], "tab:gray"))
    peer = tp.get("peer") or {}
    if peer.get("status") == "ok":
        bars.append(
            (
                f"PySPH {peer.get('version')} {peer['n_particles']} p, 1 thr",
                peer["pair_interactions_per_s"],
                "tab:purple",
            )
        )
    if not bars:
        return None
    fig, ax = plt.subplots(figsize=(7.5, 0.35 * len(bars) + 1.5))
    names, values, colours = zip(*bars)
    ax.barh(range(len(bars)), values, color=colours)
    ax.set_yticks(range(len(bars)), names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("pair interactions per second")
    note = "" if peer.get("status") == "ok" else f"  [{peer.get('reason', 'peer not run')}]"
    ax.set_title("SPH step vs bare density-summation bound" + note, fontsize=8)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def stability_map(rows, default_dt, path):
    """One panel per swept axis: dt factor (x) against the axis' parameter (y), marker per class."""
    plt = pyplot()
    if not rows:
        return None
    axes_spec = {
        "dt x spacing": ("spacing_m", "spacing (mm)", 1e3),
        "dt x aspect ratio": ("aspect_ratio", "a = H0/L0", 1),
        "dt x initial packing": ("initial_packing", "initial packing", 1),
        "dt x law stiffness": ("law_stiffness", "law stiffness factor (A1..A3)", 1),
        "dt x long run": ("long_run", "long run (10 t_c)", 1),
        "dt x disordered start": ("disorder", "initial disorder (spacings)", 1),
    }
    present = [a for a in axes_spec if any(r["axis"] == a for r in rows)]
    fig, axes = plt.subplots(1, len(present), figsize=(3.6 * len(present), 3.4), squeeze=False)
    for ax, name in zip(axes[0], present):
        key, label, scale = axes_spec[name]
        for cls, (marker, colour) in CLASS_STYLE.items():
            sel = [(r["dt_factor"], float(r[key]) * scale) for r in rows if r["axis"] == name and r["status"] == cls]
            if sel:
                ax.scatter(*zip(*sel), marker=marker, color=colour, label=cls, s=40)
        ax.axvline(default_dt, color="k", ls=":", lw=1, label=f"default {default_dt:g}")
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter, NullLocator

        ticks = sorted({r["dt_factor"] for r in rows})
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.set_xlabel("time-step safety factor")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("SPH stability map", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def write_figures(out_dir, data, stability_rows):
    """All figures for which there is data; returns their file names."""
    out_dir = Path(out_dir)
    made = []
    rows = data["rows"]
    for solver in ("sph", "dem", "shearcell"):
        keys = ERROR_KEYS if solver != "shearcell" else ("err_tau_over_p_rel", "err_A1_rel", "err_A3_rel", "err_A4_rel")
        if solver == "shearcell":
            LABELS.update(
                {
                    "err_tau_over_p_rel": "tau/P (rel.)",
                    "err_A1_rel": "A1 (rel.)",
                    "err_A3_rel": "A3 (rel.)",
                    "err_A4_rel": "A4 (rel.)",
                }
            )
        spread = (data.get("sph_convergence") or {}).get("reference_spread") if solver == "sph" else None
        made.append(pareto(rows, solver, out_dir / f"pareto_{solver}.png", keys, spread))
    for section, solver in (("sph_convergence", "sph"), ("dem_convergence", "dem")):
        record = data.get(section) or {}
        made.append(
            convergence(
                rows,
                record.get("observed_order", {}),
                solver,
                out_dir / f"convergence_{solver}.png",
                record.get("reference_spread"),
            )
        )
    made.append(throughput(data.get("throughput") or {}, out_dir / "throughput.png"))
    st = data.get("stability") or {}
    made.append(stability_map(stability_rows, st.get("default_dt_factor", 0.3), out_dir / "stability_map.png"))
    return [m for m in made if m]
