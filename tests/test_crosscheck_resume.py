"""The LAMMPS cross-check restarts: restart files during the collapse, ``--resume`` from the newest
readable one. The deck runs the collapse in runs that end where it writes a restart file, so a resumed
run repeats the uninterrupted one to the last bit (lammps_inputs/collapse.in; docs/measurements.md)."""

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from hybridgran import engines
from hybridgran.cli import main
from hybridgran.dem import collapse
from hybridgran.errors import InputError

TINY = {"column.height_m": 0.015, "column.width_m": 0.02, "dem.t_end_s": 0.4}  # 420 grains of 1.5 mm


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return out, collapse.run_crosscheck("lammps", "one-sided", "quick", TINY, out_dir=out)


def same_outputs(full_dir, out):
    """Every engine dump and profiles.csv of ``out`` byte for byte those of ``full_dir``."""
    for path in sorted((full_dir / "dem").glob("dump.*.txt")):
        assert (out / "dem" / path.name).read_bytes() == path.read_bytes(), path.name
    assert (out / "profiles.csv").read_bytes() == (full_dir / "profiles.csv").read_bytes()


def test_liggghts_resume_is_refused_in_one_line(tmp_path, capsys):
    assert main(["crosscheck", "--engine", "liggghts", "--resume", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "only LAMMPS cross-checks write restart files" in err[0]


@pytest.mark.lammps
def test_resume_without_a_restart_file_is_refused(tmp_path):
    with pytest.raises(InputError, match=r"no readable restart file \(restart\.a, restart\.b\)"):
        collapse.run_crosscheck("lammps", "one-sided", "quick", TINY, out_dir=tmp_path / "x", resume=True)


@pytest.mark.lammps
def test_a_restart_file_cut_short_is_not_read(tmp_path):
    (tmp_path / "restart.a").write_bytes(b"LammpS RestartT\x00" + bytes(40))
    assert collapse.restart_step(engines.get("lammps"), tmp_path / "restart.a") is None


def test_resume_is_refused_while_a_process_of_the_run_works_in_its_folder(tmp_path):
    run_dir = tmp_path / "dem"
    run_dir.mkdir()
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], cwd=run_dir)
    try:
        assert collapse.processes_in(run_dir) == [worker.pid]
        with pytest.raises(InputError, match=rf"process\(es\) {worker.pid} of the stopped run still work there"):
            collapse.prepare_resume(engines.get("lammps"), run_dir, 1e-5)
    finally:
        worker.kill()
        worker.wait()
    assert collapse.processes_in(run_dir) == []


class Interrupt(Exception):
    pass


@pytest.mark.slow
@pytest.mark.lammps
def test_a_stopped_cross_check_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted):
    full_dir, full = uninterrupted
    out = tmp_path / "cut"
    killed = []

    def kill_after_the_first_restart(stage, t_s):
        if stage == "collapse" and t_s > 1.5 * collapse.RESTART_INTERVAL_S and (out / "dem" / "restart.a").is_file():
            killed.append(t_s)
            raise Interrupt  # ends the engine's process tree, as Ctrl-C does

    with pytest.raises(Interrupt):
        collapse.run_crosscheck(
            "lammps", "one-sided", "quick", TINY, out_dir=out, progress=kill_after_the_first_restart
        )
    assert killed and not (out / "dem" / "collapse.txt").exists()
    resumed = collapse.run_crosscheck("lammps", "one-sided", "quick", TINY, out_dir=out, resume=True)
    assert list((out / "dem").glob("log.*.lammps"))  # the first log kept beside the resumed one
    assert resumed["n_particles"] == full["n_particles"] == 420 and resumed["n_steps"] == full["n_steps"]
    for key in ("kinetic_energy_J", "released_potential_energy_J", "runout_m", "final_height_m", "at_rest"):
        assert resumed[key] == full[key], key
    same_outputs(full_dir, out)


@pytest.mark.slow
@pytest.mark.lammps
def test_a_sigkilled_cross_check_resumes_to_the_same_bytes(tmp_path, uninterrupted):
    """hybridgran (and with it, by PR_SET_PDEATHSIG, its lmp) killed at a random moment after the first
    restart file, possibly while it writes one; ``--resume`` then gives the uninterrupted bytes."""
    full_dir, _ = uninterrupted
    out = tmp_path / "cut"
    sets = [f"{k}={v}" for k, v in TINY.items()]
    argv = ["crosscheck", "--engine", "lammps", "--quiet", "--set", *sets, "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "hybridgran", *argv], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (out / "dem" / "restart.a").is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    delay = random.uniform(0.0, 1.5)
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    end = time.monotonic() + 5.0  # the kernel's SIGKILL of lmp, on its parent's death
    while collapse.processes_in(out / "dem") and time.monotonic() < end:
        time.sleep(0.05)
    assert collapse.processes_in(out / "dem") == []  # nothing of the killed run writes on
    assert main([*argv, "--resume"]) == 0, f"killed {delay:.2f} s after the first restart file"
    same_outputs(full_dir, out)
