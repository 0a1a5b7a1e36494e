"""Drive the DEM shear cell (lammps_inputs/shear_settle.in + shear_cell.in): the runs of a calibration
(:class:`ShearCase`: an initial packing, a normal stress, a load path, a plate speed), and the states
of one run (strain, stress - sigma0, density, A's).

Protocol (paper section 2.1, our choices documented in docs/model.md):
- beds placed at random and settled under gravity (periodic in x and y): "settled" with the grains'
  friction, "dense" deposited frictionless (friction switched on for the test), the usual way to
  reach the dense random packings a tapped or vibrated bed has (Agnolin & Roux 2007, Phys. Rev. E 76,
  061302);
- packings "remove5", "remove7": the settled bed with 5 %, 7 % of the grains removed uniformly at
  random (seeded), resettled briefly;
- rough plates of frozen grains cut from the bed (bottom fixed, top free in z under a constant normal
  stress sigmaN; gravity off during the test, so the cell is homogeneous);
- oedometric compression (stress ramped to sigmaN), then one load path at constant sigmaN, loaded and
  unloaded: simple shear (top plate at +Vs, then -Vs) or lateral compression and extension (the
  periodic box compressed in x, then brought back); the steady-flow runs of mu(I) shear only.
Strain is measured from the first dumped state (the settled bed), from the displacements of the cell's
face grains that the deck follows at every DEM step (strain.txt), and the stress fitted is
sigma - sigma0 with sigma0 the geostatic stress of that state, both in the measurement cell.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridgran import engines
from hybridgran.errors import InputError
from hybridgran.io.files import read_csv, write_json

# initial packing -> (bed preparation, fraction of grains removed)
PACKINGS = {
    "dense": ("frictionless", 0.0),
    "settled": ("settled", 0.0),
    "remove5": ("settled", 0.05),
    "remove7": ("settled", 0.07),
}
# bed preparation -> contact parameters that differ from the materials' during the deposition
BEDS = {"settled": {}, "frictionless": {"mu": 0.0, "mur": 0.0}}
PATHS = ("shear", "lateral", "steady")
STRAIN_COLUMNS = ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")
STRESS_COLUMNS = ("sxx_Pa", "syy_Pa", "szz_Pa", "sxy_Pa", "syz_Pa", "szx_Pa")
KINETIC_COLUMNS = ("sxx_kin_Pa", "syy_kin_Pa", "szz_kin_Pa", "sxy_kin_Pa", "syz_kin_Pa", "szx_kin_Pa")
SETTLED_PACKING = 0.59  # to estimate the gap before a run (the plate speed for a target inertial number)
PLATE_D = 2.0  # plate thickness in grain diameters (shear_cell.in's ${plate})
PATH_VARIABLES = ("inputs", "datafile", "outdir")  # deck variables that are paths


@dataclass(frozen=True)
class ShearPreset:
    """Sizes, stresses and rates of one calibration protocol (SI)."""

    name: str
    natoms: int  # grains placed before removal
    nx: int  # periodic box length in x, grain diameters
    ny: int  # periodic box length in y, grain diameters
    normal_stresses_Pa: tuple  # sigmaN of the runs
    heldout_stress_Pa: float | None  # the normal stress whose states are held out of the fit (the test set)
    inertial_number: float  # target I of the quasi-static paths: sets the plate speed at each sigmaN
    gamma: float  # nominal shear strain of loading (and of unloading), shear path
    lateral_strain: float  # compressive strain in x of loading (and back), lateral path
    steady_inertial_numbers: tuple  # target I of the steady-flow runs of mu(I) (settled packing)
    steady_gamma: float  # nominal shear strain of a steady-flow run
    nstates: int  # states dumped per loading or unloading stage
    dt_factor: float  # time step / Rayleigh time
    cell_height_d: float  # measurement cell height, grain diameters (full periodic x, y extent)
    tcomp_s: float  # compression stage duration
    packings: tuple = tuple(PACKINGS)
    paths: tuple = ("shear", "lateral")  # the quasi-static load paths
    velocity_mps: float | None = None  # a fixed plate speed for the quasi-static paths (default: from I)


PRESETS = {
    # CI-sized: a smaller cell, fewer states, the quasi-static paths at I = 5e-3 (mu(I) of glass beads
    # is within 1 % of mu_s there: Jop et al. 2006, I0 = 0.28); the same packings, stresses and paths.
    "quick": ShearPreset(
        name="quick",
        natoms=700,
        nx=8,
        ny=6,
        normal_stresses_Pa=(100.0, 300.0, 900.0),
        heldout_stress_Pa=300.0,
        inertial_number=5e-3,
        gamma=0.1,
        lateral_strain=0.03,
        steady_inertial_numbers=(5e-3, 2e-2, 5e-2, 1e-1),
        steady_gamma=0.3,
        nstates=16,
        dt_factor=0.2,
        cell_height_d=4.0,
        tcomp_s=0.005,
    ),
    # the paper's protocol (Vs = 1 mm/s at the lowest stress, the same inertial number at the others) in
    # a 12 x 8 d cell, the normal stresses spanning the collapse bed (0 to ~870 Pa at its base); the
    # shear strain 0.15 is past the peak friction (gamma ~ 0.05-0.1) into the steady flow.
    "paper": ShearPreset(
        name="paper",
        natoms=1500,
        nx=12,
        ny=8,
        normal_stresses_Pa=(100.0, 300.0, 900.0),
        heldout_stress_Pa=300.0,
        inertial_number=5e-4,
        gamma=0.15,
        lateral_strain=0.04,
        steady_inertial_numbers=(1e-3, 3e-3, 1e-2, 1e-1),
        steady_gamma=0.3,
        nstates=40,
        dt_factor=0.2,
        cell_height_d=4.0,
        tcomp_s=0.02,
    ),
}


@dataclass(frozen=True)
class ShearCase:
    """One shear-cell run: a packing brought to sigmaN and taken along one path at one plate speed."""

    packing: str
    sigma_n_Pa: float
    path: str
    velocity_mps: float
    target_inertial_number: float
    strain: float  # gamma (shear, steady) or the lateral strain
    unload: bool

    @property
    def name(self):
        tail = f"_I{self.target_inertial_number:.0e}" if self.path == "steady" else ""
        return f"{self.path}_{self.sigma_n_Pa:g}Pa_{self.packing}{tail}"


def gap_estimate_m(preset, materials):
    """The plates' gap of a settled bed of the preset (before the run measures it)."""
    d = materials.diameter_m
    height = preset.natoms * math.pi / 6 * d**3 / (SETTLED_PACKING * preset.nx * preset.ny * d * d)
    return height - 2 * PLATE_D * d


