"""The SPH collapse run: form the bed by settling with all walls, remove the walls named by the scene
at t = 0, integrate until the deposit is at rest or t_end (:class:`Run`). Python owns the loop, the
outputs, the checkpoints and the progress bar; :class:`hybridgran.sph.stepper.Stepper` one step.
Over 400 lines because a checkpoint is the Run's whole state: writing and restoring it stay beside
the attributes they must cover.
"""

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from hybridgran.column.deposit import is_at_rest
from hybridgran.column.output import PRODUCTS, CollapseRecorder
from hybridgran.errors import InputError, InstabilityError
from hybridgran.io import checkpoint
from hybridgran.io.console import progress_wanted
from hybridgran.io.files import atomic_path, provenance_path, read_json, write_json
from hybridgran.io.runfiles import RunFiles, summary_of
from hybridgran.sph.kernels.sleep import asleep_mask
from hybridgran.sph.state import (
    Particles,
    initial_particles,
    kinetic_energy,
    make_setup,
    potential_energy,
    remove_walls,
)
from hybridgran.sph.stepper import Stepper

CHECKPOINT = "checkpoint.npz"
INSTABILITY_STATE = "instability_state.npz"  # the particles at a blow-up, for diagnosis
OUTPUTS = (*PRODUCTS, CHECKPOINT, INSTABILITY_STATE)  # what a collapse writes into its folder
SETTLE_KE_RATIO = 1e-7  # settled: KE below this fraction of the bed's potential energy
LOOSE_PACKING = 0.5  # loose_fraction_at_rest: particles at rest below this packing
PARALLEL_MIN_PARTICLES = 1000  # granular particles from which the kernels run on every thread
AT_REST_MIN_TIME_S = 0.02  # no at-rest verdict before this (KE and released PE are both ~0 at t = 0)
AT_REST_HOLD_S = 0.05  # ... and the criterion must hold this long (a slowly starting slide is not rest)


def thread_count(n_particles):
    """Numba threads for a run of ``n_particles`` granular particles: $HYBRIDGRAN_THREADS if set,
    else every thread Numba has from PARALLEL_MIN_PARTICLES up, else one.

    Measured on the 2-core development machine on GNU OpenMP (sph/jit.py), alternating runs: the
    quick quasi-3-D bed of `hybridgran run` (2,376 particles) to rest in 4.3-4.6 s on two threads
    against 6.6 s on one; the 2-D paper bed (3,120 particles) to 0.5 s in 1.45-1.51 s against 1.92 s;
    a 154-particle bed the same on both (0.45-0.52 s). On TBB two threads had been slower below ~6,000
    particles (their wake-up at each of a step's kernel launches)."""
    import numba

    env = os.environ.get("HYBRIDGRAN_THREADS")
    if env:
        return max(1, min(int(env), numba.config.NUMBA_NUM_THREADS))
    return numba.config.NUMBA_NUM_THREADS if n_particles >= PARALLEL_MIN_PARTICLES else 1


def stress6(sig4):
    """(xx, yy, zz, zx) -> Voigt 6-vector (xx, yy, zz, xy, yz, zx); a 6-vector passes through."""
    if sig4.shape[1] == 6:
        return sig4
    out = np.zeros((len(sig4), 6))
    out[:, :3] = sig4[:, :3]
    out[:, 5] = sig4[:, 3]
    return out


