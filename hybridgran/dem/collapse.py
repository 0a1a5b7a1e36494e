"""Direct-DEM cross-check of the collapse: the SPH scene reproduced grain by grain in LAMMPS or
LIGGGHTS, written in the SPH collapse's formats by :mod:`hybridgran.column.output`.

Grain scale. 200 um beads in the 80 x 59 x 5 mm bed are about 3.4 million grains; the cross-check
uses scaled-up grains (``[dem] grain_diameter_m``) with the materials file's density, contact
constants and size spread (a coarse-grained DEM). Every output states the grain size and count.
How the deposit converges with the grain size is measured by ``workflows/dem_grain_convergence.py``
(numbers in docs/measurements.md).

The contact model is ``lammps_inputs/granular_model.in`` (the shear cell's); its LIGGGHTS mapping
is documented in :mod:`hybridgran.engines.liggghts`.

Depth. ``[dem] depth_treatment = "walls"`` (default): frictional front and back walls ``depth_m``
apart (the paper's 5 mm channel; the side walls are part of the physics); ``"periodic"``: a
periodic depth without walls. The floor is a flat wall with the wall friction and rolling resistance.

Presets (scene overrides applied under the user's ``--set``):

* ``quick``: the scene at half size (column and floor; the same aspect ratio and 5 mm channel) with
  1.5 mm grains: the paper bed becomes 40 x 29.5 mm, about 1,750 grains, 20 grains high and 3.3
  across the depth; one to three minutes on 2 cores (2 mm grains, 2.5 across the depth, jam between
  the front and back walls).
* ``full``: the converged grain size, :data:`FULL_GRAIN_DIAMETER_M` (about 25,000 grains on the
  paper bed), run from ``workflows/dem_collapse_converged.py``.

Stages (all in the decks ``lammps_inputs/collapse.in`` and ``collapse.liggghts.in``): random
placement, settling with every wall in place, levelling at the column height, settling again, removal
of the scene's walls at t = 0, collapse until at rest (kinetic energy below 1e-4 of the potential
energy released) or ``[dem] t_end_s``. Output times are t = step * dt after the removal.

Restart (LAMMPS). The collapse runs in pieces of :data:`RESTART_INTERVAL_S`, each ending with a
restart file (``dem/restart.a`` and ``restart.b`` in turn); ``resume=True`` continues from the newest
one LAMMPS can read, and the result is the uninterrupted run's to the last bit
(tests/test_crosscheck_resume.py). LIGGGHTS cross-checks are not resumable.
"""

import math
import os
import platform
import re
import subprocess
from pathlib import Path

import numpy as np

from hybridgran import __version__, engines
from hybridgran.column import geometry
from hybridgran.column.geometry import CollapseGeometry
from hybridgran.column.output import PACKING_RANGE, PRODUCTS, CollapseRecorder
from hybridgran.config.materials import Materials, load_materials
from hybridgran.config.scene import Scene, load_scene
from hybridgran.dem.packing import (
    GRID_CELL_DIAMETERS,
    GRID_KERNEL_DIAMETERS,
    packing_grid,
    plot_grids,
    sample_grid,
    write_grids,
)
from hybridgran.errors import EngineError, InputError
from hybridgran.io.dumps import iter_frames
from hybridgran.io.figures import pyplot
from hybridgran.io.files import provenance_path
from hybridgran.io.runfiles import RunFiles, summary_of

