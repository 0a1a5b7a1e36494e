"""The DEM workflows run end to end in smoke mode (a 16 x 12 mm column of 2-2.5 mm grains, 50-120
grains, a few seconds per run): grain convergence (LAMMPS, one-sided) and the two-engine converged
run (two-sided, so both engines also build the two-sided scene)."""

import importlib.util
from pathlib import Path

import pytest

from hybridgran.io.files import read_json

WORKFLOWS = Path(__file__).resolve().parents[1] / "workflows"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, WORKFLOWS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.lammps
def test_grain_convergence_smoke(tmp_path):
    conv = _load("dem_grain_convergence")
    assert conv.main(["--smoke", "--out", str(tmp_path)]) == 0
    result = read_json(tmp_path / "convergence.json")
    runs = result["runs"]
    assert [r["grain_diameter_m"] for r in runs] == [2.5e-3, 2.0e-3]
    assert runs[1]["n_particles"] > runs[0]["n_particles"] > 20  # every output states the count
    assert 0.0 <= runs[1]["l2_vs_previous"] < 1.0
    assert (tmp_path / "convergence.png").is_file() and (tmp_path / "convergence.csv").is_file()


@pytest.mark.lammps
@pytest.mark.liggghts
def test_converged_collapse_workflow_smoke(tmp_path):
    full = _load("dem_collapse_converged")
    assert full.main(["--smoke", "--scenes", "two-sided", "--out", str(tmp_path)]) == 0
    table = read_json(tmp_path / "dem_full.json")["runs"]
    assert {r["engine"] for r in table} == {"lammps", "liggghts"}
    assert all(r["grain_diameter_m"] == 2.5e-3 and r["scene"] == "two-sided" for r in table)
    for engine in ("lammps", "liggghts"):
        summary = read_json(tmp_path / f"{engine}_two-sided" / "summary.json")
        assert summary["geometry"]["kind"] == "two-sided" and summary["initial_width_m"] == 0.008
        assert summary["n_particles_final"] == summary["n_particles"]
        assert "runout_minus_m" in summary and "runout_plus_m" in summary
    assert (tmp_path / "report" / "report.html").is_file()


def test_the_second_material_differs_from_the_beads_only_in_rolling_friction(tmp_path):
    from hybridgran.config.materials import load_materials

    rolling = _load("rolling_resistance")
    beads = load_materials()
    variant = load_materials(str(rolling.material_file(tmp_path, 0.02)))
    assert variant.rolling_friction == 0.02 != beads.rolling_friction
    differ = {k for k, v in variant.as_dict().items() if beads.as_dict()[k] != v}
    assert differ == {"rolling_friction", "name", "source"}
    assert rolling.material_file(tmp_path, beads.rolling_friction) == Path(beads.source)
