"""Drive the DEM shear cell (lammps_inputs/shear_settle.in + shear_cell.in) for the three initial
packings of the paper, post-process every dumped state, solve A1..A6 and fit the law.

Protocol (paper section 2.1, our choices documented in the README):
- one bed is placed at random and settled under gravity (periodic in x and y);
- packings "settled", "remove5", "remove7": that bed with 0 %, 5 %, 7 % of the grains removed
  uniformly at random (seeded), resettled briefly;
- rough plates of frozen grains cut from the bed (bottom fixed, top a rigid plate free in z under a
  constant normal stress sigmaN; gravity off during the test, so the cell is homogeneous);
- oedometric compression (stress ramped to sigmaN), then the top plate moved at +Vs (loading) and
  reversed at -Vs (unloading).
Strain is measured from the first dumped state (the settled bed), from the displacements of the cell's
face grains that the deck follows at every DEM step (strain.txt), and the stress fitted is
sigma - sigma0 with sigma0 the geostatic stress of that state, both in the measurement cell.
"""

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from hybridgran import engines
from hybridgran.errors import InputError
from hybridgran.io.console import progress_wanted
from hybridgran.io.files import output_folder, read_csv, write_csv, write_json

PACKINGS = {"settled": 0.0, "remove5": 0.05, "remove7": 0.07}
STRAIN_COLUMNS = ("exx", "eyy", "ezz", "gxy", "gyz", "gzx")
STRESS_COLUMNS = ("sxx_Pa", "syy_Pa", "szz_Pa", "sxy_Pa", "syz_Pa", "szx_Pa")
SHEAR_PATH_NORMAL_WEIGHT = 0.05


@dataclass(frozen=True)
class ShearPreset:
    """Sizes and rates of one shear-cell protocol (SI)."""

    name: str
    natoms: int  # grains placed before removal
    nx: int  # periodic box length in x, grain diameters
    ny: int  # periodic box length in y, grain diameters
    velocity_mps: float  # Vs of the top plate
    gamma: float  # nominal shear strain of loading (and of unloading)
    sigma_n_Pa: float  # normal stress on the top plate
    nstates: int  # states dumped per shear stage
    dt_factor: float  # time step / Rayleigh time
    cell_height_d: float  # measurement cell height, grain diameters (full periodic x, y extent)
    tcomp_s: float  # compression stage duration


PRESETS = {
    # CI-sized: 10 mm/s keeps the inertial number ~1e-3 (quasi-static).
    "quick": ShearPreset(
        name="quick",
        natoms=1500,
        nx=12,
        ny=8,
        velocity_mps=0.01,
        gamma=0.15,
        sigma_n_Pa=500.0,
        nstates=40,
        dt_factor=0.2,
        cell_height_d=4.0,
        tcomp_s=0.01,
    ),
    # the paper's protocol: Vs = 1 mm/s in the same cell as "quick", to a larger strain and back.
    "paper": ShearPreset(
        name="paper",
        natoms=1500,
        nx=12,
        ny=8,
        velocity_mps=0.001,
        gamma=0.2,
        sigma_n_Pa=500.0,
        nstates=60,
        dt_factor=0.2,
        cell_height_d=4.0,
        tcomp_s=0.02,
    ),
}


def inertial_number(velocity_mps, gap_m, diameter_m, pressure_Pa, density_kgm3):
    """I = gamma_dot d / sqrt(P / rho_p) (GDR MiDi 2004): < 1e-3 is quasi-static."""
    return (velocity_mps / gap_m) * diameter_m / math.sqrt(pressure_Pa / density_kgm3)


def _material_vars(materials, preset):
    """The -var values both shear decks share: materials, and the normal stress that sets the contact
    model's reference force (Fref = sigmaN d^2 in the decks), so the bed settles with the same contacts."""
    return {
        "d": materials.diameter_m,
        "rho": materials.density_kgm3,
        "E": materials.youngs_modulus_Pa,
        "nu": materials.poisson_ratio,
        "rest": materials.restitution,
        "mu": materials.friction,
        "muw": materials.wall_friction,
        "mur": materials.rolling_friction,
        "sigmaN": preset.sigma_n_Pa,
    }


def settle_bed(preset, materials, seed, out_dir, nprocs=1, progress=None):
    variables = dict(
        _material_vars(materials, preset),
        spread=materials.size_spread,
        nx=preset.nx,
        ny=preset.ny,
        natoms=preset.natoms,
        seed=seed,
        dtfac=preset.dt_factor,
        inputs=engines.DECK_DIR,
        outdir=".",
    )
    deck = engines.deck_path("shear_settle.in")
    return _run_once(deck, variables, out_dir, out_dir / "settled.data", nprocs, progress)