QUICK_GRAIN_DIAMETER_M = 1.5e-3
QUICK_SCALE = 0.5  # quick: the scene's column and floor at half size, same depth
FULL_GRAIN_DIAMETER_M = 1.0e-3  # see workflows/dem_grain_convergence.py
PRESETS = {
    "quick": {"dem.grain_diameter_m": QUICK_GRAIN_DIAMETER_M},
    "full": {"dem.grain_diameter_m": FULL_GRAIN_DIAMETER_M},
}
PRESET_SCALE = {"quick": QUICK_SCALE, "full": 1.0}
SCALED_KEYS = ("column.width_m", "column.height_m", "domain.length_m")
# [dem] keys this module reads, with the defaults hybridgran.config.scene.DEM_FIELDS declares for them
DEM_DEFAULTS = {
    "grain_diameter_m": QUICK_GRAIN_DIAMETER_M,
    "depth_treatment": "walls",
    "dt_factor": 0.2,
    "t_end_s": 2.0,
    "output_interval_s": 0.01,
    "seed": 4242,
    "liggghts_rolling": "epsd2",
}
MAX_GRAINS = 2_000_000
ENGINE_FOLDER = "dem"  # the engine's own files: deck log, dumps, status lines
GRID_FILE, GRID_FIGURE = "packing_grid.npz", "packing_grid.png"
BATCH_FILES = ("crosscheck.slurm", "batch.json")  # hybridgran.dem.batch's script and inputs
OUTPUTS = (*PRODUCTS, GRID_FILE, GRID_FIGURE, ENGINE_FOLDER, *BATCH_FILES)  # what a cross-check writes
ASSUMED_PACKING = 0.55  # only to size the run before it starts (the deck's phi_settled)
# LAMMPS: restart files written in turn every RESTART_INTERVAL_S of collapse (on dump steps), so that
# `crosscheck --resume` repeats at most that much. Assumption: a few in a collapse of 1-2 s; a file is
# about 750 B a grain (310 kB for 420 grains), written beside a dump of every 0.01 s
RESTART_FILES = ("restart.a", "restart.b")
RESTART_INTERVAL_S = 0.1


# ---- inputs -------------------------------------------------------------------------------------
def resolve_scene(scene, preset="quick", overrides=None):
    """The scene as the preset runs it, with the user's overrides (``{'section.key': v}`` or
    ``['section.key=value', ...]``) on top.

    ``quick`` scales the column width, height and floor length by :data:`QUICK_SCALE` (same aspect
    ratio, same channel depth) and sets 1.5 mm grains; a length the user sets is taken as given.
    ``full`` keeps the scene's size and sets :data:`FULL_GRAIN_DIAMETER_M`.
    """
    if preset not in PRESETS:
        raise InputError(f"preset {preset!r}: unknown; presets: {sorted(PRESETS)}")
    if overrides is not None and not isinstance(overrides, dict):
        from hybridgran.config.scene import SCHEMA
        from hybridgran.config.schema import parse_overrides

        overrides = parse_overrides(list(overrides), SCHEMA)
    overrides = dict(overrides or {})
    if isinstance(scene, Scene):
        source, base = scene.source, dict(scene.values)
    else:
        source, base = scene, {}
    plain = load_scene(source, {**base, **overrides})
    merged = {**base, **PRESETS[preset]}
    scale = PRESET_SCALE[preset]
    if scale != 1.0:
        merged.update({key: plain.values[key] * scale for key in SCALED_KEYS})
    merged.update(overrides)
    return load_scene(source, merged)


def dem_settings(scene):
    """The scene's [dem] section, with :data:`DEM_DEFAULTS` for keys it does not declare."""
    return {**DEM_DEFAULTS, **dict(scene.dem)}


