"""The SPH collapse: form the bed by settling with all walls, remove the walls named by the scene at
t = 0, integrate until the deposit is at rest or t_end. Python owns the loop, the outputs, the
checks and the progress bar; :mod:`hybridgran.sph.kernels.equations2d` (plane strain, ``dimension = 2``)
and :mod:`hybridgran.sph.kernels.equations3d` (the channel's depth resolved, ``dimension = 3``) own the
arithmetic.

One step (symplectic Euler, stress updated with the newest velocity):
  1. neighbour table (rebuilt when a pair within the support would be missing, see neighbours.py;
     particles re-sorted by cell);
  2. dummies take the mirrored velocity and density of their granular neighbours;
  3. corrected velocity gradient -> sigma_s, strain, e_acc, rho (continuity) -> momentum stress;
  4. dummies take the extrapolated stress (Adami et al. 2012);
  5. accelerations; u += dt a; Coulomb wall impulses; x += dt u.

Time step, recomputed every step:
  dt = C min( h / (c_max (1 + 0.6 alpha) + |u|_max),  sqrt(h / max(g, |a|_max)) / 4,  h^2 / (8 nu_max) )
with c = sqrt(max(A1, A4 P) / rho_b) from the law's stiffness (Monaghan 1992; Morris et al. 1997).
"""
import math
import os
import pickle
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from hybridgran.collapse.geometry import CollapseGeometry, floor_span
from hybridgran.collapse.output import CollapseRecorder
from hybridgran.io.console import progress_wanted
from hybridgran.collapse.deposit import is_at_rest
from hybridgran.errors import InputError, InstabilityError
from hybridgran.io.files import atomic_path
from hybridgran.constitutive.lawfile import Law
from hybridgran.config.materials import load_materials
from hybridgran.sph.kernels import equations2d as eq
from hybridgran.sph.kernels import equations3d as eq3
from hybridgran.sph.kernels.checks import all_sound, first_bad, step_limits
from hybridgran.sph.kernels.constitutive import Kinetic, QuasiStatic, elastic_moduli_table
from hybridgran.sph.kernels.neighbours import NO_SLEEPERS, NeighbourList
from hybridgran.sph.kernels.sleep import asleep_mask, awake_set, dummies_read, update_sleep
from hybridgran.sph.kernels.smoothing import SUPPORT, w2, w3
from hybridgran.sph.walls import WALL_NAMES, extrude_over_depth, n_layers, wall_particles

CHECKPOINT = "checkpoint.npz"
CHECKPOINT_VERSION = 2
RUNAWAY_FACTOR = 10.0      # |u| > 10 sqrt(2 g H0): runaway
DT_COLLAPSE = 1e-3         # dt below 1e-3 of the first step's: collapsed
GUARD_DISTANCE = 0.25      # non-penetration guard: closest approach to a wall face, in spacings
RESORT_EVERY = 10          # neighbour-table builds between cell re-sorts
SETTLE_KE_RATIO = 1e-7     # settled: KE below this fraction of the bed's potential energy
SETTLE_RAMP = 0.5          # fraction of settle_time_s over which gravity is ramped up
PARALLEL_MIN_PARTICLES = 1000   # granular particles from which the kernels run on every thread
CROWDING_FACTOR = 4.0      # a neighbour row this many times the settled bed's: particles clumping
AT_REST_MIN_TIME_S = 0.02  # no at-rest verdict before this (KE and released PE are both ~0 at t = 0)
AT_REST_HOLD_S = 0.05      # ... and the criterion must hold this long (a slowly starting slide is not rest)


@dataclass(frozen=True)
class Setup:
    """Everything that stays fixed during a run (SI)."""
    scene: object
    law: object
    materials: object
    dim: int               # 2: plane strain; 3: the channel's depth resolved
    spacing: float         # in the x-z plane
    spacing_y: float       # across the depth (3-D), = depth / depth_layers
    depth_layers: int      # 3-D particle layers across the depth (1 in 2-D)
    h: float
    rho0: float
    mass: float            # kg (3-D) or kg per m of depth (2-D)
    qs: QuasiStatic
    table: np.ndarray
    moduli_source: str
    kin: object            # Kinetic or None (kinetic stress off)
    alpha: float
    beta: float
    eps_art: float
    w_dp: float
    gravity: float
    mu_wall: float
    depth_drag: float      # channel depth W for the 2-D side-wall drag, 0 = off
    c_ref: float
    dt_factor: float
    u_max: float
    layers: int
    span: tuple
    bounds: tuple          # lo_x, hi_x, lo_z, hi_z for the "left the domain" check
    geometry: CollapseGeometry

    @property
    def mass_depth(self):
        """Depth that turns the particle masses into kg: the channel's in 2-D, 1 in 3-D."""
        return self.scene.depth_m if self.dim == 2 else 1.0


