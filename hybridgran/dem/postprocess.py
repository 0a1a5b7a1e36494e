"""Post-processor: a LAMMPS atoms dump and contacts dump, streamed together frame by frame, give the
measurement cell's stress (Kotake virial, eq 7), kinetic stress, strains (eqs 8-9) and density.

Outputs in ``out_dir``: ``cell_states.csv`` (one row per frame; SI, compressive positive, 6-vectors
ordered xx, yy, zz, xy, yz, zx; stresses are the symmetric part of eq 7) and ``summary.json``.
Time per frame: the dump's ``ITEM: TIME`` (``dump_modify time yes``) when present, else
timestep x ``dt``.
"""

from itertools import zip_longest

import numpy as np
from tqdm import tqdm

from hybridgran.dem.cellstate import COMPONENTS, Cell, StrainIntegrator, cell_state
from hybridgran.errors import InputError
from hybridgran.io.dumps import iter_frames, split_mapping
from hybridgran.io.files import read_json, write_csv, write_json
from hybridgran.io.runfiles import RunFiles

OUTPUTS = ("cell_states.csv", "summary.json")  # what the post-processor writes into its folder
STRAIN_COLUMNS = ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")
STRESS_COLUMNS = tuple(f"s{c}_Pa" for c in COMPONENTS)
KINETIC_COLUMNS = tuple(f"s{c}_kin_Pa" for c in COMPONENTS)
COLUMNS = (
    "timestep",
    "time_s",
    *STRAIN_COLUMNS,
    *STRESS_COLUMNS,
    *KINETIC_COLUMNS,
    "bulk_density_kgm3",
    "packing_fraction",
    "n_particles",
    "n_contacts",
)


def _paired(atom_frames, contact_frames, atoms_path, contacts_path):
    """Yield (atoms frame, contacts frame) pairs; InputError if the files' timesteps disagree."""
    for a, c in zip_longest(atom_frames, contact_frames):
        if a is None or c is None:
            longer, step = (contacts_path, c.timestep) if a is None else (atoms_path, a.timestep)
            raise InputError(f"{longer} has a frame at timestep {step} that the other dump lacks")
        if a.timestep != c.timestep:
            raise InputError(
                f"frames do not match: {atoms_path} timestep {a.timestep}, {contacts_path} timestep {c.timestep}"
            )
        yield a, c


def _frame_time(atoms_frame, contacts_frame, dt, atoms_path):
    """(time in s, its source): the dumps' ITEM: TIME, else timestep x dt."""
    for frame in (atoms_frame, contacts_frame):
        if frame.time is not None:
            return frame.time, "dump ITEM: TIME"
    if dt is None:
        raise InputError(
            f"{atoms_path}: the dumps carry no ITEM: TIME (dump_modify time yes); give the time step with --dt SECONDS"
        )
    return atoms_frame.timestep * dt, "timestep x dt"


def postprocess_dumps(
    atoms_path, contacts_path, cell, out_dir, mapping=None, face_width=None, dt=None, progress=True, follow_box_xy=False
):
    """Write ``cell_states.csv`` and ``summary.json`` for ``cell`` (:class:`Cell`); return the summary.

    mapping: {role: column name} for either dump (see :mod:`hybridgran.io.dumps`); face_width: slab
    thickness in m for the face velocities (default: one mean particle diameter of the first frame);
    dt: time step in s, used when the dumps carry no ITEM: TIME. Strains integrate from the first frame
    (trapezoid rule, :class:`~hybridgran.dem.cellstate.StrainIntegrator`). follow_box_xy: the cell's x and
    y extent is each frame's box (a cell spanning a periodic box that deforms, as in the lateral path).
    """
    if dt is not None and not dt > 0:
        raise InputError(f"--dt must be > 0 s, got {dt}")
    if face_width is not None and not face_width > 0:
        raise InputError(f"--face-width must be > 0 m, got {face_width}")
    # a post-processing made again replaces its own two files; a folder of another run is refused
    files = RunFiles.take(out_dir, "postprocess", OUTPUTS, overwrite=True, legacy=_earlier_postprocess)
    maps = split_mapping(mapping)
    frames = _paired(
        iter_frames(atoms_path, "atoms", maps["atoms"]),
        iter_frames(contacts_path, "contacts", maps["contacts"]),
        atoms_path,
        contacts_path,
    )
    rows = {name: [] for name in COLUMNS}
    integrator = StrainIntegrator()
    for atoms, contacts in tqdm(frames, desc="postprocess", unit="frame", disable=not progress):
        time_s, time_source = _frame_time(atoms, contacts, dt, atoms_path)
        if face_width is None:
            face_width = 2.0 * float(np.mean(atoms.columns["radius"]))
        if follow_box_xy:
            box = np.asarray(atoms.box, float)
            cell = Cell((box[0, 0], box[1, 0], cell.lo[2]), (box[0, 1], box[1, 1], cell.hi[2]))
        try:
            state = cell_state(atoms.columns, contacts.columns, atoms.box, cell, atoms.periodic, face_width)
            eps6 = integrator.add(time_s, state["grad"])
        except InputError as exc:
            raise InputError(f"{atoms_path} + {contacts_path}, timestep {atoms.timestep}: {exc}") from None
        values = [
            atoms.timestep,
            time_s,
            *eps6,
            *state["stress6"],
            *state["stress6_kin"],
            state["bulk_density"],
            state["packing_fraction"],
            state["n_particles"],
            state["n_contacts"],
        ]
        for name, value in zip(COLUMNS, values):
            rows[name].append(value)
    if not rows["timestep"]:
        raise InputError(f"{atoms_path}: no frames")

    write_csv(files.claim("cell_states.csv"), rows)
    summary = {
        "atoms_dump": str(atoms_path),
        "contacts_dump": str(contacts_path),
        "mapping": dict(mapping or {}),
        "cell_lo_m": cell.lo,
        "cell_hi_m": cell.hi,
        "cell_volume_m3": cell.volume,
        "face_width_m": face_width,
        "time_source": time_source,
        "dt_s": dt,
        "n_frames": len(rows["timestep"]),
        "first_timestep": rows["timestep"][0],
        "last_timestep": rows["timestep"][-1],
        "final_strain": {name: rows[name][-1] for name in STRAIN_COLUMNS},
        "final_stress_Pa": {name: rows[name][-1] for name in STRESS_COLUMNS},
        "conventions": "SI; stress and strain compressive positive; stress = symmetric part of eq 7 "
        "(contacts weighted by (in_cell(1)+in_cell(2))/2); gamma = engineering shear",
        "outputs": ["cell_states.csv"],
    }
    write_json(files.claim("summary.json"), summary)
    return summary


def _earlier_postprocess(path):
    """Whether ``path`` holds post-processor outputs made before run manifests (its summary names the dumps)."""
    try:
        return "atoms_dump" in read_json(path / "summary.json")
    except (OSError, ValueError, TypeError):
        return False
