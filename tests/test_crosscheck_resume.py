"""The LAMMPS cross-check restarts: restart files during the collapse, ``--resume`` from the newest
readable one. The deck runs the collapse in runs that end where it writes a restart file, so a resumed
run repeats the uninterrupted one to the last bit (lammps_inputs/collapse.in; docs/measurements.md)."""

import pytest

from hybridgran import engines
from hybridgran.cli import main
from hybridgran.dem import collapse
from hybridgran.errors import InputError

TINY = {"column.height_m": 0.015, "column.width_m": 0.02, "dem.t_end_s": 0.4}  # 420 grains of 1.5 mm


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


class Interrupt(Exception):
    pass


@pytest.mark.slow
@pytest.mark.lammps
def test_a_killed_cross_check_resumes_to_the_uninterrupted_result(tmp_path):
    full = collapse.run_crosscheck("lammps", "one-sided", "quick", TINY, out_dir=tmp_path / "full")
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
    for path in sorted((tmp_path / "full" / "dem").glob("dump.*.txt")):
        assert (out / "dem" / path.name).read_bytes() == path.read_bytes(), path.name
    assert (out / "profiles.csv").read_bytes() == (tmp_path / "full" / "profiles.csv").read_bytes()