@dataclass
class Particles:
    """Granular particles 0..nf-1 followed by wall dummies (arrays over all) and granular-only arrays."""
    nf: int
    pos: np.ndarray
    vel: np.ndarray
    rho: np.ndarray
    mass: np.ndarray
    sig_m: np.ndarray
    art: np.ndarray
    c: np.ndarray
    wall_id: np.ndarray
    sig_s: np.ndarray
    strain: np.ndarray
    e_acc: np.ndarray
    ids: np.ndarray
    grad: np.ndarray = field(default=None)
    acc: np.ndarray = field(default=None)
    wall_push: np.ndarray = field(default=None)
    quiet: np.ndarray = field(default=None)      # steps in a row below the sleep speed (sleep.py)

    def __post_init__(self):
        nf = self.nf
        if self.quiet is None:
            self.quiet = np.zeros(nf, np.int64)
        if self.grad is None:
            self.grad = np.zeros((nf, 4))
        if self.acc is None:
            self.acc = np.zeros((nf, 2))
        if self.wall_push is None:
            self.wall_push = np.zeros((nf, 3))

    ALL = ("pos", "vel", "rho", "mass", "sig_m", "art", "c", "wall_id")
    MOVING = ("sig_s", "strain", "e_acc", "ids", "grad", "acc", "wall_push", "quiet")

    def arrays(self):
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "nf"}


def make_setup(scene, law=None, materials=None):
    """Resolve the scene, law and materials into the constants of a run."""
    law = law if isinstance(law, Law) else Law.load(law)
    materials = materials if hasattr(materials, "wall_friction") else load_materials(materials)
    ph, sp = scene.physics, scene.sph
    dim = ph["dimension"]
    spacing = scene.spacing_m
    depth_layers = sp["depth_layers"] if dim == 3 else 1
    spacing_y = scene.depth_m / depth_layers if dim == 3 else spacing
    # 3-D: h from the mean spacing (volume per particle)^(1/3); the corrected gradient absorbs the
    # lattice's anisotropy
    h = sp["hfac"] * (spacing * spacing * spacing_y) ** (1.0 / 3.0) if dim == 3 else sp["hfac"] * spacing
    rho_p = materials.density_kgm3
    rho0 = ph["initial_packing"] * rho_p
    rho_lo, rho_hi = law.valid_density_range
    table, source = elastic_moduli_table(law, rho_lo, rho_hi)
    drho = (rho_hi - rho_lo) / (len(table) - 1)
    g = ph["gravity_mps2"]
    qs = QuasiStatic(rho_lo, rho_hi, rho0 * g * spacing, ph["phi_critical"], ph["phi_exponent"], rho_p,
                     rho_lo, drho)
    kin = Kinetic(materials.diameter_m, materials.restitution, rho_p, 0.64) if ph["kinetic_stress"] else None
    nx, nz = scene.lattice
    width, height = nx * spacing, nz * spacing
    layers = n_layers(SUPPORT * h, spacing)
    span = floor_span(width, scene.floor_length_m, scene.removed_walls)
    a1_ref = float(np.interp(min(max(rho0, rho_lo), rho_hi), np.linspace(rho_lo, rho_hi, len(table)), table[:, 0]))
    c_ref = math.sqrt(a1_ref / rho0)
    margin = 2 * layers * spacing
    bounds = (span[0] - margin, span[1] + margin, -layers * spacing, max(4 * height, height + 0.1))
    geometry = CollapseGeometry.for_box(scene.removed_walls, width, height, spacing)
    mass = rho0 * spacing * spacing * (spacing_y if dim == 3 else 1.0)
    w_dp = w3((spacing * spacing * spacing_y) ** (1.0 / 3.0), h) if dim == 3 else w2(spacing, h)
    return Setup(scene=scene, law=law, materials=materials, dim=dim, spacing=spacing, spacing_y=spacing_y,
                 depth_layers=depth_layers, h=h, rho0=rho0,
                 mass=mass, qs=qs, table=table, moduli_source=source, kin=kin,
                 alpha=sp["artificial_viscosity"], beta=sp["artificial_viscosity_beta"],
                 eps_art=sp["artificial_stress"], w_dp=w_dp, gravity=g,
                 mu_wall=materials.wall_friction,
                 depth_drag=scene.depth_m if ph["side_wall_friction"] and dim == 2 else 0.0,
                 c_ref=c_ref, dt_factor=sp["dt_factor"], u_max=RUNAWAY_FACTOR * math.sqrt(2 * g * height), layers=layers, span=span,
                 bounds=bounds, geometry=geometry)