def check_buildable(scene, materials):
    """InputError unless the DEM engines can build ``scene`` with ``materials``' size spread."""
    d = dem_settings(scene)["grain_diameter_m"]
    d_max = d * (1.0 + materials.size_spread)
    where = f"scene {scene.name!r}"
    depth = scene.depth_m
    periodic = dem_settings(scene)["depth_treatment"] == "periodic"
    if not periodic and d_max >= depth:
        raise InputError(
            f"{where}: grain diameter {d} m (largest {d_max:.3g} m) is not smaller than the "
            f"depth {depth} m between the front and back walls; use smaller grains "
            "(--set dem.grain_diameter_m=...) or a deeper channel"
        )
    if periodic and depth < 2.0 * d_max:
        raise InputError(
            f"{where}: periodic depth {depth} m is less than two of the largest grains "
            f"({d_max:.3g} m); use smaller grains or a deeper channel"
        )
    for name, length in (("column.width_m", scene.width_m), ("column.height_m", scene.height_m)):
        if length < 4.0 * d_max:
            raise InputError(
                f"{where}: '{name}' = {length} m is less than four grains of {d_max:.3g} m; use smaller grains"
            )
    n = estimated_grains(scene, materials)
    if n > MAX_GRAINS:
        raise InputError(f"{where}: about {n:,} grains of {d} m; must be <= {MAX_GRAINS:,} (larger grains)")


def estimated_grains(scene, materials):
    """Grains in the settled column, at the packing the decks assume (the run reports the real count)."""
    d = dem_settings(scene)["grain_diameter_m"]
    v_grain = math.pi / 6.0 * d**3 * (1.0 + 1.5 * materials.size_spread**2)
    return int(round(ASSUMED_PACKING * scene.width_m * scene.height_m * scene.depth_m / v_grain))


def floor_span(scene):
    """(x_lo, x_hi) of the scene's floor, as the SPH solver lays it."""
    return geometry.floor_span(scene.width_m, scene.floor_length_m, scene.removed_walls)


def time_step(scene, materials):
    """dt = dt_factor * Rayleigh time of the smallest grain (materials.rayleigh_time_s)."""
    return dem_settings(scene)["dt_factor"] * materials.rayleigh_time_s(dem_settings(scene)["grain_diameter_m"])


def deck_variables(scene, materials, engine):
    """The ``-var`` values of the engine's deck: scene geometry, materials, numerics. No physics here."""
    dem = dem_settings(scene)
    lo, hi = floor_span(scene)
    removed = set(scene.removed_walls)
    out = {
        "col_xlo": 0.0,
        "col_xhi": scene.width_m,
        "col_h": scene.height_m,
        "depth": scene.depth_m,
        "remove_left": int("left" in removed),
        "remove_right": int("right" in removed),
        "floor_xlo": lo,
        "floor_xhi": hi,
        "periodic_y": int(dem["depth_treatment"] == "periodic"),
        "g": scene.physics["gravity_mps2"],
        "d": dem["grain_diameter_m"],
        "spread": materials.size_spread,
        "rho": materials.density_kgm3,
        "E": materials.youngs_modulus_Pa,
        "nu": materials.poisson_ratio,
        "rest": materials.restitution,
        "mu": materials.friction,
        "muw": materials.wall_friction,
        "mur": materials.rolling_friction,
        "sigref": materials.rolling_reference_stress_Pa,
        "dt": time_step(scene, materials),
        "t_max": dem["t_end_s"],
        "output_dt": dem["output_interval_s"],
        "inputs": engines.DECK_DIR,
        "outdir": ".",
    }
    if engine == "lammps":
        out["seed"] = dem["seed"]
        out["restart_dt"] = RESTART_INTERVAL_S
    else:
        from hybridgran.engines.liggghts import prime_seeds

        out.update({f"seed{k + 1}": p for k, p in enumerate(prime_seeds(dem["seed"], 7))})
        out["rolling"] = dem["liggghts_rolling"]
    return {k: (repr(float(v)) if isinstance(v, float) else v) for k, v in out.items()}


