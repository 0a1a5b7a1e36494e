"""run.log: the command, the effective configuration, the versions, the stages' wall times and every
warning of a run, in its output folder."""

import importlib.metadata
import warnings

import pytest

from hybridgran import engines
from hybridgran.cli import main
from hybridgran.errors import HybridgranWarning, InputError
from hybridgran.io.runlog import run_log, stage


def test_the_log_holds_command_options_versions_stages_and_warnings(tmp_path, capsys):
    with run_log(tmp_path, "hybridgran try", {"scene": "one-sided", "nested": {"np": 2}}, engines=("lammps",)):
        with stage("settle"):
            pass
        warnings.warn(HybridgranWarning("the bed is looser than the law's range"), stacklevel=1)
    with pytest.warns(HybridgranWarning):
        warnings.warn(HybridgranWarning("after the run"), stacklevel=1)  # no longer logged
    text = (tmp_path / "run.log").read_text()
    assert "command: hybridgran try" in text
    assert "option scene = one-sided" in text and "option nested np = 2" in text
    for name in ("numpy", "numba", "meshio"):
        assert f"version {name} {importlib.metadata.version(name)}" in text
    assert f"version lammps {engines.get('lammps').version() or 'not installed'}" in text
    assert "stage settle: started" in text and "stage settle: 0.0 s" in text
    assert "the bed is looser than the law's range" in text and "after the run" not in text
    assert "finished in" in text
    assert "the bed is looser than the law's range" in capsys.readouterr().err  # still on stderr


def test_the_log_records_the_error_that_ended_a_run(tmp_path):
    with pytest.raises(InputError):
        with run_log(tmp_path, "hybridgran try", {}):
            raise InputError("sph.spacing_m must be > 0")
    assert "ended by InputError: sph.spacing_m must be > 0" in (tmp_path / "run.log").read_text()


def test_a_collapse_leaves_its_run_log(tmp_path):
    sets = ["physics.dimension=2", "sph.spacing_m=0.005", "sph.t_end_s=0.02", "output.vtu=false"]
    assert main(["collapse", "--set", *sets, "output.figures=false", "--out", str(tmp_path), "--quiet"]) == 0
    text = (tmp_path / "run.log").read_text()
    assert "command: hybridgran collapse --set physics.dimension=2" in text
    assert "scene sph.spacing_m = 0.005" in text and "scene physics.dimension = 2" in text
    assert "stage SPH collapse:" in text and "result n_particles = 192" in text  # 16 x 12 lattice
