"""A calibration: every shear-cell run of a preset (:func:`hybridgran.dem.shearcell.cases_of`), their
states, the law fitted on all normal stresses but the held-out one and tested on it, and mu(I) from the
steady-flow runs -> states.csv, mu_i_points.csv, law.json, summary.json and figures."""

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, replace

import numpy as np

from hybridgran import engines
from hybridgran.dem import shearcell
from hybridgran.dem.shearcell import PACKINGS, PRESETS, STRAIN_COLUMNS, STRESS_COLUMNS
from hybridgran.errors import InputError
from hybridgran.io.console import progress_wanted
from hybridgran.io.files import output_folder, write_csv, write_json

MU_I_SUMMARY = ("mu_s", "mu_2", "I0", "phi_max", "b_phi", "relative_rms", "phi_rms", "determined")


def calibrate(
    preset="quick",
    packings=None,
    out_dir="calibration",
    materials=None,
    seed=12345,
    jobs=2,
    nprocs=1,
    progress=True,
    overrides=None,
):
    """Run the preset's shear-cell cases, fit and test the law, fit mu(I); write out_dir; return the summary.

    packings: a subset of the preset's (default: all); a finished run in out_dir is reused (resume).
    """
    from hybridgran.config.materials import load_materials

    if preset not in PRESETS:
        raise InputError(f"--preset {preset!r}: allowed {sorted(PRESETS)}")
    cfg = replace(PRESETS[preset], **(overrides or {}))
    packings = tuple(packings or cfg.packings)
    unknown = [p for p in packings if p not in PACKINGS]
    if unknown or not packings:
        raise InputError(f"--packing {','.join(packings)}: allowed values {list(PACKINGS)}")
    cfg = replace(cfg, packings=packings)
    materials = materials if materials is not None else load_materials()
    out_dir = output_folder(out_dir)
    start = time.perf_counter()
    cases = shearcell.cases_of(cfg, materials)
    lammps_time = _run_all(cfg, cases, materials, seed, out_dir, jobs, nprocs, progress and progress_wanted())

    runs = [(case, *shearcell.states_of_case(case, out_dir / case.name)) for case in cases]
    states = _concat([rows for case, rows, *_ in runs if case.path != "steady" and len(rows["time_s"]) > 1])
    states["heldout"] = np.asarray(states["normal_stress_Pa"]) == cfg.heldout_stress_Pa
    mu_points = _mu_i_points(runs, materials)
    law, law_data, heldout = _fit_and_test(states, mu_points, cfg, materials, seed)
    law.save(out_dir / "law.json")
    write_csv(out_dir / "states.csv", states)
    write_csv(out_dir / "mu_i_points.csv", mu_points)
    summary = {
        "preset": preset,
        "cases": {
            case.name: _case_summary(case, rows, geometry, total, materials) for case, rows, geometry, total, _ in runs
        },
        "n_states": len(states["time_s"]),
        "n_states_heldout": int(np.count_nonzero(states["heldout"])),
        "heldout_stress_Pa": cfg.heldout_stress_Pa,
        "n_particles": {case.name: int(geometry["natoms"]) for case, _, geometry, *_ in runs},
        "wall_time_s": time.perf_counter() - start,
        "lammps_time_s": lammps_time,
        "fit_residuals": law_data["fit_residuals"],
        "fit_residuals_by_path": heldout["by_path"],
        "stress_level_test": heldout["stress_level_test"],
        "noise_floor": _noise_floor(states),
        "mu_i": {k: law_data["mu_i"][k] for k in MU_I_SUMMARY} if "mu_i" in law_data else None,
        "dilatancy": {k: v for k, v in law_data.get("dilatancy", {}).items() if k != "points"} or None,
        "law_density_range_kgm3": law_data["valid_range"]["bulk_density_kgm3"],
        "law": str(out_dir / "law.json"),
        "materials": materials.as_dict(),
        "contact_model": engines.contact_model(
            "lammps", shearcell.material_vars(materials), out_dir / "settle_settled" / engines.get("lammps").log_name
        ),
        "lammps_version": engines.get("lammps").version(),
    }
    from hybridgran.io.figures import plot_calibration

    summary["figures"] = plot_calibration(states, law, out_dir, mu_points)
    write_json(out_dir / "summary.json", summary)
    return summary