def initial_particles(setup):
    """The lattice bed (stress free, at the scene's packing) inside all three walls."""
    nx, nz = setup.scene.lattice
    s = setup.spacing
    ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="xy")
    bed = np.column_stack([(ix.ravel() + 0.5) * s, (iz.ravel() + 0.5) * s])
    wall_height = nz * s + 4 * s
    walls, wall_ids = wall_particles(s, nx, wall_height, setup.span, setup.layers)
    if setup.dim == 3:
        bed, _ = extrude_over_depth(bed, np.zeros(len(bed), np.int64), setup.depth_layers, setup.spacing_y)
        walls, wall_ids = extrude_over_depth(walls, wall_ids, setup.depth_layers, setup.spacing_y)
    disorder = setup.scene.sph["initial_disorder"]
    if disorder > 0:
        bed = disordered(bed, disorder, setup)
    nf = len(bed)
    n = nf + len(walls)
    dim = setup.dim
    n_sig = 6 if dim == 3 else 4
    pos = np.vstack([bed, walls])
    p = Particles(nf=nf, pos=np.ascontiguousarray(pos), vel=np.zeros((n, dim)), rho=np.full(n, setup.rho0),
                  mass=np.full(n, setup.mass), sig_m=np.zeros((n, n_sig)), art=np.zeros((n, 3)),
                  c=np.full(n, setup.c_ref), wall_id=np.concatenate([np.full(nf, -1), wall_ids]).astype(np.int64),
                  sig_s=np.zeros((nf, n_sig)), strain=np.zeros((nf, n_sig)), e_acc=np.zeros(nf),
                  ids=np.arange(nf), grad=np.zeros((nf, dim * dim)), acc=np.zeros((nf, dim)),
                  wall_push=np.zeros((nf, 4 if dim == 3 else 3)))
    return p


def disordered(bed, disorder, setup):
    """The lattice points displaced uniformly at random by up to +-disorder/2 spacings per axis
    (seeded by ``sph.seed``), kept a quarter spacing inside the walls."""
    rng = np.random.default_rng(setup.scene.sph["seed"])
    s, sy = setup.spacing, setup.spacing_y
    step = np.array([s, sy, s] if setup.dim == 3 else [s, s])
    out = bed + disorder * step * (rng.random(bed.shape) - 0.5)
    nx = setup.scene.lattice[0]
    out[:, 0] = np.clip(out[:, 0], 0.25 * s, nx * s - 0.25 * s)
    out[:, -1] = np.maximum(out[:, -1], 0.25 * s)
    if setup.dim == 3:
        out[:, 1] = np.clip(out[:, 1], 0.25 * sy, setup.scene.depth_m - 0.25 * sy)
    return out


def remove_walls(p, names):
    """The same particles without the dummies of the named walls."""
    gone = [WALL_NAMES[n] for n in names]
    keep = np.ones(len(p.pos), bool)
    keep[p.nf:] = ~np.isin(p.wall_id[p.nf:], gone)
    out = {k: np.ascontiguousarray(getattr(p, k)[keep]) for k in Particles.ALL}
    return replace(p, **out)


def reorder(p, order):
    """Permute the granular particles (locality: sorted by cell)."""
    nf = p.nf
    out = {}
    for k in Particles.ALL:
        a = getattr(p, k)
        out[k] = np.ascontiguousarray(np.concatenate([a[:nf][order], a[nf:]]))
    for k in Particles.MOVING:
        out[k] = np.ascontiguousarray(getattr(p, k)[order])
    return replace(p, **out)


