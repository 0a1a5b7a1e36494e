"""The SPH workflows run end to end in smoke mode (coarse, short)."""

import importlib.util
import json
from pathlib import Path

import pytest

from hybridgran.io.files import read_csv

WORKFLOWS = Path(__file__).resolve().parents[1] / "workflows"


def workflow(name):
    spec = importlib.util.spec_from_file_location(name, WORKFLOWS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_aspect_ratio_workflow_smoke(tmp_path):
    module = workflow("sph_aspect_ratio")
    assert (
        module.main(
            ["--out", str(tmp_path), "--smoke", "--aspect", "0.5", "3", "--set", "physics.kinetic_stress=false"]
        )
        == 0
    )
    rows = read_csv(tmp_path / "aspect_ratio.csv")
    assert list(rows["aspect_ratio"]) == [0.5, 3.0]
    assert rows["lube2005_normalised_runout"][1] == module.lube_runout(3.0)
    assert (tmp_path / "aspect_ratio.png").is_file()


def test_paper_scene_targets_smoke(tmp_path):
    module = workflow("sph_paper_scene")
    assert (
        module.main(
            [
                "--out",
                str(tmp_path),
                "--set",
                "physics.settle_time_s=0.004",
                "--set",
                "sph.t_end_s=0.03",
                "--set",
                "output.vtu=false",
                "--set",
                "output.figures=false",
            ]
        )
        == 0
    )
    rows = json.loads((tmp_path / "targets.json").read_text())["rows"]
    first = rows[0]
    assert first["quantity"].startswith("wall time") and first["met"] is False  # 0.03 s is not rest
    assert rows[1]["met"] is True  # the paper's 9,360 particles
    assert (tmp_path / "energy.png").stat().st_size > 1000 and (tmp_path / "targets.md").is_file()


def test_spacing_series_summarises_each_spacing_over_its_starts():
    """by_spacing: the mean and spread over the starts that finished, failed starts left out."""
    module = workflow("sph_spacing_angle")
    rows = [
        {"spacing_m": 2e-3, "status": "ok", "n_particles": 10, "runout_m": 0.10, "final_height_m": 0.05,
         "angle_of_repose_deg": 30.0, "at_rest": True},
        {"spacing_m": 2e-3, "status": "ok", "n_particles": 10, "runout_m": 0.12, "final_height_m": 0.05,
         "angle_of_repose_deg": 34.0, "at_rest": False},
        {"spacing_m": 2e-3, "status": "unstable-diagnosed", "n_particles": None, "runout_m": None,
         "final_height_m": None, "angle_of_repose_deg": None},
        {"spacing_m": 1e-3, "status": "failed", "n_particles": None, "runout_m": None, "final_height_m": None,
         "angle_of_repose_deg": None},
    ]  # fmt: skip
    coarse, fine = module.by_spacing(rows)
    assert coarse["runs"] == 2 and coarse["at_rest"] == 1 and fine["runs"] == 0
    assert coarse["runout_m"] == pytest.approx(0.11) and coarse["angle_of_repose_deg_spread"] == pytest.approx(4.0)
    assert fine["angle_of_repose_deg"] is None
    assert "| 1 | | 0 |" in module.markdown([coarse, fine], 31.3, "elastoplastic", 2)
