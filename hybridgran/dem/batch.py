"""A DEM cross-check as a cluster batch job: ``hybridgran crosscheck ... --write-batch slurm`` writes
``OUT/crosscheck.slurm`` and ``OUT/batch.json`` and runs nothing.

The script's ``#SBATCH`` lines (nodes, tasks, time) are comments to bash, so the same file runs
under ``sbatch`` on a cluster and under plain ``bash`` on one machine. It runs the deck's own
command line (the engine's mpirun, ``-np $SLURM_NTASKS`` or the ranks asked for, the host file when
given, every ``-var`` value written out; the engine's environment exported before it), then
``python -m hybridgran.dem.batch OUT`` reads the dumps into the outputs ``hybridgran crosscheck``
writes (summary.json, profiles.csv, packing maps), with the deck's wall time. The paths in the
script are those of the machine that wrote it.

Assumptions, stated: ``--time`` is twice the estimate of :func:`hybridgran.cli.estimates.dem_wall_s`
plus 10 minutes (the estimate varies by a third on one machine); ``--nodes`` is the ranks over
:data:`TASKS_PER_NODE` unless told.
"""

import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

from hybridgran.dem.collapse import BATCH_FILES, CrosscheckRun
from hybridgran.io.files import write_json

TASKS_PER_NODE = 32  # assumption: cores of a typical cluster node; --tasks-per-node overrides it
TIME_FACTOR, TIME_MARGIN_S = 2.0, 600.0  # the requested time: 2 x the estimate + 10 min
SCRIPT_NAME, INPUTS_NAME = BATCH_FILES


def slurm_time(seconds):
    """SLURM's --time as H:MM:SS."""
    seconds = int(math.ceil(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def engine_exports(engine):
    """``export`` lines for what the engine's environment sets beyond this one's (library paths,
    OpenMP threads): the script's command line is the engine's binary, not a launcher that sets them."""
    env = engine.environment()
    return [f"export {k}={shlex.quote(v)}" for k, v in env.items() if os.environ.get(k) != v]


def write_slurm(
    engine,
    scene="one-sided",
    preset="quick",
    overrides=None,
    out_dir="crosscheck",
    materials=None,
    nprocs=1,
    hostfile=None,
    tasks_per_node=TASKS_PER_NODE,
    overwrite=False,
):
    """Write OUT/crosscheck.slurm and OUT/batch.json (the inputs :func:`collect` rebuilds the run from);
    return the script's path. Arguments as :func:`hybridgran.dem.collapse.run_crosscheck`."""
    from hybridgran.cli.estimates import dem_wall_s

    run = CrosscheckRun(engine, scene, preset, overrides, out_dir, materials, overwrite=overwrite)
    nprocs = int(nprocs)
    cmd = [
        shlex.quote(str(a))
        for a in run.engine.command(run.deck, run.variables, ranks=max(nprocs, 2), hostfile=hostfile)
    ]
    cmd[cmd.index("-np") + 1] = '"$NP"'
    write_json(
        run.files.claim(INPUTS_NAME),
        {
            "engine": run.engine.name,
            "scene": run.scene.source,
            "preset": preset,
            "overrides": dict(run.scene.values),
            "materials": None if materials is None else str(Path(materials).resolve()),
            "nprocs": nprocs,
        },
    )
    d = run.variables["d"]
    limit = TIME_FACTOR * dem_wall_s(run.scene, nprocs) + TIME_MARGIN_S
    out = run.out_dir.resolve()
    package_root = Path(__file__).resolve().parents[2]
    lines = [
        "#!/bin/bash",
        f"# hybridgran crosscheck, {run.engine.label}: scene {run.scene.name!r}, preset {preset}, grains {d} m.",
        "# sbatch runs it on a cluster; under plain bash the #SBATCH lines are comments and it runs here.",
        f"#SBATCH --job-name=hybridgran-{run.scene.name}-{float(d) * 1e3:g}mm",
        f"#SBATCH --nodes={max(1, math.ceil(nprocs / max(1, tasks_per_node)))}",
        f"#SBATCH --ntasks={nprocs}",
        f"#SBATCH --time={slurm_time(limit)}",
        f"#SBATCH --output={out}/slurm-%j.out",
        "set -euo pipefail",
        f"NP=${{SLURM_NTASKS:-{nprocs}}}",
        f'export PYTHONPATH={shlex.quote(str(package_root))}"${{PYTHONPATH:+:$PYTHONPATH}}"',
        *engine_exports(run.engine),
        f"mkdir -p {shlex.quote(str(run.run_dir.resolve()))} && cd {shlex.quote(str(run.run_dir.resolve()))}",
        "started=$EPOCHREALTIME",
        " ".join(cmd),
        f"{shlex.quote(sys.executable)} -m hybridgran.dem.batch {shlex.quote(str(out))} "
        '--started "$started" --ended "$EPOCHREALTIME"',
    ]
    path = run.files.claim(SCRIPT_NAME)
    path.write_text("\n".join(lines) + "\n")
    path.chmod(0o755)
    return path


def collect(out_dir, wall_time_s):
    """The cross-check's outputs from the dumps a batch job left in OUT/dem; returns the summary."""
    out_dir = Path(out_dir)
    inputs = json.loads((out_dir / INPUTS_NAME).read_text())
    run = CrosscheckRun(
        inputs["engine"],
        inputs["scene"],
        inputs["preset"],
        inputs["overrides"],
        out_dir,
        inputs["materials"],
        resume=True,
    )
    return run.finish(run.outputs(), float(wall_time_s), inputs["nprocs"])


def main(argv=None):
    import argparse

    p = argparse.ArgumentParser(description="collect a batch cross-check's dumps into its outputs")
    p.add_argument("out", type=Path)
    p.add_argument("--started", type=float, required=True, help="the deck's start, s since the epoch")
    p.add_argument("--ended", type=float, required=True, help="the deck's end, s since the epoch")
    args = p.parse_args(argv)
    start = time.perf_counter()
    summary = collect(args.out, args.ended - args.started)
    print(
        f"{args.out / 'summary.json'}: {summary['n_particles']} grains, at rest {summary['at_rest']} "
        f"({time.perf_counter() - start:.0f} s to collect)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
