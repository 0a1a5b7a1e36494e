"""Post-processor end to end: the shipped snippet, the CLI, frame pairing, and LAMMPS's own virial."""

import argparse
from pathlib import Path

import numpy as np
import pytest

from hybridgran.cli.postprocess import add_cli
from hybridgran.dem.cellstate import Cell, cell_state
from hybridgran.dem.postprocess import COLUMNS, postprocess_dumps
from hybridgran.errors import InputError
from hybridgran.io.dumps import iter_frames
from hybridgran.io.files import read_csv, read_json

SNIPPET = Path(__file__).resolve().parents[1] / "lammps_inputs" / "dump_snippet"
ATOMS, CONTACTS = SNIPPET / "atoms.dump", SNIPPET / "contacts.dump"
WHOLE_SNIPPET_BOX = Cell.from_bounds(0, 0.0046, 0, 0.0046, 0, 0.0046)


def _without_time(src, dst):
    lines = src.read_text().splitlines(keepends=True)
    timed = {k + d for k, line in enumerate(lines) if line == "ITEM: TIME\n" for d in (0, 1)}
    dst.write_text("".join(line for k, line in enumerate(lines) if k not in timed))
    return dst


def test_snippet_whole_box(tmp_path):
    summary = postprocess_dumps(ATOMS, CONTACTS, WHOLE_SNIPPET_BOX, tmp_path, progress=False)
    table = read_csv(tmp_path / "cell_states.csv")
    assert list(table) == list(COLUMNS)
    assert read_json(tmp_path / "summary.json")["time_source"] == summary["time_source"] == "dump ITEM: TIME"
    np.testing.assert_array_equal(table["timestep"], [20000, 20100, 20200])
    np.testing.assert_allclose(table["time_s"], table["timestep"] * 2e-6, rtol=1e-12)
    for name in ("exx", "eyy", "ezz", "gxy", "gyz", "gzx"):  # fully periodic whole box: no faces
        np.testing.assert_array_equal(table[name], 0.0)
    np.testing.assert_array_equal(table["n_particles"], 100)
    text = ATOMS.read_text().split("ITEM: ATOMS id x y z vx vy vz radius mass\n")[1]
    first = np.loadtxt(text.splitlines()[:100])
    volume, radius, mass = WHOLE_SNIPPET_BOX.volume, first[:, 7], first[:, 8]
    np.testing.assert_allclose(table["packing_fraction"][0], np.sum(4 / 3 * np.pi * radius**3) / volume, rtol=1e-12)
    np.testing.assert_allclose(table["bulk_density_kgm3"][0], mass.sum() / volume, rtol=1e-12)
    assert np.all(table["sxx_Pa"] > 0) and np.all(table["szz_Pa"] > 0)  # a compressed box: compressive positive


def test_cli_with_map_and_dt(tmp_path):
    atoms = _without_time(ATOMS, tmp_path / "atoms.dump")
    contacts = _without_time(CONTACTS, tmp_path / "contacts.dump")
    contacts.write_text(contacts.read_text().replace("ITEM: ENTRIES id1 id2 fx", "ITEM: ENTRIES c_pi[1] c_pi[2] fx"))
    parser = argparse.ArgumentParser()
    add_cli(parser.add_subparsers(dest="command"))
    base = [
        "postprocess",
        "--atoms",
        str(atoms),
        "--contacts",
        str(contacts),
        "--cell",
        "0",
        "0.0046",
        "0",
        "0.0046",
        "0.001",
        "0.0036",
        "--out",
        str(tmp_path / "out"),
        "--map",
        "id1=c_pi[1]",
        "id2=c_pi[2]",
    ]
    args = parser.parse_args(base)
    with pytest.raises(InputError, match="--dt SECONDS"):
        args.func(args)
    args = parser.parse_args(base + ["--dt", "2e-6", "--face-width", "0.001"])
    assert args.func(args) == 0
    table = read_csv(tmp_path / "out" / "cell_states.csv")
    np.testing.assert_allclose(table["time_s"], [0.04, 0.0402, 0.0404], rtol=1e-12)
    assert np.all(table["n_particles"] < 100) and table["ezz"][0] == 0.0 and table["ezz"][1] != 0.0
    summary = read_json(tmp_path / "out" / "summary.json")
    assert summary["time_source"] == "timestep x dt" and summary["face_width_m"] == 0.001


def test_mismatched_frames(tmp_path):
    text = CONTACTS.read_text()
    shifted = tmp_path / "shifted.dump"
    shifted.write_text(text.replace("ITEM: TIMESTEP\n20100\n", "ITEM: TIMESTEP\n20150\n"))
    with pytest.raises(InputError, match="frames do not match: .*timestep 20100, .*shifted.dump timestep 20150"):
        postprocess_dumps(ATOMS, shifted, WHOLE_SNIPPET_BOX, tmp_path, progress=False)
    short = tmp_path / "short.dump"
    short.write_text(text[: text.index("ITEM: TIME\n", text.index("ITEM: TIME\n") + 1)])  # frame 1 only
    with pytest.raises(InputError, match="atoms.dump has a frame at timestep 20100 that the other dump lacks"):
        postprocess_dumps(ATOMS, short, WHOLE_SNIPPET_BOX, tmp_path, progress=False)
    stranger = tmp_path / "stranger.dump"
    stranger.write_text(text.replace("\n41 ", "\n4100 ", 1))
    with pytest.raises(
        InputError, match=r"timestep 20\d00: contacts reference atom ids not in the atoms frame: \[4100"
    ):
        postprocess_dumps(ATOMS, stranger, WHOLE_SNIPPET_BOX, tmp_path, progress=False)
    assert not (tmp_path / "cell_states.csv").exists()