# ---- the run ------------------------------------------------------------------------------------
def run_crosscheck(
    engine,
    scene="one-sided",
    preset="quick",
    overrides=None,
    out_dir="crosscheck",
    materials=None,
    nprocs=1,
    progress=None,
    overwrite=False,
    hostfile=None,
    resume=False,
):
    """Run the DEM collapse of ``scene`` in ``engine`` ('lammps' or 'liggghts') and write the shared
    collapse outputs (summary.json, profiles.csv, VTU series, figures, packing_grid.npz) to
    ``out_dir``; the engine's dumps and log stay in ``out_dir/dem``. Returns the summary dict.
    A folder holding an earlier cross-check is refused unless ``overwrite`` (which removes that run's
    files, and only those, first: :class:`~hybridgran.io.runfiles.RunFiles`).

    scene: built-in name, TOML path or :class:`~hybridgran.config.scene.Scene`; preset: 'quick' | 'full';
    overrides: ``{'section.key': value}`` or ``['section.key=value', ...]`` on top of the preset;
    materials: a :class:`~hybridgran.config.materials.Materials`, a TOML path or None (glass beads);
    progress: ``progress(stage, t_s)`` while the engine runs (stage 'settling' or 'collapse', t_s the
    simulated time of the stage); hostfile: the MPI host file the ``nprocs`` ranks are placed by;
    resume: continue the LAMMPS cross-check in ``out_dir`` from its last restart file
    (:func:`prepare_resume`: the collapse from that time on; earlier dumps are kept).
    """
    if resume and overwrite:
        raise InputError("--resume continues a run, --overwrite replaces it: give one of them")
    if resume and engines.get(engine).name != "lammps":
        raise InputError(f"--resume: only LAMMPS cross-checks write restart files; run the {engine} one again")
    resumable = engines.get(engine).name == "lammps"  # the deck that writes restart files
    run = CrosscheckRun(
        engine,
        scene,
        preset,
        overrides,
        out_dir,
        materials,
        overwrite=overwrite,
        resume=bool(resume) if resumable else None,
    )
    if resume:
        run.variables["resume"] = prepare_resume(run.engine, run.run_dir, run.dt)
    outputs = run.outputs()

    def engine_progress(step):
        outputs.poll()
        if progress is not None:
            stage = "collapse" if (run.run_dir / "dump.settled.txt").is_file() else "settling"
            progress(stage, step * run.dt)

    wall_time = run.engine.run(
        run.deck, run.variables, run.run_dir, ranks=int(nprocs), hostfile=hostfile, progress=engine_progress
    )
    return run.finish(outputs, wall_time, nprocs)


def restart_step(engine, path):
    """The time step a LAMMPS restart file was written at, or None when LAMMPS cannot read it (a file
    cut short by a kill while it was written)."""
    text = f"read_restart {Path(path).name}\nprint 'HYBRIDGRAN restart step $(step)'\n"
    try:
        proc = subprocess.run(
            [engine.require(), "-log", "none"],
            input=text,
            cwd=Path(path).parent,
            env=engine.environment(),
            capture_output=True,
            text=True,
        )
    except OSError:
        return None
    match = re.search(r"^HYBRIDGRAN restart step (\d+)", proc.stdout, re.M)
    return int(match.group(1)) if proc.returncode == 0 and match else None


def processes_in(folder):
    """PIDs of the processes working in ``folder`` (their current directory; Linux /proc, else none)."""
    target = str(Path(folder).resolve())
    pids = []
    for link in Path("/proc").glob("[0-9]*/cwd"):
        try:
            if os.readlink(link) == target:
                pids.append(int(link.parent.name))
        except OSError:
            continue
    return pids


def has_restart(out_dir):
    """Whether the cross-check in ``out_dir`` reached its first restart file (``--resume`` can continue it)."""
    dem = Path(out_dir) / "dem"
    return (dem / "dump.settled.txt").is_file() and any((dem / name).is_file() for name in RESTART_FILES)