class Run:
    """One collapse run: settle, remove walls, collapse, write outputs (and checkpoints)."""

    def __init__(self, scene, *, law=None, materials=None, out_dir=None, files=None, progress=None):
        """``files``: the :class:`RunFiles` of ``out_dir`` that lists what the run writes there."""
        self.setup = make_setup(scene, law, materials)
        self.scene = scene
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.claim = files.claim if files is not None else (lambda name: self.out_dir / name)
        if progress is None:
            progress = progress_wanted()
        self.progress = progress
        self.stepper = Stepper(self.setup)
        out = scene.output
        self.recorder = CollapseRecorder(
            self.out_dir or Path("."),
            self.setup.geometry,
            engine="sph",
            vtu=bool(out["vtu"]) and self.out_dir is not None,
            figures=bool(out["figures"]) and self.out_dir is not None,
            vtu_compression=out["vtu_compression"],
            claim=self.claim,
        )
        self.fields = set(out["fields"])
        self.p = None
        self.t = 0.0
        self.step_count = 0
        self.stage = "settle"
        self.settle_steps = 0
        self.settle_time = 0.0
        self.z0 = None  # heights at t = 0 of the collapse, of the particles z0_ids
        self.z0_ids = None
        self.next_output = 0.0
        self.n_outputs = 0
        self.stepping_wall = 0.0
        self.at_rest = False
        self.rest_since = None
        self.ke_ratio = None
        self.diagnosis = None
        self.stop_at_rest = scene.sph["stop_at_rest"]
        self.wall_time = None  # s, of run_collapse from start to finish
        self.summary_data = None  # run_collapse's summary

    # --- stages ------------------------------------------------------------------------------
    def settle(self):
        """Settle the bed with all walls, until its kinetic energy is small.

        The bed starts in its geostatic stress (state.geostatic_stress: the weight of the column,
        screened as in a filled silo where the front/back walls carry friction, Janssen 1895), so
        gravity is full from the start and the stage only removes the lattice's discretisation
        error; velocities are relaxed at ``settle_damping_per_s``."""
        s = self.setup
        p = initial_particles(s)
        t_max = self.scene.physics["settle_time_s"]
        damping = self.scene.sph["settle_damping_per_s"]
        depth = s.mass_depth
        t = 0.0
        n = 0
        start = time.perf_counter()
        pe_ref = potential_energy(p, depth, s.gravity)
        while t < t_max:
            dt = self.stepper.time_step(p)
            p = self.stepper.step(p, dt, damping)
            t += dt
            n += 1
            self.stepper.check(p, n, t, dt, stage="settling")
            if n % 50 == 0 and kinetic_energy(p, depth) < SETTLE_KE_RATIO * pe_ref:
                break
        self.stepping_wall += time.perf_counter() - start
        p.vel[:] = 0.0
        p.grad[:] = 0.0  # the settled bed at rest: no velocity gradient for the first dt
        self.settle_steps, self.settle_time = n, t
        self.p = remove_walls(p, self.scene.removed_walls)
        self.stepper.neighbours(self.p, force=True)
        self.z0 = self.p.pos[: self.p.nf, -1].copy()
        self.z0_ids = self.p.ids.copy()
        self.stage = "collapse"
        self.t = 0.0
        self.next_output = 0.0

    def collapse(self):
        sp = self.scene.sph
        t_end = sp["t_end_s"]
        interval = sp["output_interval_s"]
        every = sp["checkpoint_every"]
        filter_every = sp["density_filter_every"]
        depth = self.setup.mass_depth
        if sp["sleep_speed_mps"] > 0 and self.stepper.sleep is None:  # a resumed run has its own
            dt = self.stepper.time_step(self.p)
            self.stepper.enable_sleep(sp["sleep_speed_mps"], max(2, math.ceil(sp["sleep_after_s"] / dt)))
        bar = self._bar(t_end)
        start = time.perf_counter()
        try:
            while True:
                if self.t >= self.next_output - 1e-12:
                    self.output()
                    self.next_output = self.n_outputs * interval
                    if every and self.out_dir is not None and (self.n_outputs - 1) % every == 0:
                        self.write_checkpoint()  # from t = 0 on: a resume never repeats the settling
                        self.recorder.finish(self.summary(status="partial"), figures=False)
                if self.t >= t_end - 1e-12 or (self.at_rest and self.stop_at_rest):
                    break
                dt_cfl = self.stepper.time_step(self.p)
                dt = min(dt_cfl, self.next_output - self.t + 1e-15)
                self.p = self.stepper.step(self.p, dt)
                self.t += dt
                self.step_count += 1
                if filter_every and self.step_count % filter_every == 0:
                    self.stepper.filter_density(self.p)
                self.stepper.check(self.p, self.settle_steps + self.step_count, self.t, dt_cfl)
                if self.step_count % 20 == 0 and self.t > AT_REST_MIN_TIME_S:
                    ke, released = kinetic_energy(self.p, depth), self.released_potential()
                    self.ke_ratio = ke / released if released > 0 else None
                    if not is_at_rest(ke, released):
                        self.rest_since = None
                        self.at_rest = False
                    elif self.rest_since is None:
                        self.rest_since = self.t
                    elif self.t - self.rest_since >= AT_REST_HOLD_S and not self.at_rest:
                        self.at_rest = True
                        if self.stop_at_rest:
                            self.next_output = self.t  # write the resting frame now
                if bar is not None:
                    bar.n = round(self.t, 4)
                    if self.step_count % 200 == 0:
                        bar.refresh()
        finally:
            self.stepping_wall += time.perf_counter() - start
            if bar is not None:
                bar.close()

    def released_potential(self):
        p = self.p
        z0 = np.empty(p.nf)
        z0[self.z0_ids] = self.z0
        return (
            self.setup.mass_depth * self.setup.gravity * float((p.mass[: p.nf] * (z0[p.ids] - p.pos[: p.nf, -1])).sum())
        )

    def _bar(self, total):
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(
            total=total,
            unit="s",
            desc=f"sph {self.scene.name}",
            bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]",
        )

    # --- outputs -----------------------------------------------------------------------------
    def frame_arrays(self):
        """Per-particle output arrays in the original particle order."""
        p = self.p
        nf = p.nf
        order = np.argsort(p.ids)
        out = {
            "positions": p.pos[:nf][order],
            "ids": p.ids[order],
            "velocity": None,
            "packing": None,
            "stress": None,
            "strain": None,
            "point_data": {},
        }
        if "velocity" in self.fields:
            out["velocity"] = p.vel[:nf][order]
        if "packing_fraction" in self.fields or self.recorder.figures:
            out["packing"] = p.rho[:nf][order] / self.setup.materials.density_kgm3
        if "stress" in self.fields:
            out["stress"] = stress6(p.sig_s[order])
        if "strain" in self.fields:
            out["strain"] = stress6(p.strain[order])
        if "shear_strain" in self.fields:
            out["point_data"]["accumulated_shear_strain"] = p.e_acc[order]
        if self.stepper.sleep is not None:
            out["point_data"]["asleep"] = asleep_mask(p.quiet[order], self.stepper.sleep[1]).astype(np.uint8)
        return out

    def final_particles(self):
        """The granular particles now, in the original particle order: time_s, positions (N, dim) m,
        velocities (N, dim) m/s, packing_fraction (N,) and mass (N,) kg (2-D: over the channel depth)."""
        p = self.p
        nf = p.nf
        order = np.argsort(p.ids)
        return {
            "time_s": self.t,
            "positions": p.pos[:nf][order],
            "velocities": p.vel[:nf][order],
            "packing_fraction": p.rho[:nf][order] / self.setup.materials.density_kgm3,
            "mass": p.mass[:nf][order] * self.setup.mass_depth,
        }

    def output(self):
        a = self.frame_arrays()
        self.recorder.add_frame(
            self.t,
            a["positions"],
            0.5 * self.setup.spacing,
            ids=a["ids"],
            velocity=a["velocity"],
            packing=a["packing"],
            stress=a["stress"],
            strain=a["strain"],
            point_data=a["point_data"],
        )
        if self.z0 is not None:
            self.recorder.add_energy(self.t, kinetic_energy(self.p, self.setup.mass_depth), self.released_potential())
        self.n_outputs += 1

    def loose_fraction_at_rest(self):
        """Of the particles at rest (slower than the sleep speed, 1 mm/s where sleep is off), the
        fraction with packing below LOOSE_PACKING; None when none is at rest."""
        if self.p is None or self.p.nf == 0:
            return None
        p = self.p
        v_rest = self.scene.sph["sleep_speed_mps"] or 1e-3
        rest = (p.vel[: p.nf] ** 2).sum(1) < v_rest**2
        if not rest.any():
            return None
        loose = p.rho[: p.nf] < LOOSE_PACKING * self.setup.materials.density_kgm3
        return float(np.count_nonzero(rest & loose) / np.count_nonzero(rest))

    def summary(self, status=None):
        """summary.json's engine part; ``status`` "partial" while the run goes on (at a checkpoint)."""
        s = self.setup
        sc = self.scene
        law = s.law
        n_steps = self.settle_steps + self.step_count
        return {
            "engine": "sph",
            "scene": sc.name,
            "scene_source": provenance_path(sc.source) if sc.source else sc.source,
            "kind": sc.kind,
            "status": status or ("unstable" if self.diagnosis else "ok"),
            "diagnosis": self.diagnosis,
            "n_particles": self.p.nf if self.p is not None else 0,
            "n_steps": n_steps,
            "n_settle_steps": self.settle_steps,
            "settle_time_s": self.settle_time,
            "t_end_s": self.t,
            "t_max_s": sc.sph["t_end_s"],
            "at_rest": bool(self.at_rest),
            "law_form": sc.law_form,
            "loose_fraction_at_rest": self.loose_fraction_at_rest(),
            "kinetic_over_released_energy": self.ke_ratio,
            "wall_time_s": self.stepping_wall if self.wall_time is None else self.wall_time,
            "stepping_wall_time_s": self.stepping_wall,
            "particle_steps_per_s": (self.p.nf * n_steps / self.stepping_wall) if self.stepping_wall > 0 else None,
            "awake_particle_steps_per_s": (
                self.stepper.awake_steps / self.stepping_wall if self.stepping_wall > 0 else None
            ),
            "law": {
                "path": provenance_path(law.path) if getattr(law, "path", None) else "",
                "description": law.data.get("description", ""),
                "provenance": law.data.get("provenance", {}),
                "moduli_source": s.moduli_source,
            },
            "materials": s.materials.as_dict(),
            "resolution": {
                "spacing_m": s.spacing,
                "h_m": s.h,
                "lattice": list(sc.lattice) + ([s.depth_layers] if s.dim == 3 else []),
                "dimension": s.dim,
                "depth_spacing_m": s.spacing_y if s.dim == 3 else None,
                "front_back_walls": "mirror boundaries with wall friction"
                if s.dim == 3
                else ("Coulomb drag term" if s.depth_drag > 0 else "none (wide channel)"),
            },
            "dt_factor": sc.sph["dt_factor"],
            "asleep_at_end": (
                int(np.count_nonzero(asleep_mask(self.p.quiet, self.stepper.sleep[1])))
                if self.stepper.sleep is not None and self.p is not None
                else 0
            ),
            **self.stepper.law_range.summary(),
            "scene_values": sc.as_dict(),
        }

    def finish(self):
        return (
            self.recorder.finish(self.summary())
            if self.out_dir is not None
            else {**self.summary(), **self.recorder.deposit()}
        )

    # --- checkpoints -------------------------------------------------------------------------
    def input_hashes(self):
        """sha256 of what a checkpoint's run was made from: the scene (less RESUME_MAY_CHANGE), law, materials."""
        return {
            "scene": checkpoint.text_hash(_resumable(self.scene.as_dict())),
            "law": checkpoint.text_hash(self.setup.law.data),
            "materials": checkpoint.text_hash(self.setup.materials.as_dict()),
        }

    def write_checkpoint(self):
        """The whole state of the collapse stage, so that a resumed run is bit-identical to one never stopped."""
        arrays = {f"p_{k}": v for k, v in self.p.arrays().items()}
        arrays["z0"], arrays["z0_ids"] = self.z0, self.z0_ids
        state = {
            "run": {key: getattr(self, key) for key in RUN_STATE},
            "stepper": self.stepper.state(),
            "recorder": self.recorder.state(),
        }
        meta = {
            "nf": self.p.nf,
            "law_form": self.scene.law_form,
            "inputs": self.input_hashes(),
            "state": checkpoint.pack(state, arrays),
        }
        checkpoint.write(self.claim(CHECKPOINT), meta, arrays)

    def dump_state(self, path):
        """The state at a blow-up, for diagnosis (finite arrays only; not an output product)."""
        arrays = {k: v for k, v in self.p.arrays().items() if np.all(np.isfinite(v))}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, nf=self.p.nf, **arrays)

    def restore_checkpoint(self):
        """Continue from OUT/checkpoint.npz; InputError (one line) if it is damaged or from another run."""
        path = self.out_dir / CHECKPOINT
        meta, arrays = checkpoint.read(path)
        try:
            inputs, nf = meta["inputs"], int(meta["nf"])
            state = checkpoint.unpack(meta["state"], arrays)
            particles = {k[2:]: v for k, v in arrays.items() if k.startswith("p_")}
            z0, z0_ids = arrays["z0"], arrays["z0_ids"]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: checkpoint lacks {exc} (written by another version?)") from None
        form = meta.get("law_form", "elastoplastic")
        if form != self.scene.law_form:
            raise InputError(f"{path}: checkpoint was run with law.form = {form!r}, not {self.scene.law_form!r}")
        for what, digest in self.input_hashes().items():
            if inputs.get(what) != digest:
                raise InputError(
                    f"{path}: checkpoint was written for a different {what}"
                    + (f" (or --set values); only {', '.join(RESUME_MAY_CHANGE)} may change" if what == "scene" else "")
                )
        self.p = Particles(nf=nf, **particles)
        self.z0, self.z0_ids = z0, z0_ids
        for key in RUN_STATE:
            setattr(self, key, state["run"][key])
        self.recorder.restore(state["recorder"])
        self.stepper.restore(state["stepper"])
        self.stage = "collapse"


