"""``pip install .`` (not editable) gives a package that works from any folder: the decks, scenes and
default law are found as installed files, not in the source tree.

The virtual environment reuses this interpreter's packages (numpy, numba, lammps, ...) through a
``.pth`` file, so only hybridgran itself is built and installed (``--no-deps``); pip fetches the build
backend (setuptools, pyproject's ``build-system``) into its isolated build environment.
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.packaging]

REPO = Path(__file__).resolve().parents[1]
# not part of the source: a copy without them is what a clean clone builds
UNTRACKED = {".git", ".venv", "build", "out", "runs", "hybridgran_run", ".pytest_cache"}


def _copy_source(dst):
    """The source tree without checkouts' outputs: a non-editable build writes build/ and *.egg-info
    beside the sources, so it builds from a copy."""

    def ignore(folder, names):
        top = UNTRACKED if Path(folder) == REPO else set()
        return {n for n in names if n in top or n == "__pycache__" or n.endswith(".egg-info")}

    shutil.copytree(REPO, dst, symlinks=True, ignore=ignore)
    return dst


def _site_packages(venv):
    out = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return Path(out.strip())


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv, environment for its commands): hybridgran installed from a copy of the source."""
    tmp = tmp_path_factory.mktemp("packaging")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    parent = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (_site_packages(venv) / "_parent_env.pth").write_text("\n".join(sorted(parent)) + "\n")
    python = venv / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed", str(_copy_source(tmp / "src"))],
        check=True,
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # the venv's own commands first; this interpreter's folder for the lmp launcher of the lammps wheel
    env["PATH"] = os.pathsep.join([str(venv / "bin"), str(Path(sys.executable).parent), env.get("PATH", "")])
    env["HYBRIDGRAN_QUIET"] = "1"
    return venv, env


def _run(cmd, env, cwd):
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{cmd} exit {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return proc.stdout


def test_the_command_runs_from_outside_the_source(installed, tmp_path):
    venv, env = installed
    assert "collapse" in _run(["hybridgran", "--help"], env, tmp_path)
    _run(
        [
            "hybridgran",
            "collapse",
            "--scene",
            "one-sided",
            "--set",
            "sph.t_end_s=0.01",
            "--set",
            "physics.settle_time_s=0.005",
            "--set",
            "sph.spacing_m=0.004",
            "--set",
            "physics.dimension=2",
            "--out",
            "collapse",
            "--quiet",
        ],
        env,
        tmp_path,
    )
    summary = json.loads((tmp_path / "collapse" / "summary.json").read_text())
    assert summary["n_particles"] > 0 and (tmp_path / "collapse" / "profiles.csv").is_file()


def test_decks_scenes_and_the_default_law_are_installed_files(installed, tmp_path):
    venv, env = installed
    probe = (
        "import json, hybridgran\n"
        "from hybridgran.engines import DECK_DIR, deck_path\n"
        "from hybridgran.constitutive.lawfile import default_law_path\n"
        "from hybridgran.config.scene import builtin_scenes\n"
        "print(json.dumps({'package': hybridgran.__file__, 'deck': str(deck_path('shear_cell.in')),\n"
        "  'decks': str(DECK_DIR), 'law': str(default_law_path()), 'scenes': list(builtin_scenes())}))\n"
    )
    found = json.loads(_run([str(venv / "bin" / "python"), "-c", probe], env, tmp_path))
    site = _site_packages(venv).resolve()
    for key in ("package", "deck", "decks", "law"):
        path = Path(found[key]).resolve()
        assert path.is_relative_to(site) and not path.is_relative_to(REPO), f"{key}: {path}"
    assert {"one-sided", "two-sided"} <= set(found["scenes"])
    decks = Path(found["decks"])
    assert not decks.is_symlink()
    shipped = {p.relative_to(REPO / "lammps_inputs") for p in (REPO / "lammps_inputs").rglob("*") if p.is_file()}
    assert shipped and shipped <= {p.relative_to(decks) for p in decks.rglob("*") if p.is_file()}
    Path(found["law"]).read_text()


@pytest.mark.lammps
def test_the_installed_settle_deck_runs_with_its_included_contact_model(installed, tmp_path):
    """``lmp -in`` the installed shear_settle.in, which includes granular_model.in from ``inputs``."""
    venv, env = installed
    decks = _site_packages(venv) / "hybridgran" / "engines" / "decks"
    _run(
        [
            "lmp",
            "-in",
            str(decks / "shear_settle.in"),
            "-var",
            "inputs",
            str(decks),
            "-var",
            "outdir",
            ".",
            "-var",
            "natoms",
            "50",
            "-log",
            "log.lammps",
            "-screen",
            "none",
        ],
        env,
        tmp_path,
    )
    assert (tmp_path / "settled.data").stat().st_size > 0