class Stepper:
    """Advances Particles by one step with the kernels the scene needs."""

    def __init__(self, setup):
        self.setup = setup
        self.nl = NeighbourList(SUPPORT * setup.h, setup.scene.sph["neighbour_skin"] * SUPPORT * setup.h,
                                mirror_depth=setup.scene.depth_m if setup.dim == 3 else 0.0)
        self.dt0 = None
        self.typical_row = None   # median neighbour-row length of the first build
        self.crowded = None       # (particle id, row length, position) of an over-full row, see _watch_crowding
        self.sleep = None         # (v_s m/s, n_quiet steps) once settled particles may sleep
        self._active = None       # indices of the particles awake, rebuilt when that set changes
        self._dummies = None      # wall dummies an awake particle reads (all without sleep), see dummies
        self._asleep_in_tension = False
        self._rebuild_next = False   # a woken sleeper's row overflowed the table: rebuild before stepping
        self._near = None            # per particle: 1 if an awake mover lists it (sleep.mark_near_moving)
        self.awake_steps = 0         # particle-steps actually integrated (sleepers left out)

    def enable_sleep(self, speed_mps, n_quiet):
        """From now on particles slower than ``speed_mps`` for ``n_quiet`` steps sleep (sleep.py)."""
        self.sleep = (float(speed_mps), int(n_quiet))
        self._active = None

    def active(self, p):
        """Indices of the granular particles the step integrates (all of them without sleep)."""
        if self._active is None or (self.sleep is None and len(self._active) != p.nf):
            self._dummies = None
            if self.sleep is None:
                self._active = np.arange(p.nf, dtype=np.int64)
            else:
                self._active, self._asleep_in_tension = awake_set(p.quiet, self.sleep[1], p.art)
        return self._active

    def dummies(self, p):
        """Indices of the wall dummies whose extrapolated velocity and stress the step needs: those
        with an awake neighbour (sleep.dummies_read), all of them without sleep."""
        self.active(p)
        if self._dummies is None or (self.sleep is None and len(self._dummies) != len(p.pos) - p.nf):
            if self.sleep is None:
                self._dummies = np.arange(p.nf, len(p.pos), dtype=np.int64)
            else:
                self._dummies = dummies_read(p.nf, len(p.pos), self.nl.nbr, self.nl.nnb, p.quiet, self.sleep[1])
        return self._dummies

    def _update_sleep(self, p, act):
        if self.sleep is None:
            return
        if self._near is None or len(self._near) != p.nf:
            self._near = np.zeros(p.nf, np.uint8)
        changes, rowless = update_sleep(p.nf, p.vel, p.grad, p.acc, self.nl.nbr, self.nl.nnb, act, p.quiet,
                                        self.sleep[1], self.sleep[0], self._near)
        if changes:
            self._active = None
        if rowless:
            woke = np.flatnonzero((self.nl.nnb[:p.nf] == 0) & ~asleep_mask(p.quiet, self.sleep[1]))
            self._rebuild_next = not self.nl.fill_rows(woke, p.nf)

    def neighbours(self, p, force=False):
        if force or self._rebuild_next or self.nl.needs_rebuild(p.pos, p.nf):
            if self.nl.cell is not None and self.nl.n_builds % RESORT_EVERY == 0 and len(self.nl.cell) == len(p.pos):
                p = reorder(p, np.argsort(self.nl.cell[:p.nf], kind="stable"))
                self._active = None
            asleep = NO_SLEEPERS if self.sleep is None else asleep_mask(p.quiet, self.sleep[1]).astype(np.uint8)
            self.nl.build(p.pos, p.nf, asleep)
            self._dummies = None
            self._rebuild_next = False
            self._watch_crowding(p)
        return p

    def _watch_crowding(self, p):
        """Note a neighbour row CROWDING_FACTOR times fuller than the first build's median row (the
        settled lattice's interior); :meth:`check` reports it with the step and the time.

        A granular packing is at most 0.74 / 0.52 = 1.4 times denser than the loosest bed, so such a
        row means particles have collapsed onto each other (the pairing instability of SPH, or a
        pile-up on a wall): they no longer stand for a granular material, and every step would cost
        the square of the clump."""
        if p.nf == 0:
            return
        counts = self.nl.nnb[:p.nf]
        if self.typical_row is None:
            self.typical_row = max(float(np.median(counts)), 1.0)
        i = int(np.argmax(counts))
        self.crowded = (int(p.ids[i]), int(counts[i]), p.pos[i].copy()) if counts[i] > CROWDING_FACTOR * self.typical_row else None

    def guard(self, p):
        """The non-penetration guard of :func:`eq.kick_drift_2d` for the walls still present."""
        # the walls present change only when walls are removed, which changes the dummy count
        if getattr(self, "_guard_layout", None) != (p.nf, len(p.wall_id)):
            key = tuple(np.unique(p.wall_id[p.nf:]).tolist())
            s = self.setup
            near = GUARD_DISTANCE * s.spacing
            width = s.scene.lattice[0] * s.spacing
            guard = [s.span[0], s.span[1], near, near if eq.LEFT in key else -np.inf,
                     width - near if eq.RIGHT in key else np.inf, s.scene.lattice[1] * s.spacing + 4 * s.spacing]
            if s.dim == 3:
                near_y = GUARD_DISTANCE * s.spacing_y
                guard += [near_y, s.scene.depth_m - near_y]
            self._guard = np.array(guard)
            self._guard_layout = (p.nf, len(p.wall_id))
        return self._guard

    def time_step(self, p):
        s = self.setup
        c_max, u_max, a_max = step_limits(p.nf, p.c, p.vel, p.acc)
        nu = 0.0
        if s.kin is not None:
            nu = (eq3.max_kinetic_viscosity_3d if s.dim == 3 else eq.max_kinetic_viscosity_2d)(p.nf, p.rho, p.grad, s.kin)
        c_max = c_max if p.nf else s.c_ref
        dt = min(s.h / (c_max * (1 + 0.6 * s.alpha) + u_max), 0.25 * math.sqrt(s.h / max(s.gravity, a_max)))
        if nu > 0:
            dt = min(dt, 0.125 * s.h * s.h / nu)
        return s.dt_factor * dt

    def step(self, p, dt, damping=0.0, gravity=None):
        """One step; ``gravity`` (gx, gz) in m/s^2 in the x-z plane, default (0, -g) of the scene
        (the settling ramp scales it; the slope-stability test tilts it)."""
        s = self.setup
        gx, gz = (0.0, -s.gravity) if gravity is None else gravity
        p = self.neighbours(p)
        if s.dim == 3:
            return self._step_3d(p, dt, damping, gx, gz)
        nbr, nnb = self.nl.nbr, self.nl.nnb
        act = self.active(p)
        self.awake_steps += len(act)
        eq.extrapolate_wall_velocity_2d(p.pos, p.vel, p.rho, self.dummies(p), nbr, nnb, p.wall_id, eq.WALL_NORMALS, s.h, s.rho0)
        eq.velocity_gradient_2d(p.pos, p.vel, self.volumes(p), act, nbr, nnb, s.h, p.grad)
        n_art = eq.update_stress_2d(act, p.grad, dt, p.sig_s, p.strain, p.e_acc, p.rho, p.sig_m, p.art, p.c,
                                    s.law.arrays, s.qs, s.table, s.kin, s.eps_art)
        eq.extrapolate_wall_stress_2d(p.pos, p.rho, p.sig_m, self.dummies(p), nbr, nnb, s.h, gx, gz)
        eq.accelerations_2d(p.pos, p.vel, p.rho, p.mass, p.sig_m, p.art, p.c, act, nbr, nnb, p.wall_id, s.h,
                            s.w_dp, s.alpha, s.beta, gx, gz, n_art > 0 or self._asleep_in_tension, p.acc, p.wall_push)
        eq.kick_drift_2d(act, dt, p.acc, p.vel, p.pos, p.rho, p.sig_m, p.wall_push, s.mu_wall, s.depth_drag,
                         damping, self.guard(p))
        self._update_sleep(p, act)
        return p

    def _step_3d(self, p, dt, damping, gx, gz):
        s = self.setup
        nbr, nnb = self.nl.nbr, self.nl.nnb
        w = s.scene.depth_m
        act = self.active(p)
        self.awake_steps += len(act)
        eq3.extrapolate_wall_velocity_3d(p.pos, p.vel, p.rho, self.dummies(p), nbr, nnb, p.wall_id, eq3.WALL_NORMALS, s.h, s.rho0)
        eq3.velocity_gradient_3d(p.pos, p.vel, self.volumes(p), act, nbr, nnb, s.h, w, p.grad)
        n_art = eq3.update_stress_3d(act, p.grad, dt, p.sig_s, p.strain, p.e_acc, p.rho, p.sig_m, p.art, p.c,
                                     s.law.arrays, s.qs, s.table, s.kin, s.eps_art)
        eq3.extrapolate_wall_stress_3d(p.pos, p.rho, p.sig_m, self.dummies(p), nbr, nnb, p.wall_id, s.h, gx, gz)
        eq3.accelerations_3d(p.pos, p.vel, p.rho, p.mass, p.sig_m, p.art, p.c, act, nbr, nnb, p.wall_id, s.h,
                             s.w_dp, w, s.alpha, s.beta, gx, gz, n_art > 0 or self._asleep_in_tension, p.acc,
                             p.wall_push)
        eq3.kick_drift_3d(act, dt, p.acc, p.vel, p.pos, p.wall_push, s.mu_wall, damping, self.guard(p))
        self._update_sleep(p, act)
        return p

    def volumes(self, p):
        """m/rho of every particle, into a buffer kept between steps (no division per pair)."""
        if getattr(self, "_vol", None) is None or len(self._vol) != len(p.rho):
            self._vol = np.empty(len(p.rho))
        return np.divide(p.mass, p.rho, out=self._vol)

    def filter_density(self, p):
        """Shepard filter of the awake granular particles' bulk density (``sph.density_filter_every``;
        a sleeper keeps its density, and may have no row to filter with)."""
        s = self.setup
        out = np.empty(p.nf)
        if s.dim == 3:
            eq3.shepard_density_3d(p.pos, p.rho, p.mass, p.nf, self.nl.nbr, self.nl.nnb, s.h, s.scene.depth_m, out)
        else:
            eq.shepard_density_2d(p.pos, p.rho, p.mass, p.nf, self.nl.nbr, self.nl.nnb, s.h, out)
        act = self.active(p)
        p.rho[act] = out[act]

    def check(self, p, step, t, dt, stage="collapse"):
        """Raise InstabilityError naming the term, the particles, the step and the time."""
        s = self.setup
        if self.dt0 is None:
            self.dt0 = dt
        if not math.isfinite(dt) or dt < DT_COLLAPSE * self.dt0:
            raise InstabilityError(f"{stage} step {step}, t = {t:.6g} s: time step collapsed to {dt:.3g} s "
                                   f"(first step {self.dt0:.3g} s); sound speed {p.c[:p.nf].max():.3g} m/s")
        if self.crowded is not None:
            pid, count, pos = self.crowded
            raise InstabilityError(
                f"{stage} step {step}, t = {t:.6g} s, dt = {dt:.3g} s: particles clumping: particle {pid} at x = "
                f"{np.array2string(pos, precision=4)} m has {count} neighbours within the list radius, the settled "
                f"bed's rows {self.typical_row:.0f} (more than {CROWDING_FACTOR:g} times: denser than any granular "
                f"packing; the pairing instability). Lower sph.dt_factor (now {s.scene.sph['dt_factor']}) or raise "
                f"sph.artificial_stress (now {s.scene.sph['artificial_stress']}).")
        lo_x, hi_x, lo_z, hi_z = s.bounds
        if all_sound(p.nf, p.pos, p.vel, p.sig_s, p.acc, lo_x, hi_x, lo_z, hi_z, s.u_max):
            return
        code, i = first_bad(p.nf, p.pos, p.vel, p.sig_s, p.acc, lo_x, hi_x, lo_z, hi_z, s.u_max)
        if code == 0:
            return
        what = {1: "quasi-static stress (law update) is not finite",
                2: "acceleration (momentum equation: stress divergence, viscosity, artificial stress) is not finite",
                3: "velocity or position is not finite",
                4: f"speed exceeds the runaway limit {s.u_max:.3g} m/s = {RUNAWAY_FACTOR} sqrt(2 g H0)",
                5: f"particle left the domain x in [{lo_x:.4g}, {hi_x:.4g}] m, z in [{lo_z:.4g}, {hi_z:.4g}] m"}[code]
        bad = self._bad_particles(p, code)
        listed = ", ".join(str(int(p.ids[k])) for k in bad[:8]) + (" ..." if len(bad) > 8 else "")
        k = bad[0] if len(bad) else i
        raise InstabilityError(
            f"{stage} step {step}, t = {t:.6g} s, dt = {dt:.3g} s: {what}; {len(bad)} particle(s): {listed}; "
            f"first at x = {np.array2string(p.pos[k], precision=4)} m, u = {np.array2string(p.vel[k], precision=3)} m/s, "
            f"stress = {np.array2string(p.sig_s[k], precision=3)} Pa. "
            f"Lower sph.dt_factor (now {s.scene.sph['dt_factor']}) or check the law.")

    def _bad_particles(self, p, code):
        s = self.setup
        nf = p.nf
        if code == 1:
            return np.nonzero(~np.isfinite(p.sig_s).all(1))[0]
        if code == 2:
            return np.nonzero(~np.isfinite(p.acc).all(1))[0]
        if code == 3:
            return np.nonzero(~(np.isfinite(p.vel[:nf]).all(1) & np.isfinite(p.pos[:nf]).all(1)))[0]
        if code == 4:
            return np.nonzero((p.vel[:nf] ** 2).sum(1) > s.u_max ** 2)[0]
        lo_x, hi_x, lo_z, hi_z = s.bounds
        x, z = p.pos[:nf, 0], p.pos[:nf, -1]
        return np.nonzero((x < lo_x) | (x > hi_x) | (z < lo_z) | (z > hi_z))[0]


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