def prepare_resume(engine, run_dir, dt):
    """The newest readable restart file of the cross-check in ``run_dir`` (its name, the deck's
    ``resume``); the dumps and status lines written after it are removed (they are written again, and a
    dump the kill cut short would otherwise be read) and the log kept as ``log.<step>.lammps``.
    Refused while a process of the stopped run still works there (a batch job's engine, or one started
    by another hybridgran): it would keep writing dumps and restart files."""
    running = processes_in(run_dir)
    if running:
        raise InputError(
            f"{run_dir}: process(es) {', '.join(map(str, running))} of the stopped run still work there: "
            "wait for them to end (or end them), then --resume"
        )
    steps = {name: restart_step(engine, run_dir / name) for name in RESTART_FILES if (run_dir / name).is_file()}
    steps = {name: step for name, step in steps.items() if step is not None}
    if not steps or not (run_dir / "dump.settled.txt").is_file():
        raise InputError(
            f"{run_dir}: no readable restart file ({', '.join(RESTART_FILES)}): the run stopped before its "
            f"first one ({RESTART_INTERVAL_S:g} s into the collapse); run it again with --overwrite"
        )
    name = max(steps, key=steps.get)
    step = steps[name]
    for path in run_dir.glob("dump.collapse.*.txt"):
        if _frame_step(path) >= step:
            path.unlink()
    for stale in ("dump.final.txt", "collapse.txt"):
        (run_dir / stale).unlink(missing_ok=True)
    log = run_dir / engine.log_name
    if log.is_file():
        log.rename(run_dir / f"log.{step}.lammps")
    return name


class CrosscheckRun:
    """One cross-check's inputs resolved: the engine, the scene as the preset runs it, the materials,
    the deck and its ``-var`` values, the output folders. :func:`run_crosscheck` runs it here; a batch
    script (:mod:`hybridgran.dem.batch`) runs the deck elsewhere and :meth:`finish` reads its dumps."""

    def __init__(
        self,
        engine,
        scene="one-sided",
        preset="quick",
        overrides=None,
        out_dir="crosscheck",
        materials=None,
        *,
        overwrite=False,
        resume=None,
    ):
        self.engine = engines.get(engine)
        self.preset = preset
        self.scene = resolve_scene(scene, preset, overrides)
        self.materials = materials if isinstance(materials, Materials) else load_materials(materials)
        check_buildable(self.scene, self.materials)
        self.engine.require()
        self.deck = engines.deck_path(self.engine.deck_name)
        self.files = RunFiles.take(
            out_dir, "crosscheck", OUTPUTS, overwrite=overwrite, resume=resume, legacy=summary_of(*engines.ENGINES)
        )
        self.out_dir = self.files.path
        self.run_dir = self.files.claim(ENGINE_FOLDER)
        self.variables = deck_variables(self.scene, self.materials, engine)
        self.dt = float(self.variables["dt"])

    def outputs(self):
        return CollapseOutputs(
            self.out_dir, self.run_dir, self.scene, self.materials, self.engine.name, self.dt, claim=self.files.claim
        )

    def finish(self, outputs, wall_time, nprocs):
        """The outputs from the dumps in run_dir (all of them not yet fed) and summary.json."""
        log = self.run_dir / self.engine.log_name
        return outputs.finish(
            wall_time=wall_time,
            version=self.engine.version(),
            preset=self.preset,
            nprocs=nprocs,
            deck=self.deck,
            deck_parameters=engines.deck_parameters(log),
            contact_model=engines.contact_model(self.engine.name, self.variables, log),
        )


def _frame_step(path):
    match = re.search(r"dump\.collapse\.(\d+)\.txt$", str(path))
    return int(match.group(1)) if match else -1


def _columns(path):
    frame = next(iter_frames(path, "atoms"), None)
    if frame is None:
        raise EngineError(f"{path}: empty dump")
    return frame.timestep, frame.columns


def measured_initial_height(geometry, settled):
    """H0 of the settled, levelled bed: the median free-surface height over the column's bins."""
    from hybridgran.column.deposit import free_surface_profile

    x = geometry.distance(settled["x"])
    top = settled["z"] + settled["radius"]
    xc, h = free_surface_profile(x, top, geometry.bin_width_m)
    inside = h[(xc + 0.5 * geometry.bin_width_m) <= geometry.initial_width_m]
    return float(np.median(inside if len(inside) else h))