RUN_STATE = (  # the Run's attributes a checkpoint saves (besides the particles and z0)
    "t",
    "step_count",
    "settle_steps",
    "settle_time",
    "next_output",
    "n_outputs",
    "stepping_wall",
    "rest_since",
    "at_rest",
    "ke_ratio",
)
RESUME_MAY_CHANGE = (
    "sph.t_end_s",
    "sph.checkpoint_every",
    "output.vtu",
    "output.vtu_compression",
    "output.figures",
    "output.fields",
)


def _resume(run):
    """Restore ``run`` from its checkpoint; a run stopped before its first one starts again (one line
    says so); a finished run whose checkpoint is gone is an InputError."""
    out = run.out_dir
    if out is None:
        raise InputError("--resume needs the output folder of the run to continue")
    if (out / CHECKPOINT).is_file():
        run.restore_checkpoint()
        return
    try:
        status = read_json(out / "summary.json").get("status")
    except (OSError, ValueError, AttributeError):
        status = None
    if status not in (None, "partial"):
        raise InputError(
            f"{out}: the run there has finished and left no {CHECKPOINT} (keep one with --keep-checkpoint); "
            "--overwrite runs it again"
        )
    print(f"--resume: no {CHECKPOINT} in {out} (stopped before its first): starting again", file=sys.stderr)