def _run_all(cfg, cases, materials, seed, out_dir, jobs, nprocs, show):
    """Settle the beds the cases need, then run the cases (longest first); return the LAMMPS wall time."""
    beds = sorted({PACKINGS[c.packing][0] for c in cases})
    pool = ThreadPoolExecutor(max_workers=max(1, jobs))
    with pool:
        wall = sum(
            pool.map(
                lambda bed: _with_bar(
                    show,
                    f"settle {bed}",
                    lambda p: shearcell.settle_bed(cfg, materials, bed, seed, out_dir / f"settle_{bed}", nprocs, p),
                ),
                beds,
            )
        )
        removal_seed = {name: seed + 1 + i for i, name in enumerate(PACKINGS)}  # one removal per packing

        def one(case):
            data = out_dir / f"settle_{PACKINGS[case.packing][0]}" / "settled.data"
            return _with_bar(
                show,
                case.name,
                lambda p: shearcell.run_case(
                    cfg, case, materials, removal_seed[case.packing], data, out_dir / case.name, nprocs, p
                ),
            )

        by_cost = sorted(cases, key=lambda c: -c.strain * (2 if c.unload else 1) / c.velocity_mps)
        wall += sum(pool.map(one, by_cost))
    return wall


def _with_bar(show, desc, fn):
    if not show:
        return fn(None)
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit="step", leave=False, dynamic_ncols=True)
    try:
        return fn(lambda step: bar.update(max(0, step - bar.n)))
    finally:
        bar.close()


def _concat(tables):
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in tables[0]}


def _arrays(states, sel=None):
    """(strain, stress - sigma0, sigma0, bulk density, branch) of the selected states."""
    sel = np.ones(len(states["time_s"]), bool) if sel is None else sel
    strain = np.column_stack([states[c] for c in STRAIN_COLUMNS])[sel]
    stress = np.column_stack([states[c] for c in STRESS_COLUMNS])[sel]
    sigma0 = np.column_stack([states["s0" + c[1:]] for c in STRESS_COLUMNS])[sel]
    return strain, stress, sigma0, np.asarray(states["bulk_density_kgm3"])[sel], np.asarray(states["branch"])[sel]


def _fit_and_test(states, mu_points, cfg, materials, seed):
    """The law fitted on the states not held out, with and without the stress-level extension; the
    residuals of each on the held-out states, per branch and path. The law kept is the extension's
    wherever the fitted states span several normal stresses: its exponent is chosen on them (the
    training residual, 0 among the exponents tried, which is the law without it). The held-out
    states only test the choice (``stress_level_test`` reports both): they never make it."""
    from hybridgran.constitutive.fit import fit_dilatancy, fit_mu_i
    from hybridgran.constitutive.lawfile import Law

    train = ~np.asarray(states["heldout"]) & (np.linalg.norm(_arrays(states)[0], axis=1) > 0)  # state 0: the reference
    strain, stress, sigma0, rho, branch = _arrays(states, train)
    mu_i = fit_mu_i(mu_points) if len(mu_points["mu"]) >= 3 else None
    dilatancy = _dilatancy_points(states)
    dilatancy = fit_dilatancy(dilatancy) if len(set(dilatancy["packing_fraction"].tolist())) >= 3 else None
    trials = {}
    for level in (False, True) if len(set(np.asarray(states["normal_stress_Pa"]).tolist())) > 1 else (False,):
        data = _fit_law(strain, stress, sigma0, rho, branch, level, cfg, materials, seed)
        if mu_i is not None:
            data["mu_i"] = mu_i
        if dilatancy is not None:
            data["dilatancy"] = dilatancy
        law = Law(data)
        trials[level] = (law, data, _residuals(law, states))
    level = True in trials
    law, data, by_path = trials[level]
    for name, groups in data["fit_residuals"].items():
        for group in groups:
            groups[group]["relative_rms_heldout"] = by_path.get(f"heldout.all.{name}.{group}")
            groups[group]["relative_to_stress_heldout"] = by_path.get(f"heldout.all.{name}.{group}.of_stress")
    collapse = {
        "question": "do A1..A6 of (scalar strain, bulk density) alone predict a held-out normal stress?",
        "heldout_stress_Pa": cfg.heldout_stress_Pa,
        "without_stress_level": {k: v for k, v in trials[False][2].items() if k.startswith("heldout.all")},
        "with_stress_level": {
            k: v for k, v in trials.get(True, ({}, {}, {}))[2].items() if k.startswith("heldout.all")
        },
        "stress_level": trials.get(True, ({}, {}, {}))[1].get("stress_level"),
        "kept": "with_stress_level" if level else "without_stress_level",
    }
    return law, data, {"by_path": by_path, "stress_level_test": collapse}