def plate_speed(preset, materials, sigma_n, inertial):
    """Vs giving the inertial number I = (Vs / gap) d / sqrt(sigmaN / rho_p) (GDR MiDi 2004)."""
    d = materials.diameter_m
    return inertial * math.sqrt(sigma_n / materials.density_kgm3) * gap_estimate_m(preset, materials) / d


def cases_of(preset, materials):
    """Every run of a preset: each packing at each sigmaN on the shear and lateral paths (quasi-static),
    and the settled packing's steady-flow runs at each sigmaN and target I."""
    out = []
    for sigma in preset.normal_stresses_Pa:
        v = preset.velocity_mps or plate_speed(preset, materials, sigma, preset.inertial_number)
        inertial = inertial_number(
            v, gap_estimate_m(preset, materials), materials.diameter_m, sigma, materials.density_kgm3
        )
        for packing in preset.packings:
            for path in preset.paths:
                strain = preset.gamma if path == "shear" else preset.lateral_strain
                out.append(ShearCase(packing, sigma, path, v, inertial, strain, True))
        if "settled" in preset.packings:
            for target in preset.steady_inertial_numbers:
                v = plate_speed(preset, materials, sigma, target)
                out.append(ShearCase("settled", sigma, "steady", v, target, preset.steady_gamma, False))
    return out


def inertial_number(velocity_mps, gap_m, diameter_m, pressure_Pa, density_kgm3):
    """I = gamma_dot d / sqrt(P / rho_p) (GDR MiDi 2004): < 1e-3 is quasi-static."""
    return (velocity_mps / gap_m) * diameter_m / math.sqrt(pressure_Pa / density_kgm3)


