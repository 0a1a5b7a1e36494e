"""What the bench's sections share: the :class:`Context` they run in and the rows they write."""

import sys
from pathlib import Path

from hybridgran.bench.runs import ERROR_KEYS

ROW_FIELDS = (
    "solver",
    "study",
    "label",
    "resolution",
    "resolution_unit",
    "dt_factor",
    "wall_time_s",
    "process_wall_time_s",
    "n_particles",
    "n_steps",
    *ERROR_KEYS,
    "err_runout_rel_dem",
    "err_height_rel_dem",
    "err_angle_deg_dem",
    "err_profile_l2_dem",
    "runout_m",
    "final_height_m",
    "angle_of_repose_deg",
    "is_default",
    "is_reference",
    "status",
    "reason",
    "resumed",
)


def make_row(solver, study, result, resolution, unit, dt_factor, *, is_default=False, is_reference=False, **extra):
    """A bench.json row (all of :data:`ROW_FIELDS`, None where unknown) from a :class:`RunResult`."""
    row = {k: None for k in ROW_FIELDS}
    solver_wall = result.value("wall_time_s")
    row.update(
        solver=solver,
        study=study,
        label=result.label,
        resolution=resolution,
        resolution_unit=unit,
        dt_factor=dt_factor,
        wall_time_s=solver_wall if solver_wall is not None else result.wall_time_s,
        process_wall_time_s=result.wall_time_s,
        n_particles=result.value("n_particles"),
        n_steps=result.value("n_steps"),
        runout_m=result.value("runout_m"),
        final_height_m=result.value("final_height_m"),
        angle_of_repose_deg=result.value("angle_of_repose_deg"),
        is_default=bool(is_default),
        is_reference=bool(is_reference),
        status=result.status,
        reason=result.message or "",
        resumed=result.resumed,
    )
    row.update(extra)
    return row


def fill_errors(row, errors, reasons):
    row.update(errors)
    if reasons:
        row["error_reasons"] = reasons


class Context:
    """What the sections share: the suite, the output folder, the rows and the section records."""

    def __init__(
        self, suite, out_dir, dem_reference=None, peer=None, workers=2, scheduler=None, progress=True, resume=False
    ):
        self.suite = suite
        self.resume = resume  # reuse the convergence studies' cases finished by an earlier bench
        self.out = Path(out_dir)
        self.work = self.out / "runs"
        self.dem_reference = Path(dem_reference) if dem_reference else None
        self.peer = suite.peer if peer is None else peer
        self.workers = workers
        self.scheduler = scheduler
        self.progress = progress
        self.rows = []
        self.reference_spread = None  # the SPH study's, once it has run (bench_skips.mark_within_spread)
        self.dem_reference_run = None  # the DEM study's converged run: the SPH's DEM reference when none is given
        self.stability_rows = []  # the stability sweep's cases, for the tables and figures
        self.sections = {}
        self.figures = []

    def say(self, text):
        if self.progress:
            print(f"[bench {self.suite.name}] {text}", file=sys.stderr, flush=True)


def skipped(reason):
    """A section's result when it does not run here."""
    return {"status": "skipped", "reason": reason}
