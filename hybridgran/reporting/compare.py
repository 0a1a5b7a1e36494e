"""What the report compares: the L2 difference of two free-surface profiles, the profile panels common
to all runs, each run against the published experiments, and the warnings a reader needs."""

import math

import numpy as np

from hybridgran.column.deposit import RUNOUT_HEIGHT_FRACTION
from hybridgran.column.experiments import (
    PAPER_ANGLE_OF_REPOSE_DEG,
    final_height_scaling,
    runout_scaling,
)
from hybridgran.io.runfolder import is_png

N_PROFILE_TIMES = 4  # panels in the profile figure, the final profile included


# ---------------------------------------------------------------- the profile difference


def profile_difference(x_a, h_a, x_b, h_b, h0):
    """Relative L2 difference of two free-surface profiles over the deposit, normalised by H0.

        err = sqrt( mean_{x in G} (h_a(x) − h_b(x))² ) / H0

    G is the union of both profiles' x points, limited to the deposit: from the smallest x to the
    end of the longer contiguous deposit, i.e. the last point before a profile first falls below
    2 % of H0 scanning outward (the runout rule of ``hybridgran.column.deposit``; grains scattered beyond
    the front do not widen G). Each profile is linearly interpolated onto G; beyond its last point
    h = 0 (no material), before its first point h is held at its first value.

    x_a, h_a: (Ma,); x_b, h_b: (Mb,) in m (x from the wall or centre line). h0: initial column
    height, m. Returns err (dimensionless). A constant offset δ gives δ/H0.
    """
    h0 = float(h0)
    if not (h0 > 0 and math.isfinite(h0)):
        raise ValueError(f"h0 must be finite and > 0, got {h0}")
    xa, ha = _sorted_profile(x_a, h_a, "a")
    xb, hb = _sorted_profile(x_b, h_b, "b")
    x_end = max(_deposit_end(xa, ha, h0), _deposit_end(xb, hb, h0))
    grid = np.union1d(xa, xb)
    grid = grid[grid <= x_end]
    if grid.size == 0:
        grid = np.union1d(xa, xb)
    da = np.interp(grid, xa, ha, right=0.0)
    db = np.interp(grid, xb, hb, right=0.0)
    return float(np.sqrt(np.mean((da - db) ** 2)) / h0)