def front_position(geometry, cols, fraction):
    """x (from the wall or centre line) where the final profile first falls below ``fraction`` * H0:
    ``runout_m`` is this at 2 %, which is below one grain for H0/d < 50 (any grain then extends the
    front); 10 % is the grain-size-robust front the convergence study also reports."""
    from hybridgran.column.deposit import free_surface_profile

    xc, h = free_surface_profile(geometry.distance(cols["x"]), cols["z"] + cols["radius"], geometry.bin_width_m)
    low = np.nonzero(h < fraction * geometry.initial_height_m)[0]
    return float((low[0] if len(low) else len(h)) * geometry.bin_width_m)


class CollapseOutputs:
    """The collapse's outputs, written frame by frame from the engine's dumps: :meth:`poll` while the
    engine runs feeds every dump it has finished writing (reading, coarse-graining, profile and VTU
    frame; with one engine rank this runs on another core, beside the engine), :meth:`finish` the
    rest, the final state, the figures and summary.json."""

    def __init__(self, out_dir, run_dir, scene, materials, engine, dt, claim=None):
        """``claim(name)``: the path of the output ``name``, listed first as the run's own (RunFiles.claim)."""
        self.out_dir, self.run_dir = Path(out_dir), Path(run_dir)
        self.claim = claim or (lambda name: self.out_dir / name)
        self.scene, self.materials, self.engine, self.dt = scene, materials, engine, dt
        self.d = dem_settings(scene)["grain_diameter_m"]
        self.recorder = None
        self.fed = set()
        self.grids = {}
        self.last = None  # (t, columns) of the last frame fed

    def poll(self, finished=False):
        """Feed the collapse dumps the engine has closed (all of them when ``finished``): a dump is
        complete once the next one exists; the settled dump once the collapse's first one does."""
        paths = sorted(self.run_dir.glob("dump.collapse.*.txt"), key=_frame_step)
        if not finished:
            paths = paths[:-1]
        if self.recorder is None:
            if not paths and not finished:
                return
            self._begin()
        for path in paths:
            if path.name not in self.fed:
                step, cols = _columns(path)
                self._add(step * self.dt, cols)
                self.fed.add(path.name)

    def _begin(self):
        """Geometry from the settled, levelled bed (H0 measured), the recorder and the grid's extent."""
        _, self.settled = _columns(self.run_dir / "dump.settled.txt")
        geometry = CollapseGeometry.for_box(self.scene.removed_walls, self.scene.width_m, self.scene.height_m, self.d)
        h0 = measured_initial_height(geometry, self.settled)
        self.geometry = CollapseGeometry.for_box(self.scene.removed_walls, self.scene.width_m, h0, self.d)
        output = self.scene.output
        self.recorder = CollapseRecorder(
            self.out_dir,
            self.geometry,
            engine=self.engine,
            vtu=output["vtu"],
            figures=output["figures"],
            vtu_compression=output["vtu_compression"],
            claim=self.claim,
        )
        self.cell, self.kernel = GRID_CELL_DIAMETERS * self.d, GRID_KERNEL_DIAMETERS * self.d
        self.z_max = float(np.max(self.settled["z"] + self.settled["radius"])) + 4.0 * self.kernel
        if output["figures"]:
            pyplot()  # imported now, while the engine runs, rather than after it

    def _add(self, t, cols):
        n0 = len(self.settled["id"])
        if len(cols["id"]) != n0:
            raise EngineError(f"{self.run_dir}: {len(cols['id'])} grains at t = {t:.4g} s, {n0} after settling")
        lo, hi = floor_span(self.scene)
        self.xc, self.zc, phi = packing_grid(
            cols["x"], cols["z"], cols["radius"], self.scene.depth_m, (lo, hi), self.cell, self.kernel, self.z_max
        )
        packing = sample_grid(self.xc, self.zc, phi, cols["x"], cols["z"])
        positions = np.column_stack([cols["x"], cols["y"], cols["z"]])
        velocity = np.column_stack([cols["vx"], cols["vy"], cols["vz"]])
        self.recorder.add_frame(
            t,
            positions,
            cols["radius"],
            ids=cols["id"],
            velocity=velocity,
            packing=packing,
            point_data={"radius_m": cols["radius"]},
        )
        self.grids[t] = phi
        self.last = (t, cols)

    def finish(self, *, wall_time, version, preset, nprocs, deck, deck_parameters, contact_model):
        """After the engine: the remaining dumps, the final state, packing_grid.*, figures, summary.json."""
        self.poll(finished=True)
        settle = engines.read_status(self.run_dir / "settle.txt")
        collapse = engines.read_status(self.run_dir / "collapse.txt")
        final_step, final = _columns(self.run_dir / "dump.final.txt")
        if self.last is None or final_step * self.dt > self.last[0] + 0.5 * self.dt:
            self._add(final_step * self.dt, final)
        final_t, final = self.last
        scene, materials, geometry, recorder, d = self.scene, self.materials, self.geometry, self.recorder, self.d
        deposit = recorder.deposit()
        n_scattered = int(np.count_nonzero(geometry.distance(final["x"]) >= deposit["runout_m"]))
        n = len(self.settled["id"])
        h0 = geometry.initial_height_m
        summary = {
            "engine": self.engine,
            "scene": scene.name,
            "preset": preset,
            "preset_scale": PRESET_SCALE.get(preset, 1.0),
            "grain_diameter_m": d,
            "grain_size_spread": materials.size_spread,
            "n_particles": n,
            "n_particles_final": len(final["id"]),
            "n_particles_placed": int(settle.get("placed", n)),
            "grains_across_depth": scene.depth_m / d,
            "grains_high": h0 / d,
            "n_scattered": n_scattered,
            "front_10pct_m": front_position(geometry, final, 0.10),
            "depth_treatment": dem_settings(scene)["depth_treatment"],
            "floor": "flat frictional wall (wall friction and rolling resistance of the materials file)",
            "dt_s": self.dt,
            "n_steps": int(final_step),
            "n_settle_steps": int(settle["step"]),
            "settled": bool(settle["settled"]),
            "t_end_s": final_t,
            "wall_time_s": wall_time,
            "nprocs": int(nprocs),
            "at_rest": bool(collapse["atrest"]),
            "kinetic_energy_J": collapse["ke"] + collapse["rke"],
            "released_potential_energy_J": collapse["dpe"],
            "initial_width_m": geometry.initial_width_m,
            "initial_height_m": h0,
            "scene_height_m": scene.height_m,
            "materials": {**materials.as_dict(), "dem_grain_diameter_m": d},
            "deck": provenance_path(deck),
            "deck_parameters": deck_parameters,
            "contact_model": contact_model,
            "versions": {
                self.engine: version,
                "hybridgran": __version__,
                "python": platform.python_version(),
                "numpy": np.__version__,
            },
            "packing_grid": {
                "file": GRID_FILE,
                "cell_m": self.cell,
                "kernel_sigma_m": self.kernel,
                "colour_range": list(PACKING_RANGE),
            },
            "dumps": "dem/dump.collapse.<step>.txt (t = step * dt_s), dem/dump.settled.txt, dem/dump.final.txt",
        }
        pick = write_grids(self.claim(GRID_FILE), recorder, self.grids, self.xc, self.zc)
        jobs = []
        if scene.output["figures"]:
            figure = self.claim(GRID_FIGURE)  # here: render may draw it in a forked worker
            jobs.append(lambda: plot_grids(figure, self.grids, pick, self.xc, self.zc, summary))
        return recorder.finish(summary, extra_figures=jobs)