def shear_packing(preset, materials, seed, removal, settled_data, out_dir, nprocs=1, progress=None):
    variables = dict(
        _material_vars(materials, preset),
        seed=seed,
        remove=removal,
        Vs=preset.velocity_mps,
        gamma=preset.gamma,
        ungamma=preset.gamma,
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
        "deck": str(deck),
        "deck_text": Path(deck).read_text(),
        "contact_model_text": engines.deck_path(engines.get("lammps").contact_model).read_text(),
        "variables": {k: str(v) for k, v in variables.items()},
    }
    done = out_dir / "run.json"
    if product.exists() and done.exists() and read_json(done).get("inputs") == record:
        if product.suffix != ".txt" or "end" in engines.read_status(product):
            return read_json(done)["wall_time_s"]
    done.unlink(missing_ok=True)
    wall = engines.get("lammps").run(deck, variables, out_dir, ranks=nprocs, progress=progress)
    write_json(done, {"inputs": record, "wall_time_s": wall})
    return wall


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


def states_of_packing(name, run_dir, preset):
    """One packing's states: strain from the deck's strain.txt (exact to the DEM step), stress - sigma0 and
    density from the dumps (eq 7, the post-processor), A's, branches."""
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
    )
    cs = read_csv(run_dir / "post" / "cell_states.csv")  # its strains: dump-integrated, kept for comparison
    step = cs["timestep"]
    strain = deck_strains(run_dir / "strain.txt", step)
    stress_total = np.column_stack([cs[c] for c in STRESS_COLUMNS])
    sigma0 = stress_total[0]
    stress = stress_total - sigma0
    branch = np.where(step >= geometry["unloading"], "unloading", "loading")
    stage = np.where(
        step >= geometry["unloading"], "unloading", np.where(step >= geometry["loading"], "shear", "compression")
    )
    t_load = (step - geometry["loading"]) * geometry["dt"]
    t_unload = (step - geometry["unloading"]) * geometry["dt"]
    v = preset.velocity_mps
    shear_disp = np.where(
        stage == "compression",
        0.0,
        np.where(
            stage == "shear",
            v * t_load,
            v * (geometry["unloading"] - geometry["loading"]) * geometry["dt"] - v * t_unload,
        ),
    )
    a, cond = solve_states(strain, stress)
    n = len(step)
    rows = {
        "packing": np.full(n, name),
        "branch": branch,
        "stage": stage,
        "time_s": (step - step[0]) * geometry["dt"],
        "shear_disp_m": shear_disp,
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
    return rows, geometry, stress_total


def _concat(tables):
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in tables[0]}


def _bar(desc, position):
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit="step", position=position, leave=False, dynamic_ncols=True)

    def update(step):
        bar.update(max(0, step - bar.n))

    return bar, update