def _fit_law(strain, stress, sigma0, rho, branch, level, cfg, materials, seed):
    from hybridgran import __version__
    from hybridgran.constitutive.fit import fit_law

    provenance = {
        "hybridgran_version": __version__,
        "lammps_version": engines.get("lammps").version(),
        "preset": asdict(cfg),
        "seed": seed,
        "materials": materials.as_dict(),
        "stress_reference": "sigma - sigma0, sigma0 = cell stress at the start of the load path (compressed to sigmaN)",
        "strain_reference": "from the start of the load path, the deck's face-grain displacements",
        "heldout": f"states at sigmaN = {cfg.heldout_stress_Pa} Pa are not fitted (the test set)",
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    # each state's misfit relative to its confining stress: the states span 9 x in sigmaN, and an
    # unweighted fit would be the 900 Pa states' fit
    weight = 1.0 / np.linalg.norm(sigma0[:, :3], axis=1) ** 2
    return fit_law(
        strain,
        stress,
        rho,
        branch,
        sigma0=sigma0,
        stress_level=level,
        weight=weight,
        provenance=provenance,
        description=f"A1..A6 fitted to the DEM shear cell, preset {cfg.name}",
    )


def _residuals(law, states):
    """Relative RMS of the law's stress change against the DEM's, per fitted/held-out set, path, branch and
    group ("<set>.<path>.<branch>.<group>"); for the normal stresses also against the whole stress
    sigma0 + change (key suffix ".of_stress"), the scale a continuum run sees."""
    from hybridgran.constitutive.fit import relative_rms

    out = {}
    for held in (True, False):
        for path in ("all", "shear", "lateral"):
            for name in ("loading", "unloading"):
                sel = (np.asarray(states["heldout"]) == held) & (np.asarray(states["branch"]) == name)
                if path != "all":
                    sel &= np.asarray(states["path"]) == path
                if np.count_nonzero(sel) < 2:
                    continue
                s, t, s0, r, _ = _arrays(states, sel)
                pred = law.stress(s, r, name, s0)
                key = f"{'heldout' if held else 'fitted'}.{path}.{name}"
                out[f"{key}.normal"] = relative_rms(pred[:, :3], t[:, :3])
                out[f"{key}.shear"] = relative_rms(pred[:, 3:], t[:, 3:])
                out[f"{key}.normal.of_stress"] = relative_rms(pred[:, :3], t[:, :3], reference=t[:, :3] + s0[:, :3])
    return out


def _noise_floor(states):
    """Per path: the RMS of the cell's sigma_zz about the plate's load sigmaN (which the cell must carry in
    static balance) over the RMS of the normal stress changes fitted: the relative RMS that the DEM's own
    fluctuations leave to any law of the mean response."""
    szz = np.asarray(states["szz_Pa"]) + np.asarray(states["s0zz_Pa"])
    out = {}
    for path in sorted(set(np.asarray(states["path"]).tolist())):
        sel = np.asarray(states["path"]) == path
        target = np.column_stack([states[c] for c in STRESS_COLUMNS[:3]])[sel]
        deviation = szz[sel] - np.asarray(states["normal_stress_Pa"])[sel]
        out[f"{path}.normal"] = float(np.sqrt(np.mean(deviation**2)) / np.sqrt(np.mean(target**2)))
    return out


def _dilatancy_points(states):
    """Per simple-shear run: beta = -d(eps_zz)/d|gamma_zx| (dilation positive), the least-squares slope
    over its loading states, at the run's mean packing over them."""
    rows = {k: [] for k in ("case", "normal_stress_Pa", "packing_fraction", "dilatancy")}
    path, stage, case = (np.asarray(states[k]) for k in ("path", "stage", "case"))
    for name in sorted(set(case[path == "shear"].tolist())):
        sel = (case == name) & (stage == "loading")
        if np.count_nonzero(sel) < 3:
            continue
        slope = np.polyfit(np.abs(np.asarray(states["gzx"])[sel]), -np.asarray(states["ezz"])[sel], 1)[0]
        rows["case"].append(name)
        rows["normal_stress_Pa"].append(float(np.asarray(states["normal_stress_Pa"])[sel][0]))
        rows["packing_fraction"].append(float(np.mean(np.asarray(states["packing_fraction"])[sel])))
        rows["dilatancy"].append(float(slope))
    return {k: np.asarray(v) for k, v in rows.items()}


def _mu_i_points(runs, materials):
    """Steady mu = tau_zx / sigma_zz (contact + kinetic stress) and packing against the inertial number
    measured in the cell, I = |d gzx / dt| d / sqrt(sigma_zz / rho_p), over the second half of each steady
    run's shearing (past the peak friction of gamma ~ 0.05-0.1)."""
    rows = {k: [] for k in ("case", "normal_stress_Pa", "plate_speed_mps", "inertial_number", "mu", "packing_fraction")}
    for case, states, _geometry, total, kinetic in runs:
        if case.path != "steady":
            continue
        loading = np.asarray(states["stage"]) == "loading"
        t = np.asarray(states["time_s"])[loading]
        late = t >= t[0] + 0.5 * (t[-1] - t[0])
        stress = (total + kinetic)[loading][late]
        gzx = np.asarray(states["gzx"])[loading][late]
        rate = abs(np.polyfit(t[late], gzx, 1)[0])
        szz = float(np.mean(stress[:, 2]))
        rows["case"].append(case.name)
        rows["normal_stress_Pa"].append(case.sigma_n_Pa)
        rows["plate_speed_mps"].append(case.velocity_mps)
        rows["inertial_number"].append(rate * materials.diameter_m / np.sqrt(szz / materials.density_kgm3))
        rows["mu"].append(float(np.mean(np.abs(stress[:, 5]))) / szz)
        rows["packing_fraction"].append(float(np.mean(np.asarray(states["packing_fraction"])[loading][late])))
    return {k: np.asarray(v) for k, v in rows.items()}


def _case_summary(case, rows, geometry, total, materials):
    loaded = np.asarray(rows["stage"]) == "loading"
    late = (
        loaded & (np.asarray(rows["time_s"]) >= np.median(np.asarray(rows["time_s"])[loaded]))
        if np.any(loaded)
        else loaded
    )
    friction = np.abs(total[late, 5]) / total[late, 2] if np.any(late) else np.array([np.nan])
    tau_over_p = (
        np.abs(total[late, 5]) / np.linalg.norm(total[late, :3], axis=1) if np.any(late) else np.array([np.nan])
    )
    return {
        "packing": case.packing,
        "path": case.path,
        "normal_stress_Pa": case.sigma_n_Pa,
        "plate_speed_mps": case.velocity_mps,
        "packing_fraction_initial": float(rows["packing_fraction"][0]),
        "packing_fraction_loaded_start": float(rows["packing_fraction"][np.argmax(loaded)]) if np.any(loaded) else None,
        "bulk_density_initial_kgm3": float(rows["bulk_density_kgm3"][0]),
        "n_particles": int(geometry["natoms"]),
        "gap_m": geometry["gap"],
        "inertial_number": shearcell.inertial_number(
            case.velocity_mps, geometry["gap"], materials.diameter_m, case.sigma_n_Pa, materials.density_kgm3
        ),
        "late_loading_friction_tau_over_szz": float(np.mean(friction)),
        "late_loading_tau_over_P": float(np.mean(tau_over_p)),
    }