def kinetic_energy(p, depth):
    """J; ``depth`` scales the 2-D masses (per unit depth) to the channel (pass 1 in 3-D)."""
    nf = p.nf
    return 0.5 * depth * float((p.mass[:nf] * (p.vel[:nf] ** 2).sum(1)).sum())


def potential_energy(p, depth, g):
    nf = p.nf
    return depth * g * float((p.mass[:nf] * p.pos[:nf, -1]).sum())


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

    def __init__(self, scene, *, law=None, materials=None, out_dir=None, progress=None):
        self.setup = make_setup(scene, law, materials)
        self.scene = scene
        self.out_dir = Path(out_dir) if out_dir is not None else None
        if progress is None:
            progress = progress_wanted()
        self.progress = progress
        self.stepper = Stepper(self.setup)
        out = scene.output
        self.recorder = CollapseRecorder(self.out_dir or Path("."), self.setup.geometry, engine="sph",
                                         vtu=bool(out["vtu"]) and self.out_dir is not None,
                                         figures=bool(out["figures"]) and self.out_dir is not None)
        self.fields = set(out["fields"])
        self.p = None
        self.t = 0.0
        self.step_count = 0
        self.stage = "settle"
        self.settle_steps = 0
        self.settle_time = 0.0
        self.z0 = None
        self.next_output = 0.0
        self.n_outputs = 0
        self.stepping_wall = 0.0
        self.at_rest = False
        self.rest_since = None
        self.ke_ratio = None
        self.diagnosis = None

    # --- stages ------------------------------------------------------------------------------
    def settle(self):
        """Form the bed under gravity with all walls, until its kinetic energy is small.

        Gravity is ramped up linearly over the first SETTLE_RAMP of the stage (a quasi-static
        filling: the bed compacts monotonically, so the wall friction is mobilised as in a filled
        silo, Janssen 1895) and then held; velocities are relaxed at ``settle_damping_per_s``."""
        s = self.setup
        p = initial_particles(s)
        t_max = self.scene.physics["settle_time_s"]
        damping = self.scene.sph["settle_damping_per_s"]
        depth = s.mass_depth
        t = 0.0
        n = 0
        start = time.perf_counter()
        pe_ref = potential_energy(p, depth, s.gravity)
        ramp = SETTLE_RAMP * t_max
        while t < t_max:
            dt = self.stepper.time_step(p)
            p = self.stepper.step(p, dt, damping, (0.0, -s.gravity * min(1.0, t / ramp)) if ramp > 0 else None)
            t += dt
            n += 1
            self.stepper.check(p, n, t, dt, stage="settling")
            if n % 50 == 0 and t > ramp and kinetic_energy(p, depth) < SETTLE_KE_RATIO * pe_ref:
                break
        self.stepping_wall += time.perf_counter() - start
        p.vel[:] = 0.0
        self.settle_steps, self.settle_time = n, t
        self.p = remove_walls(p, self.scene.removed_walls)
        self.stepper.neighbours(self.p, force=True)
        self.z0 = self.p.pos[:self.p.nf, -1].copy()
        self.z0_ids = self.p.ids.copy()
        self.stage = "collapse"
        self.t = 0.0
        self.next_output = 0.0

    def collapse(self):
        sp = self.scene.sph
        t_end = sp["t_end_s"]
        interval = sp["output_interval_s"]
        every = sp["checkpoint_every"]
        self.stop_at_rest = sp["stop_at_rest"]
        filter_every = sp["density_filter_every"]
        depth = self.setup.mass_depth
        if sp["sleep_speed_mps"] > 0:
            dt = self.stepper.time_step(self.p)
            self.stepper.enable_sleep(sp["sleep_speed_mps"], max(2, math.ceil(sp["sleep_after_s"] / dt)))
        bar = self._bar(t_end)
        start = time.perf_counter()
        try:
            while True:
                if self.t >= self.next_output - 1e-12:
                    self.output()
                    self.next_output = self.n_outputs * interval
                    if every and self.out_dir is not None and self.n_outputs % every == 0:
                        self.write_checkpoint()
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
        return self.setup.mass_depth * self.setup.gravity * float((p.mass[:p.nf] * (z0[p.ids] - p.pos[:p.nf, -1])).sum())

    def _bar(self, total):
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(total=total, unit="s", desc=f"sph {self.scene.name}", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]")

    # --- outputs -----------------------------------------------------------------------------
    def frame_arrays(self):
        """Per-particle output arrays in the original particle order."""
        p = self.p
        nf = p.nf
        order = np.argsort(p.ids)
        out = {"positions": p.pos[:nf][order], "velocity": None, "packing": None, "stress": None,
               "strain": None, "point_data": {}}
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
            out["point_data"]["asleep"] = asleep_mask(p.quiet[order], self.stepper.sleep[1]).astype(np.float64)
        return out

    def final_particles(self):
        """The granular particles now, in the original particle order: time_s, positions (N, dim) m,
        velocities (N, dim) m/s, packing_fraction (N,) and mass (N,) kg (2-D: over the channel depth)."""
        p = self.p
        nf = p.nf
        order = np.argsort(p.ids)
        return {"time_s": self.t, "positions": p.pos[:nf][order], "velocities": p.vel[:nf][order],
                "packing_fraction": p.rho[:nf][order] / self.setup.materials.density_kgm3,
                "mass": p.mass[:nf][order] * self.setup.mass_depth}

    def output(self):
        a = self.frame_arrays()
        self.recorder.add_frame(self.t, a["positions"], 0.5 * self.setup.spacing, velocity=a["velocity"],
                                packing=a["packing"], stress=a["stress"], strain=a["strain"],
                                point_data=a["point_data"])
        if self.z0 is not None:
            self.recorder.add_energy(self.t, kinetic_energy(self.p, self.setup.mass_depth), self.released_potential())
        self.n_outputs += 1

    def summary(self):
        s = self.setup
        sc = self.scene
        law = s.law
        n_steps = self.settle_steps + self.step_count
        return {
            "engine": "sph", "scene": sc.name, "scene_source": sc.source, "kind": sc.kind,
            "status": "unstable" if self.diagnosis else "ok", "diagnosis": self.diagnosis,
            "n_particles": self.p.nf if self.p is not None else 0, "n_steps": n_steps,
            "n_settle_steps": self.settle_steps, "settle_time_s": self.settle_time,
            "t_end_s": self.t, "t_max_s": sc.sph["t_end_s"], "at_rest": bool(self.at_rest),
            "kinetic_over_released_energy": self.ke_ratio,
            "wall_time_s": getattr(self, "wall_time", self.stepping_wall),
            "stepping_wall_time_s": self.stepping_wall,
            "particle_steps_per_s": (self.p.nf * n_steps / self.stepping_wall) if self.stepping_wall > 0 else None,
            "awake_particle_steps_per_s": (self.stepper.awake_steps / self.stepping_wall
                                           if self.stepping_wall > 0 else None),
            "law": {"path": str(getattr(law, "path", "")), "description": law.data.get("description", ""),
                    "provenance": law.data.get("provenance", {}), "moduli_source": s.moduli_source},
            "materials": s.materials.as_dict(),
            "resolution": {"spacing_m": s.spacing, "h_m": s.h,
                           "lattice": list(sc.lattice) + ([s.depth_layers] if s.dim == 3 else []),
                           "dimension": s.dim, "depth_spacing_m": s.spacing_y if s.dim == 3 else None,
                           "front_back_walls": "mirror boundaries with wall friction" if s.dim == 3 else
                           ("Coulomb drag term" if s.depth_drag > 0 else "none (wide channel)")},
            "dt_factor": sc.sph["dt_factor"],
            "asleep_at_end": (int(np.count_nonzero(asleep_mask(self.p.quiet, self.stepper.sleep[1])))
                              if self.stepper.sleep is not None and self.p is not None else 0),
            "scene_values": sc.as_dict(),
        }

    def finish(self):
        return self.recorder.finish(self.summary()) if self.out_dir is not None else {**self.summary(), **self.recorder.deposit()}

    # --- checkpoints -------------------------------------------------------------------------
    def write_checkpoint(self):
        p = self.p
        arrays = {f"p_{k}": v for k, v in p.arrays().items()}
        meta = {"version": CHECKPOINT_VERSION, "nf": p.nf, "t": self.t, "step_count": self.step_count,
                "settle_steps": self.settle_steps, "settle_time": self.settle_time,
                "next_output": self.next_output, "n_outputs": self.n_outputs, "stepping_wall": self.stepping_wall,
                "n_builds": self.stepper.nl.n_builds, "awake_steps": self.stepper.awake_steps,
                "rest_since": self.rest_since,
                "scene": self.scene.as_dict(), "recorder": self.recorder.state()}
        blob = np.frombuffer(pickle.dumps(meta), dtype=np.uint8)
        with atomic_path(self.out_dir / CHECKPOINT) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=blob, z0=self.z0, z0_ids=self.z0_ids, **arrays)

    def dump_state(self, path):
        """The state at a blow-up, for diagnosis (finite arrays only; not an output product)."""
        arrays = {k: v for k, v in self.p.arrays().items() if np.all(np.isfinite(v))}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, nf=self.p.nf, **arrays)

    def restore_checkpoint(self):
        path = self.out_dir / CHECKPOINT
        if not path.is_file():
            raise InputError(f"--resume: no checkpoint {path}")
        with np.load(path) as data:
            meta = pickle.loads(data["meta"].tobytes())
            if meta.get("version") != CHECKPOINT_VERSION:
                raise InputError(f"{path}: checkpoint version {meta.get('version')}, expected {CHECKPOINT_VERSION}")
            if _resumable(meta["scene"]) != _resumable(self.scene.as_dict()):
                raise InputError(f"{path}: checkpoint was written for a different scene (or --set values); "
                                 f"only {sorted(RESUME_MAY_CHANGE)} may change on --resume")
            arr = {k[2:]: data[k].copy() for k in data.files if k.startswith("p_")}
            self.z0, self.z0_ids = data["z0"].copy(), data["z0_ids"].copy()
        self.p = Particles(nf=int(meta["nf"]), **arr)
        for key in ("t", "step_count", "settle_steps", "settle_time", "next_output", "n_outputs", "stepping_wall",
                    "rest_since"):
            setattr(self, key, meta[key])
        self.recorder.restore(meta["recorder"])
        self.stage = "collapse"
        self.stepper.nl.n_builds = int(meta["n_builds"])
        self.stepper.awake_steps = int(meta.get("awake_steps", 0))
        self.stepper.neighbours(self.p, force=True)


