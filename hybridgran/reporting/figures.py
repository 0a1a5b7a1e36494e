"""The report's figures: the runs' free-surface profiles at common times, and the runs against the
published runout and final-height scalings."""

import numpy as np

from hybridgran.column.experiments import (
    LAJEUNESSE_2005_RUNOUT,
    LUBE_2005_FINAL_HEIGHT,
    LUBE_2005_RUNOUT,
)
from hybridgran.io.figures import pyplot, save_png

# ---------------------------------------------------------------- figures


def plot_profiles(runs, panels, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), sharey=True, squeeze=False)
    ref = runs[0]
    for ax, (title, times) in zip(axes[0], panels):
        ax.plot(
            [0, ref.L0_m * 1e3, ref.L0_m * 1e3],
            [ref.H0_m * 1e3, ref.H0_m * 1e3, 0],
            ":",
            color="0.5",
            label=f"initial column ({ref.label})",
        )
        for k, (run, t) in enumerate(zip(runs, times)):
            x, h = run.profiles[t]
            ax.plot(x * 1e3, h * 1e3, "-", color=f"C{k}", label=f"{run.label} (t = {t:.3g} s)")
        ax.set_title(title)
        ax.set_xlabel("x from wall / centre line (mm)")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("free-surface height h (mm)")
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.14, top=0.92, wspace=0.06)  # tight_layout is slow
    return save_png(fig, path)


def plot_scalings(runs, comparisons, path):
    plt = pyplot()
    a_runs = [c["aspect_ratio"] for c in comparisons]
    a = np.geomspace(min(0.2, 0.5 * min(a_runs)), max(5.0, 2.0 * max(a_runs)), 400)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, law, style in (
        (ax1, LUBE_2005_RUNOUT, "-"),
        (ax1, LAJEUNESSE_2005_RUNOUT, "--"),
        (ax2, LUBE_2005_FINAL_HEIGHT, "-"),
    ):
        label = law.short + ("" if law.confirmed else " (unconfirmed)")
        for k, branch in enumerate((a < law.a_break, a >= law.a_break)):  # the fits jump at a_break
            ax.plot(
                a[branch],
                law(a[branch]),
                style,
                color="k" if law.confirmed else "0.45",
                label=label if k == 0 else None,
            )
    for k, c in enumerate(comparisons):
        marker = "s" if c["two_sided"] else "o"
        ax1.plot(c["aspect_ratio"], c["runout_norm"], marker, color=f"C{k}", label=c["label"])
        ax2.plot(c["aspect_ratio"], c["final_height_norm"], marker, color=f"C{k}", label=c["label"])
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for ax, ylabel in ((ax1, "(L∞ − L0)/L0"), (ax2, "H∞/L0")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("a = H0/L0")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax1.set_title("runout")
    ax2.set_title("final height")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.13, top=0.92, wspace=0.25)
    return save_png(fig, path)