DECK = """
units si
atom_style sphere
boundary p p p
comm_modify vel yes
region box block 0 0.008 0 0.008 0 0.008
create_box 1 box
create_atoms 1 random 200 2024 NULL overlap 0.0011 maxtry 2000
variable d atom 0.0009+0.0002*random(0,1,77)
set group all diameter v_d
set group all density 2500
velocity all create 1e13 5 mom yes
pair_style granular
pair_coeff * * hertz/material 1e7 0.9 0.3 tangential mindlin NULL 1.0 0.5 damping tsuji
neighbor 0.0002 bin
timestep 2e-6
fix nve all nve/sphere
fix squeeze all deform 1 x final 0 0.0057 y final 0 0.0057 z final 0 0.0057 remap x
run 6000
compute pl all pair/local dx dy dz fx fy fz p1 p2 p3 cutoff radius
compute pi all property/local patom1 patom2 cutoff radius
compute sp all stress/atom NULL pair
compute sk all stress/atom NULL ke
compute sum all reduce sum c_sp[1] c_sp[2] c_sp[3] c_sp[4] c_sp[5] c_sp[6] &
    c_sk[1] c_sk[2] c_sk[3] c_sk[4] c_sk[5] c_sk[6]
thermo_style custom step c_sum[1]
thermo 100
dump atoms all custom 100 {dir}/atoms.dump id x y z vx vy vz radius mass
dump_modify atoms time yes format float %.17g
dump contacts all local 100 {dir}/contacts.dump c_pi[1] c_pi[2] c_pl[4] c_pl[5] c_pl[6] &
    c_pl[7] c_pl[8] c_pl[9] c_pl[1] c_pl[2] c_pl[3]
dump_modify contacts time yes format float %.17g colname 1 id1 colname 2 id2 &
    colname 3 fx colname 4 fy colname 5 fz colname 6 ftx colname 7 fty colname 8 ftz &
    colname 9 dx colname 10 dy colname 11 dz
run 100
"""


@pytest.mark.lammps
def test_stress_matches_lammps_stress_atom(tmp_path):
    """sigma (compressive positive) = -sum_atoms stress/atom / V, over a fully periodic box."""
    from hybridgran.engines.lammps import open_lammps

    lmp = open_lammps()
    try:
        lmp.commands_string(DECK.format(dir=tmp_path))
        lammps_sum = np.array(lmp.numpy.extract_compute("sum", 0, 1))  # global vector, last step
        box_lo, box_hi = lmp.extract_box()[:2]
        natoms = lmp.get_natoms()
    finally:
        lmp.close()
    cell = Cell(box_lo, box_hi)
    # LAMMPS order xx yy zz xy xz yz, with xy = sum dx fy, xz = sum dx fz, yz = sum dy fz
    pair_lammps, kin_lammps = -lammps_sum[:6] / cell.volume, -lammps_sum[6:] / cell.volume
    scale = np.abs(pair_lammps[:3]).max()

    postprocess_dumps(tmp_path / "atoms.dump", tmp_path / "contacts.dump", cell, tmp_path / "out", progress=False)
    last = {k: v[-1] for k, v in read_csv(tmp_path / "out" / "cell_states.csv").items()}
    assert natoms > 190 and last["n_particles"] == natoms and last["n_contacts"] > natoms
    np.testing.assert_allclose([last[k] for k in ("sxx_Pa", "syy_Pa", "szz_Pa")], pair_lammps[:3], rtol=1e-3)
    kinetic = [last[f"s{c}_kin_Pa"] for c in ("xx", "yy", "zz", "xy", "zx", "yz")]  # LAMMPS's order
    np.testing.assert_allclose(kinetic, kin_lammps, rtol=1e-9, atol=1e-12 * np.abs(kin_lammps).max())

    # eq 7 as written, one order like LAMMPS, without the dumped dx dy dz (minimum image from positions)
    atoms = list(iter_frames(tmp_path / "atoms.dump", "atoms"))[-1]
    contacts = list(iter_frames(tmp_path / "contacts.dump", "contacts"))[-1]
    no_d = {k: v for k, v in contacts.columns.items() if k not in ("dx", "dy", "dz")}
    state = cell_state(atoms.columns, no_d, atoms.box, cell, atoms.periodic)
    tensor = state["stress_tensor"][[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    np.testing.assert_allclose(tensor, pair_lammps, rtol=1e-3, atol=1e-4 * scale)
    # the CSV's shears are the symmetric part (the antisymmetric, torque part is not small here)
    np.testing.assert_allclose([last[k] for k in ("sxy_Pa", "syz_Pa", "szx_Pa")], state["stress6"][3:], rtol=1e-12)