def _sorted_profile(x, h, name):
    x = np.asarray(x, dtype=float).ravel()
    h = np.asarray(h, dtype=float).ravel()
    if x.size == 0 or x.size != h.size:
        raise ValueError(f"profile {name}: x and h must be non-empty and of equal length (got {x.size} and {h.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h))):
        raise ValueError(f"profile {name}: x and h must be finite")
    order = np.argsort(x, kind="stable")
    return x[order], h[order]


def _deposit_end(x, h, h0):
    """x of the last point of the contiguous deposit: the point before the first one (scanning
    outward) with h < 2 % of H0; the last x if there is none, the first x if the first is low."""
    low = np.nonzero(h < RUNOUT_HEIGHT_FRACTION * h0)[0]
    if low.size == 0:
        return float(x[-1])
    return float(x[max(int(low[0]) - 1, 0)])


# ---------------------------------------------------------------- analysis


def common_profile_times(runs, n_times=N_PROFILE_TIMES):
    """Profile panels: up to ``n_times - 1`` target times common to all runs plus the final profile.

    Targets are spread over the first run's output times inside the span every run covers; each run
    then shows its nearest output time. Returns a list of (title, [actual time per run]).
    """
    lo = max(float(r.times[0]) for r in runs)
    hi = min(float(r.times[-1]) for r in runs)
    candidates = [t for t in runs[0].times if lo <= t <= hi]
    panels = []
    if candidates and n_times > 1:
        n = min(n_times - 1, len(candidates))
        picks = sorted(set(np.round(np.linspace(0, len(candidates) - 1, n)).astype(int)))
        for i in picks:
            target = float(candidates[i])
            actual = [float(r.times[np.argmin(np.abs(r.times - target))]) for r in runs]
            panels.append((f"t ≈ {target:.3g} s", actual))
    panels.append(("final profile", [float(r.times[-1]) for r in runs]))
    return panels


def pairwise_differences(runs):
    """err for every pair (i < j) of final profiles, normalised by H0 of run i (the reference)."""
    out = []
    for i, a in enumerate(runs):
        for j in range(i + 1, len(runs)):
            b = runs[j]
            (xa, ha), (xb, hb) = a.final_profile, b.final_profile
            out.append(
                {
                    "reference": a.label,
                    "other": b.label,
                    "H0_m": a.H0_m,
                    "error": profile_difference(xa, ha, xb, hb, a.H0_m),
                }
            )
    return out


def experiment_comparison(run):
    """a, measured (L∞−L0)/L0 and H∞/L0, and the Lube et al. (2005) fits at the run's a."""
    a = run.aspect_ratio
    runout_fit, _ = runout_scaling(a)
    height_fit, _ = final_height_scaling(a)
    runout = run.measure("runout_m")
    height = run.measure("final_height_m")
    return {
        "label": run.label,
        "two_sided": run.two_sided,
        "L0_m": run.L0_m,
        "H0_m": run.H0_m,
        "aspect_ratio": a,
        "runout_norm": (runout - run.L0_m) / run.L0_m,
        "runout_norm_lube2005": runout_fit,
        "runout_norm_lajeunesse2005": runout_scaling(a, "lajeunesse2005")[0],
        "final_height_norm": height / run.L0_m,
        "final_height_norm_lube2005": height_fit,
        "angle_of_repose_deg": run.measure("angle_of_repose_deg"),
        "angle_minus_paper_deg": run.measure("angle_of_repose_deg") - PAPER_ANGLE_OF_REPOSE_DEG,
    }


def report_warnings(runs):
    warnings = []
    sides = {r.two_sided for r in runs}
    if len(sides) > 1:
        names = ", ".join(f"{r.label} ({'two' if r.two_sided else 'one'}-sided)" for r in runs)
        warnings.append(
            "One-sided and two-sided runs are mixed: x is measured from the wall in one and "
            f"from the centre line in the other, so their profiles are not the same deposit "
            f"({names}). The profile differences between them are not a like-for-like "
            "comparison."
        )
    for r in runs:
        if r.sidedness_assumed:
            warnings.append(
                f"{r.label}: the summary does not say one- or two-sided (scene {r.summary['scene']!r}); "
                "assumed one-sided."
            )
        geometry = r.summary.get("geometry")
        if isinstance(geometry, dict) and geometry.get("kind") == "static":
            warnings.append(f"{r.label}: no wall was removed (a static bed), not a collapse.")
        a_written = r.summary.get("aspect_ratio")
        if isinstance(a_written, (int, float)) and not math.isclose(a_written, r.aspect_ratio, rel_tol=1e-3):
            warnings.append(
                f"{r.label}: summary aspect_ratio = {a_written:g} but initial_height_m / "
                f"initial_width_m = {r.aspect_ratio:g}; initial_width_m must be L0 (the half-width "
                "for a two-sided collapse)."
            )
        if not r.summary["at_rest"]:
            warnings.append(
                f"{r.label}: not at rest at t_end = {r.summary['t_end_s']:g} s; its final "
                "profile and deposit measures are those of a moving deposit."
            )
        if not r.packing_maps:
            warnings.append(f"{r.label}: no packing-fraction PNG (file name containing 'packing') in {r.path}.")
        for p in r.packing_maps:
            if not is_png(p):
                warnings.append(f"{p}: not a PNG file; left out of the packing maps.")
        for name in ("runout_m", "final_height_m", "angle_of_repose_deg"):
            if r.summary[name] is None:
                warnings.append(f"{r.label}: {name} is null (no value measured).")
    h0 = [r.H0_m for r in runs]
    if max(h0) > 1.05 * min(h0):
        warnings.append(
            "Initial column heights differ by more than 5 % "
            f"({', '.join(f'{r.label}: {1e3 * r.H0_m:.1f} mm' for r in runs)}); "
            "compare the normalised numbers."
        )
    return warnings


# ---------------------------------------------------------------- where the engines disagree

# Run-to-run spread of one engine: the range of its deposit measures over starts that differ only by
# round-off or the seed. SPH: the quick bench's finest run repeated from starts perturbed by 1e-3
# spacings (docs/measurements.md, "Benchmark, quick suite": runout 9.7 %, angle 2.6 deg); DEM: LAMMPS
# seeds 11 and 12 on the quick bed (tests/test_crosscheck.py: ~3 mm = 0.08 L0 runout, ~1 deg).
RUN_TO_RUN_SPREAD = {
    "sph": {"runout_norm": ("relative", 0.097), "angle_of_repose_deg": ("absolute", 2.6)},
    "dem": {"runout_norm": ("absolute", 0.08), "angle_of_repose_deg": ("absolute", 1.0)},
}
COMPARED = (("angle_of_repose_deg", "angle of repose", "°"), ("runout_norm", "(L∞ − L0)/L0", ""))


def _spread(run, comparison, quantity):
    """One engine's run-to-run range of ``quantity`` for ``run`` (in the quantity's own units)."""
    kind, value = RUN_TO_RUN_SPREAD["sph" if run.engine == "sph" else "dem"][quantity]
    if kind == "absolute":
        return value
    return value * run.measure("runout_m") / run.L0_m  # a fraction of L∞, as (L∞ − L0)/L0


def engine_disagreements(runs, comparisons):
    """For each pair of runs of different engines on the same side count: each quantity of
    :data:`COMPARED`, its difference and whether it is beyond the runs' spread, (r_a + r_b) / 2 with r
    each engine's run-to-run range (:data:`RUN_TO_RUN_SPREAD`): a list of dicts and a sentence each."""
    out = []
    for i, a in enumerate(runs):
        for j in range(i + 1, len(runs)):
            b = runs[j]
            if a.engine == b.engine or a.two_sided != b.two_sided:
                continue
            for key, name, unit in COMPARED:
                va, vb = comparisons[i][key], comparisons[j][key]
                if not (math.isfinite(va) and math.isfinite(vb)):
                    continue
                spread = 0.5 * (_spread(a, comparisons[i], key) + _spread(b, comparisons[j], key))
                beyond = abs(va - vb) > spread
                verdict = "beyond" if beyond else "within"
                out.append(
                    {
                        "runs": [a.label, b.label],
                        "quantity": key,
                        "values": [va, vb],
                        "difference": va - vb,
                        "spread": spread,
                        "beyond_spread": beyond,
                        "text": f"{name}: {a.label} {va:.3g}{unit}, {b.label} {vb:.3g}{unit}: "
                        f"{abs(va - vb):.2g}{unit} apart, {verdict} the run-to-run spread ({spread:.2g}{unit}).",
                    }
                )
    return out
