"""``hybridgran validate``: the reference's extrapolation, the law forms read from the scene schema, the
content hash of the cases, and validation.json's contract on a tiny bed (a 16 x 12 mm column: three
DEM grain sizes of 2-2.5 mm, about 50-100 grains, and the SPH at 2 mm spacing; seconds, plus the
SPH's first compilation)."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hybridgran import validation
from hybridgran.cli import main
from hybridgran.config.materials import load_materials
from hybridgran.config.scene import SCHEMA
from hybridgran.config.schema import Field
from hybridgran.dem import collapse

TINY = {
    "column.width_m": 0.016,
    "column.height_m": 0.012,
    "domain.length_m": 0.06,
    "dem.t_end_s": 0.3,
    "sph.spacing_m": 2e-3,
    "sph.t_end_s": 0.3,
    "output.vtu": False,
    "output.figures": False,
}
TINY_PRESET = validation.Preset("quick", ("one-sided",), (2.5e-3, 2.25e-3, 2.0e-3), overrides=TINY)


def test_extrapolation_of_a_line_is_exact_and_its_uncertainty_the_distance():
    d = np.array([2.0e-3, 1.5e-3, 1.0e-3])
    q, unc = validation.extrapolate(d, 0.05 + 12.0 * d, 2e-4)
    assert q == pytest.approx(0.05 + 12.0 * 2e-4, rel=1e-12)
    # a line through the points: no fit error, so the uncertainty is how far it was extrapolated
    assert unc == pytest.approx(12.0 * (1.0e-3 - 2e-4), rel=1e-9)
    # scatter about the line adds the fit's standard error
    _, noisy = validation.extrapolate(d, 0.05 + 12.0 * d + np.array([1e-3, -2e-3, 1e-3]), 2e-4)
    assert noisy > unc


def test_law_forms_are_read_from_the_scene_schema(monkeypatch):
    assert validation.law_forms() == (
        (validation.DEFAULT_LAW_FORM,) if "law.form" not in SCHEMA else tuple(SCHEMA["law.form"].choices)
    )
    monkeypatch.setitem(SCHEMA, "law.form", Field(str, "one", choices=("one", "two")))
    assert validation.law_forms() == ("one", "two")
    cases = validation.build_cases(TINY_PRESET, "out")
    sph = [c for c in cases if c["engine"] == "sph"]
    assert [c["overrides"]["law.form"] for c in sph] == ["one", "two"] and len({c["hash"] for c in sph}) == 2


def test_case_hash_follows_the_scene_materials_and_law(tmp_path, monkeypatch):
    base = validation.build_cases(TINY_PRESET, "out")
    assert base == validation.build_cases(TINY_PRESET, "out")
    other = tmp_path / "beads.toml"
    text = open(load_materials().source).read().replace("friction = 0.5", "friction = 0.4")
    other.write_text(text)
    changed = validation.build_cases(TINY_PRESET, "out", materials=other)
    assert all(a["hash"] != b["hash"] for a, b in zip(base, changed))
    law = tmp_path / "law.json"
    law.write_text(open(validation.default_law_path()).read() + "\n")
    relaw = validation.build_cases(TINY_PRESET, "out", law=law)
    assert [a["hash"] == b["hash"] for a, b in zip(base, relaw)] == [c["engine"] != "sph" for c in base]
    # a changed SPH solver (its sources) is another SPH case; the DEM's are kept
    monkeypatch.setattr(validation, "solver_digest", lambda: "another solver")
    resolved = validation.build_cases(TINY_PRESET, "out")
    assert [a["hash"] == b["hash"] for a, b in zip(base, resolved)] == [c["engine"] != "sph" for c in base]


@pytest.mark.lammps
def test_validation_json_contract_on_a_tiny_bed(tmp_path, monkeypatch):
    run_case, seen = validation.run_case, []

    def noting_what_was_written(case, rerun=False):  # validation.json as it stood when this case began
        path = tmp_path / "validation.json"
        seen.append(json.loads(path.read_text()) if path.is_file() else None)
        return run_case(case, rerun)

    monkeypatch.setattr(validation, "run_case", noting_what_was_written)
    result = validation.validate(TINY_PRESET, tmp_path, log=lambda *a: None)
    monkeypatch.undo()
    saved = json.loads((tmp_path / "validation.json").read_text())
    assert {"rows", "reference", "cost_ratio"} <= set(saved) and (tmp_path / "validation.html").is_file()
    rows = saved["rows"]
    n_sph = len(validation.law_forms())
    assert [r["engine"] for r in rows] == ["sph"] * n_sph + ["lammps"] * 3
    # rewritten after each case: partial, with the cases still to run, until the last
    assert seen[0] is None and [len(s["rows"]) for s in seen[1:]] == list(range(1, len(rows)))
    assert all(s["status"] == "partial" and len(s["pending"]) == len(rows) - len(s["rows"]) for s in seen[1:])
    assert seen[n_sph]["reference"] is None and seen[n_sph + 1]["reference"] is not None  # from the first DEM run
    assert saved["status"] == "complete" and saved["pending"] == []
    assert all(tuple(r) == (*validation.ROW_KEYS, "diagnosis") for r in rows)
    ref = saved["reference"]
    for key in ("initial_width_m", "initial_height_m", "runout_m", "final_height_m", "angle_of_repose_deg"):
        assert key in ref
    assert ref["initial_width_m"] == pytest.approx(0.016) and ref["runout_m"] > ref["initial_width_m"]
    assert ref["target_grain_diameter_m"] == pytest.approx(0.005 / 25)
    assert ref["experiments"]["runout_norm"] == pytest.approx((ref["runout_m"] - 0.016) / 0.016, rel=1e-3)
    # every error is the row's measure against the reference's, and the finest DEM is the profiles' source
    for r in rows:
        if r["runout_m"] is not None:
            assert r["runout_m"] == pytest.approx(ref["runout_m"] * (1 + r["err_runout_rel"]), rel=1e-9)
    finest = min(rows[n_sph:], key=lambda r: r["grain_diameter_m"])
    assert finest["err_profile_l2_final"] == 0.0 and finest["err_profile_l2_t0.05"] == 0.0
    sph = rows[0]
    nx, nz = collapse.resolve_scene("one-sided", "quick", {**TINY, "dem.grain_diameter_m": 2e-3}).lattice
    assert sph["n_particles"] == nx * nz * 3 and sph["spacing_m"] == 2e-3 and sph["grain_diameter_m"] is None
    cost = saved["cost_ratio"]
    assert cost["dem_grain_diameter_m"] == 2.0e-3
    # the headline: the form with the smallest final profile difference
    best = min((r for r in rows if r["engine"] == "sph"), key=lambda r: r["err_profile_l2_final"])
    assert cost["law_form"] == best["law_form"]
    assert cost["ratio"] == pytest.approx(finest["wall_time_s"] / best["wall_time_s"], rel=1e-9)
    # the full-resolution estimate: the paper bed's grains at 200 um, counted here independently
    full = saved["full_resolution_cost"]
    v_grain = math.pi / 6 * 2e-4**3 * (1 + 1.5 * load_materials().size_spread ** 2)
    assert full["grains"] == pytest.approx(collapse.ASSUMED_PACKING * 0.080 * 0.059 * 0.005 / v_grain, rel=1e-3)
    assert full["core_hours"] == pytest.approx(full["core_s_per_grain_step"] * full["grains"] * full["steps"] / 3600)
    # a second run finds every case by its hash and reruns none
    again = validation.validate(TINY_PRESET, tmp_path, log=lambda *a: None)
    assert all(c["reused"] for c in again["cases"]) and not any(c["reused"] for c in result["cases"])
    assert json.loads((tmp_path / "validation.json").read_text())["rows"] == rows
    # kept in the repository by workflows/validation_docs.py: no path of this machine, the same rows
    docs = tmp_path / "docs"
    _workflow("validation_docs").main([str(tmp_path), str(docs)])
    kept = [p for p in docs.rglob("*") if p.suffix in (".json", ".md", ".csv")]
    assert kept and not [p.name for p in kept if str(tmp_path) in p.read_text() or "/cases/" in p.read_text()]
    assert json.loads((docs / "validation.json").read_text())["rows"] == rows
    for case in result["cases"]:
        name = Path(case["dir"]).name
        assert json.loads((docs / "cases" / name / "summary.json").read_text())["n_particles"] > 0
    assert f"| {finest['runout_m'] * 1e3:.1f} |" in (docs / "README.md").read_text()  # the finest DEM's row


def _workflow(name):
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).resolve().parents[1] / "workflows" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cli_dry_run_lists_the_cases(tmp_path, capsys):
    assert main(["validate", "--preset", "quick", "--dry-run", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("lammps one-sided") == len(validation.PRESETS["quick"].diameters)
    assert "sph one-sided" in out and not (tmp_path / "validation.json").exists()


def test_validate_hands_the_hostfile_and_ranks_to_every_dem_run(tmp_path, monkeypatch):
    seen = []

    def fake_crosscheck(engine, scene, preset, overrides, out_dir, **kw):
        seen.append((engine, overrides["dem.grain_diameter_m"], kw["nprocs"], kw["hostfile"]))
        raise RuntimeError("stop here")  # only the hand-over is tested

    monkeypatch.setattr(collapse, "run_crosscheck", fake_crosscheck)
    hosts = tmp_path / "hosts"
    cases = validation.build_cases(TINY_PRESET, tmp_path, nprocs=4, hostfile=hosts)
    dem = [c for c in cases if c["engine"] == "lammps"]
    for case in dem:
        with pytest.raises(RuntimeError, match="stop here"):
            validation.run_case(case)
    assert seen == [("lammps", d, 4, str(hosts)) for d in TINY_PRESET.diameters]


def test_a_form_that_blows_up_is_a_row_with_its_diagnosis(tmp_path, monkeypatch):
    """An SPH case that stops with a diagnosed instability is a result of its form: run_case returns its
    summary (and records it for reuse), its row has no deposit and the diagnosis, it misses every target
    and the cost ratio leaves it out."""
    import hybridgran.sph.run as sph_run
    from hybridgran.errors import InstabilityError

    def blow_up(scene, *, out_dir, **kwargs):
        out_dir.mkdir(parents=True, exist_ok=True)
        summary = {"status": "unstable", "diagnosis": "particles clumping", "n_particles": 9, "wall_time_s": 1.0}
        (out_dir / "summary.json").write_text(json.dumps(summary))
        raise InstabilityError("particles clumping")

    monkeypatch.setattr(sph_run, "run_collapse", blow_up)
    case = dict(engine="sph", scene="one-sided", scene_name="one-sided", law_form="paper", dem_preset="quick")
    case.update(overrides=TINY, law=None, materials=None, dir=str(tmp_path / "sph_paper"), hash="h")
    out = validation.run_case(case)
    assert out["summary"]["diagnosis"] == "particles clumping" and not out["reused"]
    assert validation.run_case(case)["reused"]
    bad = validation.unstable_row(case, out["summary"])
    assert bad["diagnosis"] == "particles clumping" and bad["runout_m"] is None and bad["wall_time_s"] == 1.0
    (targets,) = validation.target_table([bad])
    assert targets["met"] == [] and len(targets["missed"]) == len(validation.TARGETS)
    good = {**bad, "law_form": "elastoplastic", "diagnosis": None, "wall_time_s": 2.0}
    good.update({k: 0.0 for k in validation.ROW_KEYS if k.startswith("err_")})
    dem = {**good, "engine": "lammps", "law_form": None, "grain_diameter_m": 1e-3, "wall_time_s": 8.0}
    cost = validation.cost_ratio([dem, bad, good], "one-sided")
    assert [f["law_form"] for f in cost["forms"]] == ["elastoplastic"] and cost["ratio"] == 4.0


@pytest.mark.parametrize("restart", [True, False])
def test_a_stopped_dem_case_of_the_same_hash_resumes_from_its_restart(tmp_path, monkeypatch, restart):
    """A LAMMPS case whose record has the case's hash but whose run did not finish continues with
    crosscheck --resume once it wrote a restart file, and runs again from the start before that."""
    calls = []

    def crosscheck(*args, overwrite=False, resume=False, **kwargs):
        calls.append((overwrite, resume))
        return {"status": "ok"}

    monkeypatch.setattr(collapse, "run_crosscheck", crosscheck)
    case = dict(engine="lammps", scene="one-sided", scene_name="one-sided", law_form=None, dem_preset="quick")
    case.update(overrides=TINY, law=None, materials=None, nprocs=1, hostfile=None, hash="h")
    case["dir"] = str(tmp_path / "lammps_case")
    dem = tmp_path / "lammps_case" / "dem"
    dem.mkdir(parents=True)
    (tmp_path / "lammps_case.case.json").write_text(json.dumps(case))
    if restart:
        (dem / "dump.settled.txt").write_text("")
        (dem / "restart.a").write_text("")
    validation.run_case(case)
    assert calls == [(not restart, restart)]
    (tmp_path / "lammps_case.case.json").write_text(json.dumps({**case, "hash": "another"}))
    validation.run_case(case)
    assert calls[-1] == (True, False)  # another case's folder is run again from the start