def calibrate(
    preset="quick",
    packings=tuple(PACKINGS),
    out_dir="calibration",
    materials=None,
    seed=12345,
    jobs=2,
    nprocs=1,
    progress=True,
    overrides=None,
):
    """Run the shear cell for each packing, solve the A's at every state, fit and write the law.

    Writes out_dir/states.csv, law.json, summary.json and figures; returns the summary dict.
    """
    from hybridgran import __version__
    from hybridgran.config.materials import load_materials
    from hybridgran.constitutive.fit import ILL_CONDITIONED, fit_law
    from hybridgran.constitutive.lawfile import Law

    if preset not in PRESETS:
        raise InputError(f"--preset {preset!r}: allowed {sorted(PRESETS)}")
    lammps = engines.get("lammps")
    cfg = replace(PRESETS[preset], **(overrides or {}))
    unknown = [p for p in packings if p not in PACKINGS]
    if unknown or not packings:
        raise InputError(f"--packing {','.join(packings)}: allowed values {list(PACKINGS)}")
    materials = materials if materials is not None else load_materials()
    out_dir = output_folder(out_dir)
    start = time.perf_counter()
    show = progress and progress_wanted()

    def run_with_bar(fn, desc, position, *args):
        bar, update = _bar(desc, position) if show else (None, None)
        try:
            return fn(*args, progress=update)
        finally:
            if bar is not None:
                bar.close()

    lammps_time = run_with_bar(
        lambda progress: settle_bed(cfg, materials, seed, out_dir / "settle", nprocs, progress=progress),
        "settling bed",
        0,
    )
    settled = out_dir / "settle" / "settled.data"

    def one(item):
        i, name = item
        return run_with_bar(
            lambda progress: shear_packing(
                cfg, materials, seed + 1 + i, PACKINGS[name], settled, out_dir / name, nprocs, progress=progress
            ),
            f"shear {name}",
            i,
        )

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        lammps_time += sum(pool.map(one, enumerate(packings)))

    tables, per_packing = [], {}
    for name in packings:
        rows, geometry, stress_total = states_of_packing(name, out_dir / name, cfg)
        tables.append(rows)
        per_packing[name] = _packing_summary(rows, geometry, stress_total, cfg, materials)
    states = _concat(tables)
    strain = np.column_stack([states[c] for c in STRAIN_COLUMNS])
    stress = np.column_stack([states[c] for c in STRESS_COLUMNS])
    weight = (np.linalg.norm(strain, axis=1) > 0).astype(float)  # state 0 of each packing is the reference
    # A1, A2 from the oedometric compression path; at constant sigmaN the shear path's normal stresses
    # are set by the load, not by eqs 1-3, so they only inform A3 (they are down-weighted, not dropped)
    normal_weight = weight * np.where(states["stage"] == "compression", 1.0, SHEAR_PATH_NORMAL_WEIGHT)
    provenance = {
        "hybridgran_version": __version__,
        "lammps_version": lammps.version(),
        "preset": asdict(cfg),
        "packings": list(packings),
        "seed": seed,
        "materials": materials.as_dict(),
        "stress_reference": "sigma - sigma0, sigma0 = cell stress of the settled state (state 0)",
        "strain_reference": "integrated from the settled state (state 0)",
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    law_data = fit_law(
        strain,
        stress,
        states["bulk_density_kgm3"],
        states["branch"],
        weight=weight,
        normal_weight=normal_weight,
        provenance=provenance,
        description=f"A1..A6 fitted to the DEM shear cell, preset {preset}",
    )
    law = Law(law_data)
    law.save(out_dir / "law.json")
    write_csv(out_dir / "states.csv", states)
    n_ill = int(np.count_nonzero((states["cond_normal"] > ILL_CONDITIONED) | (states["cond_shear"] > ILL_CONDITIONED)))
    summary = {
        "preset": preset,
        "packings": per_packing,
        "n_states": len(states["time_s"]),
        "n_ill_conditioned_states": n_ill,
        "ill_conditioned_threshold": ILL_CONDITIONED,
        "n_particles": {k: v["n_particles"] for k, v in per_packing.items()},
        "wall_time_s": time.perf_counter() - start,
        "lammps_time_s": lammps_time,
        "fit_residuals": law_data["fit_residuals"],
        "law": str(out_dir / "law.json"),
        "materials": materials.as_dict(),
        "contact_model": engines.contact_model(
            "lammps", _material_vars(materials, cfg), out_dir / "settle" / lammps.log_name
        ),
        "lammps_version": lammps.version(),
    }
    from hybridgran.io.figures import plot_calibration

    summary["figures"] = plot_calibration(states, law, out_dir)
    write_json(out_dir / "summary.json", summary)
    return summary


def _packing_summary(rows, geometry, stress_total, cfg, materials):
    shear = rows["stage"] == "shear"
    p_total = np.linalg.norm(stress_total[:, :3], axis=1)
    late = shear & (rows["shear_disp_m"] > 0.5 * cfg.gamma * geometry["gap"])
    tau_over_p = np.abs(stress_total[late, 5]) / p_total[late] if np.any(late) else np.array([np.nan])
    friction = np.abs(stress_total[late, 5]) / stress_total[late, 2] if np.any(late) else np.array([np.nan])
    return {
        "packing_fraction_initial": float(rows["packing_fraction"][0]),
        "packing_fraction_sheared_start": float(rows["packing_fraction"][np.argmax(shear)]) if np.any(shear) else None,
        "bulk_density_initial_kgm3": float(rows["bulk_density_kgm3"][0]),
        "n_particles": int(geometry["natoms"]),
        "gap_m": geometry["gap"],
        "inertial_number": inertial_number(
            cfg.velocity_mps, geometry["gap"], materials.diameter_m, cfg.sigma_n_Pa, materials.density_kgm3
        ),
        "steady_tau_over_P": float(np.mean(tau_over_p)),
        "steady_friction_tau_over_szz": float(np.mean(friction)),
    }
