"""``hybridgran run``: the whole default pipeline on the embedded default, in one command.

quick shear-cell calibration (LAMMPS) -> SPH collapse with that law -> quick DEM cross-check of the
same collapse (LAMMPS) -> comparison report. Each stage writes into its own folder under ``out_dir``. The
SPH and the DEM run the same bed: the scene as the cross-check's quick preset sizes it (the paper's
bed at half size, same aspect ratio and channel), so the report compares like with like.
"""

import contextlib
import time

from hybridgran.io import runlog
from hybridgran.io.console import say


@contextlib.contextmanager
def _stage(number, text):
    """One stage: its progress line (unless quiet), its wall time after it and in run.log."""
    say(f"[{number}/4] {text}")
    start = time.perf_counter()
    with runlog.stage(text):
        yield
    say(f"      {time.perf_counter() - start:.0f} s")


def run_pipeline(out_dir, *, scene="one-sided", engine="lammps"):
    """Run the four stages; return the path of report.html."""
    from hybridgran.constitutive.lawfile import Law
    from hybridgran.dem.calibration import calibrate
    from hybridgran.dem.collapse import resolve_scene, run_crosscheck
    from hybridgran.io.files import output_folder
    from hybridgran.reporting.html import build_report
    from hybridgran.sph import run_collapse

    out_dir = output_folder(out_dir)
    with _stage(1, "quick DEM shear-cell calibration (LAMMPS)"):
        summary = calibrate("quick", out_dir=out_dir / "calibration")
    runlog.log_values(summary, "calibration")
    say(f"      law: {summary['law']}")
    with _stage(2, f"SPH collapse, scene {scene} (quick size), with the fitted law"):
        sph_scene = resolve_scene(scene, "quick")
        runlog.log_values(dict(sph_scene.values), "sph scene")
        # a pipeline run again replaces its own stages' files (only those: hybridgran.io.runfiles)
        summary = run_collapse(sph_scene, law=Law.load(summary["law"]), out_dir=out_dir / "sph", overwrite=True)
    runlog.log_values(summary, "sph")
    with _stage(3, f"DEM cross-check ({engine}, quick preset)"):
        summary = run_crosscheck(engine, scene, "quick", {}, out_dir / engine, overwrite=True)
    runlog.log_values(summary, engine)
    with _stage(4, "comparison report"):
        runs = [out_dir / "sph", out_dir / engine]
        return build_report(runs, out_dir / "report", calibration=out_dir / "calibration")