def material_vars(materials):
    """The -var values every shear deck shares: the materials, with the rolling reference stress that sets
    the contact model's rolling stiffness (Fref = sigref d^2, the same in every deck)."""
    return {
        "d": materials.diameter_m,
        "rho": materials.density_kgm3,
        "E": materials.youngs_modulus_Pa,
        "nu": materials.poisson_ratio,
        "rest": materials.restitution,
        "mu": materials.friction,
        "muw": materials.wall_friction,
        "mur": materials.rolling_friction,
        "sigref": materials.rolling_reference_stress_Pa,
    }


def settle_bed(preset, materials, bed, seed, out_dir, nprocs=1, progress=None):
    """Deposit and settle one bed (``bed`` in BEDS: its preparation contact parameters) -> settled.data."""
    variables = dict(
        material_vars(materials),
        spread=materials.size_spread,
        nx=preset.nx,
        ny=preset.ny,
        natoms=preset.natoms,
        seed=seed,
        dtfac=preset.dt_factor,
        inputs=engines.DECK_DIR,
        outdir=".",
    )
    variables.update(BEDS[bed])
    deck = engines.deck_path("shear_settle.in")
    return _run_once(deck, variables, out_dir, out_dir / "settled.data", nprocs, progress)


def run_case(preset, case, materials, seed, settled_data, out_dir, nprocs=1, progress=None):
    """One shear-cell run (:class:`ShearCase`) from a settled bed; the removal seed is ``seed``."""
    variables = dict(
        material_vars(materials),
        seed=seed,
        remove=PACKINGS[case.packing][1],
        sigmaN=case.sigma_n_Pa,
        Vs=case.velocity_mps,
        path="lateral" if case.path == "lateral" else "shear",
        gamma=case.strain,
        ungamma=case.strain if case.unload else 0.0,
        elat=case.strain,
        tcomp=preset.tcomp_s,
        dtfac=preset.dt_factor,
        nstates=preset.nstates,
        ncomp=max(10, preset.nstates // 3),
        cellh=preset.cell_height_d,
        inputs=engines.DECK_DIR,
        datafile=Path(settled_data).resolve(),
        outdir=".",
    )
    deck = engines.deck_path("shear_cell.in")
    return _run_once(deck, variables, out_dir, out_dir / "geometry.txt", nprocs, progress)


def _run_once(deck, variables, out_dir, product, nprocs, progress):
    """Run a deck unless out_dir already holds its finished product for the same inputs (resume).

    A run is finished when its product exists and run.json records the same deck and variables;
    the shear deck's product (geometry.txt) must also carry its final 'end' line.
    """
    from hybridgran.io.files import read_json

    out_dir.mkdir(parents=True, exist_ok=True)
    record = {
        "deck": Path(deck).name,
        "deck_text": Path(deck).read_text(),
        "contact_model_text": engines.deck_path(engines.get("lammps").contact_model).read_text(),
        # where the decks, the data file and the outputs lie does not change the run (a moved checkout resumes)
        "variables": {k: str(v) for k, v in variables.items() if k not in PATH_VARIABLES},
    }
    done = out_dir / "run.json"
    if product.exists() and done.exists() and _same_run(read_json(done).get("inputs"), record):
        if product.suffix != ".txt" or "end" in engines.read_status(product):
            return read_json(done)["wall_time_s"]
    done.unlink(missing_ok=True)
    wall = engines.get("lammps").run(deck, variables, out_dir, ranks=nprocs, progress=progress)
    write_json(done, {"inputs": record, "wall_time_s": wall})
    return wall


def _same_run(recorded, record):
    """Whether a recorded run had the inputs of ``record`` (records before PATH_VARIABLES was applied
    carried the paths and the deck's full path: both are left out of the comparison)."""
    if not isinstance(recorded, dict):
        return False
    recorded = dict(recorded, deck=Path(str(recorded.get("deck", ""))).name)
    recorded["variables"] = {k: v for k, v in recorded.get("variables", {}).items() if k not in PATH_VARIABLES}
    return recorded == record


def measurement_cell(geometry):
    """The measurement cell the deck tracks: full periodic x-y extent, its z faces from geometry.txt."""
    from hybridgran.dem.cellstate import Cell

    if geometry["czhi"] - geometry["czlo"] >= geometry["gap"]:
        raise InputError(
            f"measurement cell height {geometry['czhi'] - geometry['czlo']:.3g} m does not fit "
            f"the gap {geometry['gap']:.3g} m"
        )
    return Cell(np.array([0.0, 0.0, geometry["czlo"]]), np.array([geometry["Lx"], geometry["Ly"], geometry["czhi"]]))


def deck_strains(path, steps):
    """(len(steps), 6) cell strains from the deck's strain.txt at ``steps``, relative to steps[0].

    The deck writes the strain (order STRAIN_COLUMNS, compressive positive) from the face grains'
    displacements at every dump step; a step written twice (at a run boundary) holds the same state.
    """
    table = np.loadtxt(path, comments="#", ndmin=2)
    by_step = {int(row[0]): row[1:7] for row in table}
    missing = [int(s) for s in steps if int(s) not in by_step]
    if missing:
        raise InputError(f"{path}: no strain at the dumped timesteps {missing[:10]}")
    strain = np.array([by_step[int(s)] for s in steps])
    return strain - strain[0]


def states_of_case(case, run_dir):
    """One run's states along its load path, from the confined state that starts it (the end of the
    compression to sigmaN, the shear cell's counterpart of a bed's settled geostatic state): strain from
    the deck's strain.txt (exact to the DEM step), stress - sigma0 and density from the dumps (eq 7, the
    post-processor), A's, branches. Returns (rows, geometry, total stress (n, 6), kinetic stress (n, 6))."""
    from hybridgran.constitutive.fit import solve_states
    from hybridgran.dem.postprocess import postprocess_dumps

    geometry = engines.read_status(run_dir / "geometry.txt")  # dt, Lx, Ly, zb, zt, gap, cell, stage start steps
    postprocess_dumps(
        run_dir / "atoms.dump",
        run_dir / "contacts.dump",
        measurement_cell(geometry),
        run_dir / "post",
        face_width=geometry["facew"],
        dt=geometry["dt"],
        progress=False,
        follow_box_xy=True,
    )
    cs = read_csv(run_dir / "post" / "cell_states.csv")  # its strains: dump-integrated, kept for comparison
    start = int(np.flatnonzero(cs["timestep"] <= geometry["loading"])[-1])  # the last state of compression
    cs = {k: np.asarray(v)[start:] for k, v in cs.items()}
    step = cs["timestep"]
    strain = deck_strains(run_dir / "strain.txt", step)
    stress_total = np.column_stack([cs[c] for c in STRESS_COLUMNS])
    kinetic = np.column_stack([cs[c] for c in KINETIC_COLUMNS])
    sigma0 = stress_total[0]
    stress = stress_total - sigma0
    unloading_from = geometry.get("unloading", np.inf)
    loaded = step > geometry["loading"]
    branch = np.where(step >= unloading_from, "unloading", "loading")
    stage = np.where(step >= unloading_from, "unloading", np.where(loaded, "loading", "compression"))
    a, cond = solve_states(strain, stress, np.broadcast_to(sigma0, stress.shape))
    n = len(step)
    rows = {
        "case": np.full(n, case.name),
        "packing": np.full(n, case.packing),
        "normal_stress_Pa": np.full(n, case.sigma_n_Pa),
        "path": np.full(n, case.path),  # state 0, the path's start, included
        "plate_speed_mps": np.full(n, case.velocity_mps),
        "branch": branch,
        "stage": stage,
        "time_s": (step - step[0]) * geometry["dt"],
    }
    rows.update({c: strain[:, i] for i, c in enumerate(STRAIN_COLUMNS)})
    rows.update({c: stress[:, i] for i, c in enumerate(STRESS_COLUMNS)})
    rows.update({"s0" + c[1:]: np.full(n, sigma0[i]) for i, c in enumerate(STRESS_COLUMNS)})
    rows["bulk_density_kgm3"] = cs["bulk_density_kgm3"]
    rows["packing_fraction"] = cs["packing_fraction"]
    for k in range(6):
        rows[f"A{k + 1}"] = a[:, k]
    rows["cond_normal"] = cond[:, 0]
    rows["cond_shear"] = cond[:, 1]
    return rows, geometry, stress_total, kinetic
