"""``hybridgran run``: the whole default pipeline on the embedded default, in one command.

quick shear-cell calibration (LAMMPS) -> SPH collapse with that law -> quick DEM cross-check of the
same collapse (LAMMPS) -> comparison report. Each stage writes into its own folder under ``out_dir``. The
SPH and the DEM run the same bed: the scene as the cross-check's quick preset sizes it (the paper's
bed at half size, same aspect ratio and channel), so the report compares like with like.
"""

import time


def _stage(number, text):
    print(f"[{number}/4] {text}", flush=True)
    return time.perf_counter()


def run_pipeline(out_dir, *, scene="one-sided", engine="lammps"):
    """Run the four stages; return the path of report.html."""
    from hybridgran.constitutive.lawfile import Law
    from hybridgran.dem.collapse import resolve_scene, run_crosscheck
    from hybridgran.dem.shearcell import calibrate
    from hybridgran.io.files import output_folder
    from hybridgran.reporting.html import build_report
    from hybridgran.sph import run_collapse

    out_dir = output_folder(out_dir)
    t = _stage(1, "quick DEM shear-cell calibration (LAMMPS)")
    summary = calibrate("quick", out_dir=out_dir / "calibration")
    print(f"      law: {summary['law']} ({time.perf_counter() - t:.0f} s)")

    t = _stage(2, f"SPH collapse, scene {scene} (quick size), with the fitted law")
    # a pipeline run again replaces its SPH stage's files (only those: hybridgran.io.runfiles)
    run_collapse(resolve_scene(scene, "quick"), law=Law.load(summary["law"]), out_dir=out_dir / "sph", overwrite=True)
    print(f"      {out_dir / 'sph'} ({time.perf_counter() - t:.0f} s)")

    t = _stage(3, f"DEM cross-check ({engine}, quick preset)")
    run_crosscheck(engine, scene, "quick", {}, out_dir / engine, overwrite=True)
    print(f"      {out_dir / engine} ({time.perf_counter() - t:.0f} s)")

    _stage(4, "comparison report")
    return build_report([out_dir / "sph", out_dir / engine], out_dir / "report")
