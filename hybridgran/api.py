"""The Python API: the ``hybridgran`` commands as functions that return their results as arrays.

``import hybridgran as hg`` then ``hg.calibrate``, ``hg.collapse``, ``hg.crosscheck``, ``hg.report``
and ``hg.run`` do what the subcommands of the same names do, write the same files, and raise the
same one-line errors (:class:`~hybridgran.errors.InputError` naming the argument). Units are SI
throughout (m, s, kg, Pa). This module imports only numpy: the solvers and engines load when a
function runs.
"""

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridgran.errors import InputError

SHEAR_PACKINGS = ("dense", "settled", "remove5", "remove7")  # hybridgran.dem.shearcell.PACKINGS
PATH_TYPES = (str, os.PathLike)


# ---- results ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Profiles:
    """The free-surface profiles h(x) of a collapse run (profiles.csv): one row per output time and bin.

    ``time_s``, ``x_m``, ``height_m``: the file's columns, (N,) each, in its order; x from the wall
    that stays (one-sided) or from the centre line (two-sided). :attr:`times` lists the output times,
    :meth:`at` gives one profile, :attr:`final` the last.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    height_m: np.ndarray

    @classmethod
    def read(cls, path):
        from hybridgran.io.files import read_csv

        columns = read_csv(path)
        return cls(columns["time_s"], columns["x_m"], columns["height_m"])

    @property
    def times(self):
        """The output times, s, sorted (T,)."""
        return np.unique(self.time_s)

    def at(self, t):
        """(x, h) in m at the output time closest to ``t`` (s), sorted by x."""
        times = self.times
        sel = self.time_s == times[np.argmin(np.abs(times - t))]
        order = np.argsort(self.x_m[sel], kind="stable")
        return self.x_m[sel][order], self.height_m[sel][order]

    @property
    def final(self):
        """(x, h) in m of the last output time."""
        return self.at(self.times[-1])

    def as_dict(self):
        """{time_s: (x, h)} for every output time."""
        return {float(t): self.at(t) for t in self.times}

    def columns(self):
        return {"time_s": self.time_s, "x_m": self.x_m, "height_m": self.height_m}


@dataclass(frozen=True)
class Particles:
    """The granular particles at the end of an SPH run (``time_s``), in their initial order.

    positions (N, dim) m as (x, z) in 2-D or (x, y, z) in 3-D, z up from the floor; velocities
    (N, dim) m/s; packing_fraction (N,); mass (N,) kg (2-D: over the channel depth).
    """

    time_s: float
    positions: np.ndarray
    velocities: np.ndarray
    packing_fraction: np.ndarray
    mass: np.ndarray

    def __len__(self):
        return len(self.positions)


@dataclass(frozen=True)
class CollapseResult:
    """A collapse run (SPH or DEM): ``summary`` (summary.json as a dict), ``profiles``
    (:class:`Profiles`), ``particles`` (:class:`Particles`; None for a DEM cross-check) and ``path``
    (the output folder; None when the run went to a temporary folder, now removed)."""

    summary: dict
    profiles: Profiles
    particles: Particles = None
    path: Path = None

    @classmethod
    def read(cls, folder, particles=None, keep_path=True):
        from hybridgran.io.files import read_json

        folder = Path(folder)
        return cls(
            read_json(folder / "summary.json"),
            Profiles.read(folder / "profiles.csv"),
            particles,
            folder if keep_path else None,
        )

    def write(self, folder):
        """Write summary.json and profiles.csv into ``folder`` (a run folder :func:`report` reads); return it."""
        from hybridgran.io.files import write_csv, write_json

        folder = Path(folder)
        write_json(folder / "summary.json", self.summary)
        write_csv(folder / "profiles.csv", self.profiles.columns())
        return folder


@dataclass(frozen=True)
class CalibrationResult:
    """A shear-cell calibration: ``law`` (:class:`~hybridgran.constitutive.lawfile.Law`), ``states``
    (states.csv as {column: array}: strains, stresses in Pa, bulk density in kg/m^3, A1..A6 per
    state), ``summary`` (summary.json as a dict) and ``path`` (the output folder)."""

    law: object
    states: dict
    summary: dict
    path: Path


# ---- argument checks ----------------------------------------------------------------------------
def _kind(value):
    return f"{value!r} ({type(value).__name__})"


def _scene_arg(scene):
    """``scene`` as load_scene / resolve_scene take it: a name or path (str) or a Scene."""
    from hybridgran.config.scene import Scene, builtin_scenes

    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, PATH_TYPES):
        return os.fspath(scene)
    raise InputError(
        f"scene: expected a built-in scene name ({', '.join(builtin_scenes())}), a scene TOML path "
        f"or a Scene from hybridgran.load_scene, got {_kind(scene)}"
    )


def _overrides_arg(overrides):
    if overrides is None:
        return {}
    if not isinstance(overrides, dict):
        raise InputError(
            f"overrides: expected a dict {{'section.key': value}}, e.g. {{'sph.t_end_s': 0.05}}, got {_kind(overrides)}"
        )
    return dict(overrides)


def _load_scene(scene, overrides):
    """The validated Scene: a Scene's own values (or the file's) with ``overrides`` on top."""
    from hybridgran.config.scene import Scene, load_scene

    scene = _scene_arg(scene)
    overrides = _overrides_arg(overrides)
    if isinstance(scene, Scene):
        return load_scene(scene.source, {**scene.values, **overrides}) if overrides else scene
    return load_scene(scene, overrides)


def _law_arg(law):
    from hybridgran.constitutive.lawfile import Law

    if law is None or isinstance(law, (Law, *PATH_TYPES)):
        return law
    raise InputError(
        f"law: expected a law JSON path, a hybridgran.Law or None (the packaged default law), got {_kind(law)}"
    )


def _materials_arg(materials):
    from hybridgran.config.materials import Materials, load_materials

    if isinstance(materials, Materials):
        return materials
    if materials is None or isinstance(materials, PATH_TYPES):
        return load_materials(materials)
    raise InputError(
        f"materials: expected a materials TOML path, a Materials or None (the packaged glass "
        f"beads), got {_kind(materials)}"
    )


def _count_arg(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name}: expected a whole number >= 1, got {_kind(value)}")
    return int(value)


def _folder_arg(name, value):
    if not isinstance(value, PATH_TYPES):
        raise InputError(f"{name}: expected a folder path, got {_kind(value)}")
    return Path(value)


def _engine_arg(engine):
    from hybridgran.engines import check_name

    return check_name(engine)


# ---- the commands -------------------------------------------------------------------------------
def calibrate(
    preset="quick",
    packings=SHEAR_PACKINGS,
    out="calibration",
    materials=None,
    seed=12345,
    jobs=2,
    ranks=1,
    progress=False,
):
    """Run the DEM shear cell (LAMMPS) for each initial packing and fit the A1..A6 law (``hybridgran calibrate``).

    Parameters
    ----------
    preset : 'quick' (CI-sized, a few minutes on 2 cores) or 'paper' (the paper's protocol, Vs = 1 mm/s).
    packings : initial packings, any of 'dense', 'settled', 'remove5', 'remove7' (a sequence or a comma list).
    out : output folder (states.csv, law.json, summary.json, figures, the LAMMPS runs).
    materials : materials TOML path, a Materials, or None for the packaged glass beads.
    seed : RNG seed of grain placement, sizes and removal.
    jobs : shear-cell runs at the same time (one LAMMPS run each).
    ranks : MPI ranks per LAMMPS run; jobs x ranks should not exceed the cores.
    progress : show progress bars.

    Returns
    -------
    CalibrationResult with the fitted ``law``, the per-state ``states`` arrays, ``summary``, ``path``.
    Raises InputError for a bad argument, EngineError when LAMMPS is missing or fails.
    """
    from hybridgran.constitutive.lawfile import Law
    from hybridgran.dem.calibration import calibrate as run_calibration
    from hybridgran.io.files import read_csv, read_json

    if isinstance(packings, str):
        packings = packings.split(",")
    if not isinstance(packings, (list, tuple)) or not all(isinstance(p, str) for p in packings):
        raise InputError(f"packings: expected names from {list(SHEAR_PACKINGS)}, got {_kind(packings)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed: expected a whole number, got {_kind(seed)}")
    out = _folder_arg("out", out)
    summary = run_calibration(
        preset,
        tuple(p.strip() for p in packings if p.strip()),
        out,
        materials=_materials_arg(materials),
        seed=int(seed),
        jobs=_count_arg("jobs", jobs),
        nprocs=_count_arg("ranks", ranks),
        progress=progress,
    )
    return CalibrationResult(
        Law.load(summary["law"]), read_csv(out / "states.csv"), read_json(out / "summary.json"), out
    )


def collapse(
    scene="one-sided",
    law=None,
    overrides=None,
    out=None,
    materials=None,
    resume=False,
    overwrite=False,
    keep_checkpoint=False,
    progress=False,
):
    """Run an SPH collapse (``hybridgran collapse``): settle the bed, remove the scene's walls, run to rest
    or ``sph.t_end_s``.

    Parameters
    ----------
    scene : a built-in scene name ('one-sided', 'two-sided'), a scene TOML path, or a Scene
        (:func:`hybridgran.load_scene`).
    law : a law JSON path (from :func:`calibrate`), a Law, or None for the packaged default law.
    overrides : {'section.key': value} on top of the scene, e.g. {'sph.t_end_s': 0.05, 'sph.spacing_m': 0.004}
        (the CLI's ``--set``; keys and units as in the scene schema).
    out : output folder (summary.json, profiles.csv, VTU frames, figures, checkpoints); None runs in a
        temporary folder that is removed afterwards (the result still holds summary, profiles, particles).
    materials : materials TOML path, a Materials, or None for the packaged glass beads.
    resume : continue from ``out``/checkpoint.npz (needs ``out``).
    overwrite : replace an earlier collapse run in ``out`` (its own files only; without it such a folder
        is refused).
    keep_checkpoint : leave ``out``/checkpoint.npz when the run finishes (else removed).
    progress : show a progress bar.

    Returns
    -------
    CollapseResult: ``summary`` (runout_m, final_height_m, angle_of_repose_deg, n_particles, ...), ``profiles``
    (h(x) at each output time), ``particles`` (the final state) and ``path``. The files are those of the CLI
    run of the same scene. Raises InputError for a bad argument, InstabilityError on a blow-up (the frames
    written so far and summary.json stay in ``out``).
    """
    from hybridgran.sph.run import run_collapse

    scene = _load_scene(scene, overrides)
    law = _law_arg(law)
    materials = _materials_arg(materials)
    if resume and out is None:
        raise InputError("resume: needs out, the folder of the run to continue")
    final = {}
    if out is None:
        with tempfile.TemporaryDirectory(prefix="hybridgran-collapse-") as tmp:
            run_collapse(scene, law=law, materials=materials, out_dir=Path(tmp), progress=progress, final_state=final)
            return CollapseResult.read(tmp, Particles(**final), keep_path=False)
    out = _folder_arg("out", out)
    run_collapse(
        scene,
        law=law,
        materials=materials,
        out_dir=out,
        resume=bool(resume),
        overwrite=bool(overwrite),
        keep_checkpoint=bool(keep_checkpoint),
        progress=progress,
        final_state=final,
    )
    return CollapseResult.read(out, Particles(**final))


def crosscheck(
    engine="lammps",
    scene="one-sided",
    preset="quick",
    overrides=None,
    out="crosscheck",
    materials=None,
    ranks=1,
    overwrite=False,
):
    """Run the same collapse directly in DEM (``hybridgran crosscheck``), written in the SPH run's formats.

    Parameters
    ----------
    engine : 'lammps' or 'liggghts'.
    scene : a built-in scene name, a scene TOML path or a Scene.
    preset : 'quick' (the scene at half size, 1.5 mm grains) or 'full' (the scene's size, 1 mm grains).
    overrides : {'section.key': value} on top of the preset, e.g. {'dem.t_end_s': 0.5}.
    out : output folder (summary.json, profiles.csv, VTU frames, figures; the engine's files in out/dem).
    materials : materials TOML path, a Materials, or None for the packaged glass beads.
    ranks : MPI ranks of the engine run.
    overwrite : replace an earlier cross-check in ``out`` (its own files only; without it such a folder
        is refused).

    Returns
    -------
    CollapseResult with ``summary``, ``profiles`` and ``path`` (``particles`` is None).
    Raises InputError for a bad argument, EngineError when the engine is missing or fails.
    """
    from hybridgran.dem.collapse import run_crosscheck

    out = _folder_arg("out", out)
    run_crosscheck(
        _engine_arg(engine),
        _scene_arg(scene),
        preset,
        _overrides_arg(overrides),
        out,
        materials=_materials_arg(materials),
        nprocs=_count_arg("ranks", ranks),
        overwrite=bool(overwrite),
    )
    return CollapseResult.read(out)


def report(runs, out="report"):
    """Compare collapse runs in one HTML report (``hybridgran report``): profiles overlaid, runout, final
    height, angle of repose, L2 profile differences, published experiments.

    Parameters
    ----------
    runs : run folders and/or CollapseResults (one, or a list). A result whose folder was temporary
        (``path`` None) is first written to out/runs/.
    out : report folder.

    Returns
    -------
    Path of report.html.
    """
    from hybridgran.reporting.html import build_report

    out = _folder_arg("out", out)
    items = [runs] if isinstance(runs, (CollapseResult, *PATH_TYPES)) else runs
    if not isinstance(items, (list, tuple)):
        raise InputError(f"runs: expected run folders or CollapseResults (one or a list), got {_kind(runs)}")
    folders = []
    for i, item in enumerate(items, start=1):
        if isinstance(item, CollapseResult):
            folders.append(
                item.path
                if item.path is not None
                else item.write(out / "runs" / f"{i}-{item.summary['engine']}-{item.summary['scene']}")
            )
        elif isinstance(item, PATH_TYPES):
            folders.append(Path(item))
        else:
            raise InputError(f"runs[{i - 1}]: expected a run folder or a CollapseResult, got {_kind(item)}")
    return build_report(folders, out)


def run(out="hybridgran_run", scene="one-sided", engine="lammps"):
    """The whole pipeline (``hybridgran run``): quick calibration -> SPH collapse with the fitted law ->
    quick DEM cross-check -> report, each stage in its own folder under ``out``.

    scene: a built-in scene name, a scene TOML path or a Scene; engine: 'lammps' or 'liggghts'.
    Returns the path of report.html.
    """
    from hybridgran.config.scene import load_scene
    from hybridgran.pipeline import run_pipeline

    out = _folder_arg("out", out)
    scene = _scene_arg(scene)
    if isinstance(scene, str):
        load_scene(scene)  # a misspelt scene fails now, not after the calibration
    return run_pipeline(out, scene=scene, engine=_engine_arg(engine))