RESUME_MAY_CHANGE = ("sph.t_end_s", "sph.checkpoint_every", "output.vtu", "output.figures", "output.fields")


def _resumable(nested):
    """A scene dict without the keys a resumed run may change (extend t_end, outputs)."""
    out = {sec: dict(body) for sec, body in nested.items()}
    for key in RESUME_MAY_CHANGE:
        sec, name = key.split(".", 1)
        out.get(sec, {}).pop(name, None)
    return out


def run_collapse(scene, *, law=None, materials=None, out_dir=None, resume=False, progress=None, final_state=None):
    """Run a collapse scene; write outputs to ``out_dir`` (if given); return the summary dict.
    ``final_state``: a dict that receives :meth:`Run.final_particles` at the end (the Python API's particles).

    On a blow-up the frames written so far stay, summary.json records the diagnosis, and the
    InstabilityError is raised again."""
    start = time.perf_counter()
    import numba

    run = Run(scene, law=law, materials=materials, out_dir=out_dir, progress=progress)
    nx, nz = scene.lattice
    layers = scene.sph["depth_layers"] if scene.physics["dimension"] == 3 else 1
    numba.set_num_threads(thread_count(nx * nz * layers))
    if resume:
        run.restore_checkpoint()
    try:
        if run.stage == "settle":
            run.settle()
        run.collapse()
    except InstabilityError as exc:
        run.diagnosis = str(exc)
        if out_dir is not None and run.p is not None:
            run.dump_state(Path(out_dir) / "instability_state.npz")
        run.wall_time = time.perf_counter() - start
        if out_dir is not None and run.recorder.last is not None:
            run.finish()
        elif out_dir is not None:
            from hybridgran.io.files import write_json
            write_json(Path(out_dir) / "summary.json", run.summary())
        raise
    run.wall_time = time.perf_counter() - start
    summary = run.finish()
    run.summary_data = summary
    if final_state is not None:
        final_state.update(run.final_particles())
    return summary