def _resumable(nested):
    """A scene dict without the keys a resumed run may change (extend t_end, outputs)."""
    out = {sec: dict(body) for sec, body in nested.items()}
    for key in RESUME_MAY_CHANGE:
        sec, name = key.split(".", 1)
        out.get(sec, {}).pop(name, None)
    return out


def run_collapse(
    scene,
    *,
    law=None,
    materials=None,
    out_dir=None,
    resume=False,
    overwrite=False,
    keep_checkpoint=False,
    progress=None,
    final_state=None,
):
    """Run a collapse scene; write outputs to ``out_dir`` (if given); return the summary dict.
    ``resume``: continue from ``out_dir``'s checkpoint (from the start if the run stopped before its first);
    ``overwrite``: remove the files an earlier run wrote into ``out_dir`` first (:class:`RunFiles`);
    ``keep_checkpoint``: leave the last checkpoint of a finished run (else it is removed);
    ``final_state``: a dict that receives :meth:`Run.final_particles` at the end (the Python API's particles).

    On a blow-up the frames written so far stay, summary.json records the diagnosis, and the
    InstabilityError is raised again."""
    start = time.perf_counter()
    import numba

    files = None
    if resume and overwrite:
        raise InputError("--resume continues a run, --overwrite replaces it: give one of them")
    if out_dir is not None:
        files = RunFiles.take(
            out_dir, "collapse", OUTPUTS, resume=bool(resume), overwrite=overwrite, legacy=summary_of("sph")
        )
        out_dir = files.path
    run = Run(scene, law=law, materials=materials, out_dir=out_dir, files=files, progress=progress)
    nx, nz = scene.lattice
    layers = scene.sph["depth_layers"] if scene.physics["dimension"] == 3 else 1
    numba.set_num_threads(thread_count(nx * nz * layers))
    if resume:
        _resume(run)
    try:
        if run.stage == "settle":
            run.settle()
        run.collapse()
    except InstabilityError as exc:
        run.diagnosis = str(exc)
        if out_dir is not None and run.p is not None:
            run.dump_state(run.claim(INSTABILITY_STATE))
        run.wall_time = time.perf_counter() - start
        if out_dir is not None and run.recorder.last is not None:
            run.finish()
        elif out_dir is not None:
            write_json(run.claim("summary.json"), run.summary())
        raise
    run.wall_time = time.perf_counter() - start
    summary = run.finish()
    if out_dir is not None and not keep_checkpoint:
        (out_dir / CHECKPOINT).unlink(missing_ok=True)
    run.stepper.law_range.warn(summary["law"]["path"])
    run.summary_data = summary
    if final_state is not None:
        final_state.update(run.final_particles())
    return summary
