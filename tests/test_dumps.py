"""LAMMPS dump reader: the shipped snippet, role mapping, and errors for missing columns and truncation."""

import inspect
from pathlib import Path

import numpy as np
import pytest

from hybridgran.errors import InputError
from hybridgran.io.dumps import iter_frames, parse_map_items

SNIPPET = Path(__file__).resolve().parents[1] / "lammps_inputs" / "dump_snippet"
ATOMS, CONTACTS = SNIPPET / "atoms.dump", SNIPPET / "contacts.dump"
LAMMPS_NAMES = "c_pi[1] c_pi[2] c_pl[4] c_pl[5] c_pl[6] c_pl[7] c_pl[8] c_pl[9] c_pl[1] c_pl[2] c_pl[3]"
ROLES = "id1 id2 fx fy fz ftx fty ftz dx dy dz"


def test_snippet_frames_hold_our_contact_convention():
    atom_frames = list(iter_frames(ATOMS, "atoms"))
    contact_frames = list(iter_frames(CONTACTS, "contacts"))
    assert [f.timestep for f in atom_frames] == [f.timestep for f in contact_frames] == [20000, 20100, 20200]
    for a, c in zip(atom_frames, contact_frames):
        assert a.periodic.tolist() == [True, True, True] and a.box.shape == (3, 2)
        assert len(a.columns["id"]) == 100 and a.time == pytest.approx(a.timestep * 2e-6)
        assert set(c.columns) == set(ROLES.split()) and len(c.columns["id1"]) > 50
        row = {int(i): k for k, i in enumerate(a.columns["id"])}
        i1 = [row[int(i)] for i in c.columns["id1"]]
        i2 = [row[int(i)] for i in c.columns["id2"]]
        x = np.column_stack([a.columns[k] for k in "xyz"])
        length = a.box[:, 1] - a.box[:, 0]
        d = x[i1] - x[i2]
        d -= length * np.round(d / length)
        dumped = np.column_stack([c.columns[k] for k in ("dx", "dy", "dz")])
        np.testing.assert_allclose(dumped, d, atol=1e-10)  # dx = x(id1) - x(id2)
        fn = np.column_stack([c.columns[k] for k in ("fx", "fy", "fz")])
        cos = np.einsum("ij,ij->i", fn, d) / np.linalg.norm(fn, axis=1) / np.linalg.norm(d, axis=1)
        np.testing.assert_allclose(np.abs(cos), 1.0, atol=1e-6)  # fx fy fz is the normal force
        assert np.mean(cos > 0) > 0.9  # on id1, away from id2 (but for damping while unloading)


def test_mapping_reads_lammps_default_column_names(tmp_path):
    renamed = tmp_path / "contacts_lammps_names.dump"
    renamed.write_text(CONTACTS.read_text().replace(f"ITEM: ENTRIES {ROLES}", f"ITEM: ENTRIES {LAMMPS_NAMES}"))
    with pytest.raises(InputError, match=r"no column for role 'id1'.*columns present: \['c_pi\[1\]'"):
        next(iter_frames(renamed, "contacts"))
    mapping = parse_map_items([f"{role}={name}" for role, name in zip(ROLES.split(), LAMMPS_NAMES.split())])
    mapped = next(iter_frames(renamed, "contacts", mapping))
    reference = next(iter_frames(CONTACTS, "contacts"))
    for role in ROLES.split():
        np.testing.assert_array_equal(mapped.columns[role], reference.columns[role])


def test_map_items_are_checked():
    with pytest.raises(InputError, match="expected ROLE=COLUMN"):
        parse_map_items(["fx"])
    with pytest.raises(InputError, match="unknown role 'force'"):
        parse_map_items(["force=c_pl[4]"])


def test_missing_required_column_names_role_file_and_columns(tmp_path):
    path = tmp_path / "no_mass.dump"
    path.write_text(ATOMS.read_text().replace("radius mass", "radius diameter"))
    with pytest.raises(InputError, match=r"no_mass.dump: no column for role 'mass'.*columns present: \['id', 'x'"):
        next(iter_frames(path, "atoms"))
    path.write_text(CONTACTS.read_text().replace(" dy dz", " dy dzz"))
    with pytest.raises(InputError, match=r"roles \['dx', 'dy', 'dz'\] must come together"):
        next(iter_frames(path, "contacts"))


def test_truncated_file_reports_file_and_line(tmp_path):
    lines = ATOMS.read_text().splitlines(keepends=True)
    second = [k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS")][1]
    cut = tmp_path / "cut.dump"
    cut.write_text("".join(lines[: second + 41]))  # frame 2 has 40 of its 100 rows
    frames = iter_frames(cut, "atoms")
    assert next(frames).timestep == 20000
    with pytest.raises(InputError, match=rf"cut.dump: truncated at line {second + 42}: timestep 20100 expects 100"):
        next(frames)
    cut.write_text("".join(lines[: second + 100]) + lines[second + 100][:15])  # last row half-written
    with pytest.raises(InputError, match=rf"cut.dump: unreadable rows in lines {second + 2}-{second + 101}"):
        list(iter_frames(cut, "atoms"))


def test_non_si_units_are_rejected(tmp_path):
    path = tmp_path / "lj.dump"
    path.write_text(ATOMS.read_text().replace("ITEM: UNITS\nsi", "ITEM: UNITS\nlj", 1))
    with pytest.raises(InputError, match="units 'lj'"):
        next(iter_frames(path, "atoms"))


def test_frames_stream_one_at_a_time(tmp_path):
    """A 1-MB file of 4000 frames is read lazily: the first frame comes before the bad tail is seen."""
    frame = (
        "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n5\nITEM: BOX BOUNDS pp pp ff\n"
        "0 1\n0 1\n0 2\nITEM: ATOMS id x y z vx vy vz radius mass\n"
        + "".join(f"{i} 0.{i} 0.5 1.0 0 0 {{step}} 0.01 1e-6\n" for i in range(1, 6))
    )
    path = tmp_path / "many.dump"
    with open(path, "w") as fh:
        for step in range(4000):
            fh.write(frame.format(step=step))
        fh.write("ITEM: TIMESTEP\nnot-a-number\n")
    frames = iter_frames(path, "atoms")
    assert inspect.isgenerator(frames)
    first = next(frames)
    assert first.timestep == 0 and first.periodic.tolist() == [True, True, False]
    seen = 1
    with pytest.raises(InputError, match="expected a timestep, got 'not-a-number'"):
        for f in frames:
            assert f.columns["vz"][0] == f.timestep
            seen += 1
    assert seen == 4000
