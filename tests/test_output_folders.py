"""Output folders of the SPH collapse: a run writes into a new folder or continues its own; a folder
holding another run is refused unless --resume or --overwrite, and --overwrite removes only the
files the earlier run listed as its own (hybridgran.io.runfiles)."""

import json

import pytest

from hybridgran.cli import main
from hybridgran.config.scene import load_scene
from hybridgran.errors import InputError
from hybridgran.io.files import read_json
from hybridgran.io.runfiles import MANIFEST
from hybridgran.sph.run import run_collapse

TINY = {
    "physics.dimension": 2,
    "sph.spacing_m": 0.004,
    "physics.side_wall_friction": False,
    "sph.checkpoint_every": 2,
    "output.figures": False,
}


def collapse(out, t_end, **kwargs):
    return run_collapse(load_scene("one-sided", {**TINY, "sph.t_end_s": t_end}), out_dir=out, progress=False, **kwargs)


def snapshot(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory):
    """A finished run of 0.04 s and the bytes of its folder."""
    out = tmp_path_factory.mktemp("earlier")
    collapse(out, 0.04)
    return out, snapshot(out)


def test_a_folder_holding_an_earlier_run_is_refused_untouched(earlier):
    out, before = earlier
    with pytest.raises(InputError, match="earlier 'collapse' run: --resume continues it, --overwrite replaces it"):
        collapse(out, 0.02)
    assert snapshot(out) == before


