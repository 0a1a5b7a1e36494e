"""Beyond one machine: the MPI host file on the engines' command lines, the SLURM batch script a
cross-check writes (run here with 2 local ranks under plain bash, where its #SBATCH lines are
comments) and the one sweep mechanism (hybridgran.sweep)."""

import os
import re
import subprocess

import pytest

from hybridgran import engines, sweep
from hybridgran.cli import main
from hybridgran.dem import batch
from hybridgran.errors import InputError
from hybridgran.io.files import read_json

# a 16 x 12 mm column of 2.5 mm grains (about 50 grains; workflows/dem_grain_convergence.py's smoke bed)
TINY = [
    "column.width_m=0.016",
    "column.height_m=0.012",
    "domain.length_m=0.06",
    "dem.t_end_s=0.3",
    "dem.grain_diameter_m=2.5e-3",
    "output.vtu=false",
    "output.figures=false",
]


@pytest.mark.parametrize(("engine", "flag"), [("lammps", "-f"), ("liggghts", "--hostfile")])
def test_hostfile_goes_to_the_launcher(engine, flag, tmp_path, monkeypatch):
    dem = engines.get(engine)
    mpirun = tmp_path / "mpirun"  # the launchers only need their mpirun to exist
    mpirun.touch()
    monkeypatch.setattr("hybridgran.engines.lammps._venv_bin", lambda name: str(mpirun))
    monkeypatch.setattr("hybridgran.engines.liggghts.OPENMPI_MPIRUN", str(mpirun))
    monkeypatch.setattr(type(dem), "require", lambda self: "/bin/engine")
    hosts = tmp_path / "hosts"
    hosts.write_text("node1:2\nnode2:2\n")
    cmd = dem.command(tmp_path / "deck.in", {"d": 1e-3}, ranks=4, hostfile=hosts)
    launcher = cmd[: cmd.index("/bin/engine")]
    assert launcher[0] == str(mpirun) and launcher[launcher.index(flag) + 1] == str(hosts.resolve())
    assert launcher[launcher.index("-np") + 1] == "4" and cmd[-2:] == ["d", "0.001"]
    # one rank with a host file still goes through the launcher (it places the rank); without, not
    assert flag in dem.command(tmp_path / "deck.in", {}, ranks=1, hostfile=hosts)
    assert dem.command(tmp_path / "deck.in", {}, ranks=1)[0] == "/bin/engine"


def test_crosscheck_cli_passes_the_hostfile(tmp_path, monkeypatch):
    seen = {}

    def fake_run(*args, **kwargs):
        seen.update(kwargs)
        return {"engine": "lammps"}

    monkeypatch.setattr("hybridgran.dem.collapse.run_crosscheck", fake_run)
    hosts = tmp_path / "hosts"
    hosts.write_text("localhost:2\n")
    argv = ["crosscheck", "--engine", "lammps", "--np", "2", "--hostfile", str(hosts), "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 0
    assert seen["hostfile"] == hosts and seen["nprocs"] == 2


def test_sweep_runs_in_process_and_refuses_a_scheduler_without_dask():
    results, name = sweep.map_cases(abs, [-1, 2, -3], workers=1)
    assert results == [1, 2, 3] and "in process" in name
    pooled, name = sweep.map_cases(abs, [-4, 5], workers=2, scheduler="pool")
    assert pooled == [4, 5] and "ProcessPool" in name
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match="dask.distributed"):
            sweep.map_cases(abs, [1], workers=2, scheduler="tcp://nowhere:8786")


@pytest.mark.parametrize("workers, scheduler", [(1, None), (2, "pool")])
def test_a_sweep_reports_each_case_as_it_finishes(workers, scheduler):
    """on_result hears every case once, with its index and result, before map_cases returns."""
    heard = []
    results, _ = sweep.map_cases(
        abs, [-1, 2, -3], workers=workers, scheduler=scheduler, on_result=lambda *a: heard.append(a)
    )
    assert sorted(heard) == [(0, 1), (1, 2), (2, 3)] and results == [1, 2, 3]


def test_slurm_time_format():
    assert batch.slurm_time(3725.2) == "1:02:06" and batch.slurm_time(59) == "0:00:59"


@pytest.mark.lammps
def test_written_batch_script_runs_with_two_ranks_under_bash(tmp_path):
    out = tmp_path / "job"
    assert main(["crosscheck", "--engine", "lammps", "--np", "2", "--write-batch", "slurm", "--set", *TINY,
                 "--out", str(out), "--quiet"]) == 0  # fmt: skip
    script = out / batch.SCRIPT_NAME
    text = script.read_text()
    sbatch = dict(re.findall(r"^#SBATCH --([a-z-]+)=(\S+)$", text, re.M))
    assert sbatch["ntasks"] == "2" and sbatch["nodes"] == "1" and re.fullmatch(r"\d+:\d\d:\d\d", sbatch["time"])
    assert not (out / "summary.json").exists()  # written, not run
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    done = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = read_json(out / "summary.json")
    log = (out / "dem" / "log.lammps").read_text()
    # LAMMPS's own record: 2 ranks, and the grains it holds at the end are the grains the outputs carry
    assert re.search(r"Loop time of \S+ on 2 procs", log) and summary["nprocs"] == 2
    lammps_atoms = int(engines.read_status(out / "dem" / "collapse.txt")["atoms"])
    assert summary["n_particles"] == summary["n_particles_final"] == lammps_atoms
    assert 0 < summary["wall_time_s"] < 300 and summary["runout_m"] > summary["initial_width_m"]


@pytest.mark.lammps
def test_lammps_runs_on_the_ranks_of_a_host_file(tmp_path):
    hosts = tmp_path / "hosts"
    hosts.write_text("localhost:2\n")  # mpich's format: host:ranks
    out = tmp_path / "run"
    argv = ["crosscheck", "--engine", "lammps", "--np", "2", "--hostfile", str(hosts), "--set", *TINY]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    assert re.search(r"Loop time of \S+ on 2 procs", (out / "dem" / "log.lammps").read_text())
    assert read_json(out / "summary.json")["n_particles"] == int(
        engines.read_status(out / "dem" / "collapse.txt")["atoms"]
    )