def test_overwrite_removes_only_the_earlier_runs_files(earlier, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    for name, data in earlier[1].items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(data)
    (out / "notes.txt").write_text("mine")
    (out / "frames" / "mine.txt").write_text("mine too")
    old_frames = {p.name for p in (out / "frames").glob("*.vtu")}
    before = snapshot(out)
    with pytest.raises(InputError, match=r"holds frames/mine.txt that no 'collapse' run wrote there"):
        collapse(out, 0.02, overwrite=True)  # a foreign file where the run writes: refused, nothing removed
    assert snapshot(out) == before
    (out / "frames" / "mine.txt").unlink()
    s = collapse(out, 0.02, overwrite=True)
    new_frames = {p.name for p in (out / "frames").glob("*.vtu")}
    assert s["n_frames"] == len(new_frames) < len(old_frames)  # no stale frame of the longer run stays
    assert (out / "notes.txt").read_text() == "mine"
    manifest = read_json(out / MANIFEST)
    assert manifest["command"] == "collapse" and "notes.txt" not in manifest["files"]
    assert {f"frames/{name}" for name in new_frames} <= set(manifest["files"])


def test_files_no_run_wrote_are_never_overwritten(tmp_path):
    (tmp_path / "summary.json").write_text('{"mine": true}')
    for flags in ({}, {"overwrite": True}, {"resume": True}):
        with pytest.raises(InputError, match="holds summary.json that no 'collapse' run wrote there"):
            collapse(tmp_path, 0.02, **flags)
    assert json.loads((tmp_path / "summary.json").read_text()) == {"mine": True}


def test_another_commands_folder_is_refused(tmp_path, capsys):
    (tmp_path / MANIFEST).write_text(json.dumps({"command": "crosscheck", "files": ["summary.json"]}))
    assert main(["collapse", "--scene", "one-sided", "--out", str(tmp_path), "--overwrite", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds the outputs of 'hybridgran crosscheck'" in err[0]


def test_a_partial_run_is_not_reported_on(earlier, tmp_path):
    from hybridgran.io.runfolder import load_run

    out, before = earlier
    summary = json.loads(before["summary.json"])
    (tmp_path / "summary.json").write_text(json.dumps({**summary, "status": "partial"}))
    (tmp_path / "profiles.csv").write_bytes(before["profiles.csv"])
    with pytest.raises(InputError, match="has not finished"):
        load_run(tmp_path)
    assert load_run(out).summary["status"] == "ok"


@pytest.mark.lammps
def test_a_crosscheck_refuses_an_earlier_run_or_foreign_files_before_the_engine_starts(tmp_path):
    """The refusal comes before any engine work, and nothing in the folder changes (summary.json included)."""
    from hybridgran.dem.collapse import run_crosscheck

    earlier, foreign = tmp_path / "earlier", tmp_path / "foreign"
    for folder in (earlier, foreign):
        (folder / "dem").mkdir(parents=True)
        (folder / "summary.json").write_text("{}")
        (folder / "dem" / "log.lammps").write_text("")
    (earlier / MANIFEST).write_text(json.dumps({"command": "crosscheck", "files": ["summary.json", "dem"]}))
    before = {folder: snapshot(folder) for folder in (earlier, foreign)}
    with pytest.raises(InputError, match="earlier 'crosscheck' run: --resume continues it, --overwrite replaces it"):
        run_crosscheck("lammps", "one-sided", "quick", {"output.vtu": False}, earlier)
    with pytest.raises(InputError, match="holds summary.json, dem/log.lammps that no 'crosscheck' run wrote"):
        run_crosscheck("lammps", "one-sided", "quick", {"output.vtu": False}, foreign, overwrite=True)
    assert {folder: snapshot(folder) for folder in (earlier, foreign)} == before


def test_a_report_replaces_its_own_earlier_report_but_never_writes_into_a_run(earlier, tmp_path):
    from hybridgran.reporting.html import build_report

    run, before = earlier
    with pytest.raises(InputError, match="holds the outputs of 'hybridgran collapse', not of 'report'"):
        build_report([run], run)
    assert snapshot(run) == before
    out = tmp_path / "report"
    build_report([run], out)
    (out / "notes.txt").write_text("mine")
    build_report([run], out)  # a report made again replaces its own files only
    assert (out / "report.html").is_file() and (out / "notes.txt").read_text() == "mine"


def test_a_run_folder_from_before_manifests_counts_as_that_runs(earlier, tmp_path):
    """Written by an earlier version (summary.json of engine sph, no manifest): refused as an earlier
    run, replaced with --overwrite; a report folder of that age is made again."""
    from hybridgran.reporting.html import build_report

    out = tmp_path / "old"
    for name, data in earlier[1].items():
        if name != MANIFEST:
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_bytes(data)
    with pytest.raises(InputError, match="holds an earlier 'collapse' run"):
        collapse(out, 0.02)
    assert collapse(out, 0.02, overwrite=True)["status"] == "ok"
    report = tmp_path / "report"
    build_report([earlier[0]], report)
    (report / MANIFEST).unlink()
    build_report([earlier[0]], report)
    assert (report / "report.html").is_file()


def test_the_postprocessor_never_writes_into_a_run_folder(earlier, tmp_path):
    """`postprocess --out RUNDIR` would have replaced the collapse's summary.json; made again into its own
    folder it replaces its own two files."""
    from pathlib import Path

    from hybridgran.dem.cellstate import Cell
    from hybridgran.dem.postprocess import postprocess_dumps

    snippet = Path(__file__).resolve().parents[1] / "lammps_inputs" / "dump_snippet"
    atoms, contacts = snippet / "atoms.dump", snippet / "contacts.dump"
    cell = Cell.from_bounds(0, 0.0046, 0, 0.0046, 0, 0.0046)  # the snippet's box (test_postprocess_lammps.py)
    run, before = earlier
    with pytest.raises(InputError, match="holds the outputs of 'hybridgran collapse', not of 'postprocess'"):
        postprocess_dumps(atoms, contacts, cell, run, progress=False)
    assert snapshot(run) == before
    post = tmp_path / "post"
    first = postprocess_dumps(atoms, contacts, cell, post, progress=False)
    assert postprocess_dumps(atoms, contacts, cell, post, progress=False) == first


def test_a_runs_provenance_names_packaged_files_the_same_on_every_machine(tmp_path):
    """Decks (reached through the package's link to lammps_inputs/), the embedded law: recorded as
    hybridgran/<path in the package>; a user's own file as given."""
    from hybridgran.constitutive.lawfile import default_law_path
    from hybridgran.engines import deck_path
    from hybridgran.io.files import provenance_path

    assert provenance_path(deck_path("collapse.in")) == "hybridgran/engines/decks/collapse.in"
    assert provenance_path(default_law_path()) == "hybridgran/data/laws/default_law.json"
    assert provenance_path(tmp_path / "deck.in") == str(tmp_path / "deck.in")
