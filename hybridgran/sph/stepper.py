"""One time step of the SPH collapse (:class:`Stepper`), its time-step rule and its blow-up checks;
the kernels (:mod:`hybridgran.sph.kernel_calls`) own the arithmetic, ``dimension = 2`` plane strain
(:mod:`hybridgran.sph.kernels.equations2d`) or ``dimension = 3`` the channel's depth resolved
(:mod:`hybridgran.sph.kernels.equations3d`).

One step (symplectic Euler, stress updated with the newest velocity):
  1. neighbour table (rebuilt when a pair within the support would be missing, see neighbours.py;
     particles re-sorted by cell every ``resort_every`` builds);
  2. dummies take the mirrored velocity and density of their granular neighbours;
  3. corrected velocity gradient -> sigma_s, strain, e_acc, rho (continuity) -> momentum stress;
  4. dummies take the extrapolated stress (Adami et al. 2012);
  5. accelerations; u += dt a; Coulomb wall impulses; x += dt u.

Time step, recomputed every step:
  dt = C min( h / (c_max (1 + 0.6 alpha) + |u|_max),  sqrt(h / max(g, |a|_max)) / 4,  h^2 / (8 nu_max),
               0.02 / |div u|_max )
with c = sqrt(max(A1, A4 P) / rho_b) from the law's stiffness (Monaghan 1992; Morris et al. 1997).
The last bound keeps the explicit continuity update to a few per cent of density per step: the
stiffness is taken at the step's starting density and climbs steeply with it (a parted particle
carries none until it is back at its parting density), so an unresolved landing gives back more
energy than it took (docs/measurements.md).

Over 400 lines because the step is one sequence: its kernels must run in the order above (the
stable velocity-stress coupling), and the blow-up checks read the arrays of that same step.
"""

import math
import time
from types import SimpleNamespace

import numpy as np

from hybridgran.errors import InstabilityError
from hybridgran.sph import kernel_calls
from hybridgran.sph.kernels.checks import all_sound, first_bad, step_limits
from hybridgran.sph.kernels.constitutive import PAPER
from hybridgran.sph.kernels.equations2d import LEFT, RIGHT
from hybridgran.sph.kernels.neighbours import NO_SLEEPERS, NeighbourList
from hybridgran.sph.kernels.sleep import asleep_mask, awake_set
from hybridgran.sph.kernels.smoothing import SUPPORT
from hybridgran.sph.lawrange import LawRangeTally
from hybridgran.sph.state import RUNAWAY_FACTOR, reorder

DT_COLLAPSE = 1e-3  # dt below 1e-3 of the first step's: collapsed
GUARD_DISTANCE = 0.25  # non-penetration guard: closest approach to a wall face, in spacings
RESORT_EVERY = 10  # neighbour-table builds between cell re-sorts
DENSITY_CHANGE_PER_STEP = 0.02  # |div u| dt, before the factor C (module docstring)
CROWDING_FACTOR = 4.0  # a neighbour row this many times the settled bed's: particles clumping


class KernelTimer:
    """Exclusive wall time per name of the calls it wraps (a wrapped call inside another is not
    counted twice): the step breakdown of :mod:`hybridgran.bench.throughput`, through :meth:`Stepper.time_kernels`."""

    def __init__(self):
        self.spent = {}  # name: s
        self._inner = []  # per open call: time spent in wrapped calls inside it

    def wrap(self, name, fn):
        def timed(*args, **kwargs):
            self._inner.append(0.0)
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                total = time.perf_counter() - start
                inner = self._inner.pop()
                self.spent[name] = self.spent.get(name, 0.0) + total - inner
                if self._inner:
                    self._inner[-1] += total

        return timed


def kernel_table(timer=None):
    """The entry points of :mod:`hybridgran.sph.kernel_calls` as attributes, each booked in ``timer``
    (a :class:`KernelTimer`) under its kernel's module and name if one is given."""
    table = {}
    for name in kernel_calls.__all__:
        fn = getattr(kernel_calls, name)
        module = kernel_calls.kernel_module(name).replace("hybridgran.sph.", "")
        table[name] = fn if timer is None else timer.wrap(f"{module}.{name}", fn)
    return SimpleNamespace(**table)


class Stepper:
    """Advances Particles by one step with the kernels the scene needs.

    ``resort_every``: neighbour-table builds between re-sorts of the particles by cell (locality);
    a huge value keeps the order the particles have (the bench's random-order throughput)."""

    def __init__(self, setup, *, resort_every=RESORT_EVERY):
        self.setup = setup
        self.resort_every = resort_every
        self.kernels = kernel_table()  # kernel_calls' entry points, timed ones after time_kernels
        self._build = None  # NeighbourList.build, or a timed wrapper of it (time_kernels)
        self.nl = NeighbourList(
            SUPPORT * setup.h,
            setup.scene.sph["neighbour_skin"] * SUPPORT * setup.h,
            mirror_depth=setup.scene.depth_m if setup.dim == 3 else 0.0,
        )
        self.dt0 = None
        self.typical_row = None  # median neighbour-row length of the first build
        self.crowded = None  # (particle id, row length, position) of an over-full row, see _watch_crowding
        self.sleep = None  # (v_s m/s, n_quiet steps) once settled particles may sleep
        self._active = None  # indices of the particles awake, rebuilt when that set changes
        self._dummies = None  # wall dummies an awake particle reads (all without sleep), see dummies
        self._asleep_in_tension = False
        self._rebuild_next = False  # a woken sleeper's row overflowed the table: rebuild before stepping
        self._near = None  # per particle: 1 if an awake mover lists it (sleep.mark_near_moving)
        self.awake_steps = 0  # particle-steps actually integrated (sleepers left out)
        self.law_range = LawRangeTally(setup.law.arrays)  # particle-steps outside the law's data
        self._guard = None  # the wall guard of kick_drift, for the walls in _guard_layout
        self._guard_layout = None  # (granular count, particle count) the guard was made for
        self._vol = None  # buffer of the particle volumes m/rho

    def time_kernels(self, timer):
        """Book the time of every kernel call and neighbour-table build in ``timer`` (a
        :class:`KernelTimer`; None: stop), under the kernel's module and name, e.g.
        ``kernels.equations3d.velocity_gradient_3d`` and ``NeighbourList.build``."""
        self.kernels = kernel_table(timer)
        self._build = None if timer is None else timer.wrap("NeighbourList.build", self.nl.build)

    def state(self):
        """What the next steps depend on besides the particles (a checkpoint): the neighbour table,
        the sleep settings and sets, the first step's dt and row length (the blow-up checks), the tallies.
        A set derived once and kept (the awake set, its tension flag) is saved, not re-derived."""
        return {
            "nl": self.nl.state(),
            "dt0": self.dt0,
            "typical_row": self.typical_row,
            "sleep": self.sleep,
            "active": self._active,
            "dummies": self._dummies,
            "asleep_in_tension": bool(self._asleep_in_tension),
            "rebuild_next": self._rebuild_next,
            "awake_steps": self.awake_steps,
            "law_range": self.law_range.state(),
        }

    def restore(self, state):
        """Inverse of :meth:`state`."""
        self.nl.restore(state["nl"])
        self.dt0, self.typical_row = state["dt0"], state["typical_row"]
        self.sleep = None if state["sleep"] is None else (float(state["sleep"][0]), int(state["sleep"][1]))
        self._active, self._dummies = state["active"], state["dummies"]
        self._asleep_in_tension = bool(state["asleep_in_tension"])
        self._rebuild_next = bool(state["rebuild_next"])
        self.awake_steps = int(state["awake_steps"])
        self.law_range.restore(state["law_range"])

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
                self._dummies = self.kernels.dummies_read(
                    nf=p.nf, n=len(p.pos), nbr=self.nl.nbr, nnb=self.nl.nnb, quiet=p.quiet, n_quiet=self.sleep[1]
                )
        return self._dummies

    def _update_sleep(self, p, act):
        if self.sleep is None:
            return
        if self._near is None or len(self._near) != p.nf:
            self._near = np.zeros(p.nf, np.uint8)
        changes, rowless = self.kernels.update_sleep(
            nf=p.nf,
            vel=p.vel,
            grad=p.grad,
            acc=p.acc,
            nbr=self.nl.nbr,
            nnb=self.nl.nnb,
            active=act,
            quiet=p.quiet,
            n_quiet=self.sleep[1],
            v_sleep=self.sleep[0],
            near=self._near,
        )
        if changes:
            self._active = None
        if rowless:
            woke = np.flatnonzero((self.nl.nnb[: p.nf] == 0) & ~asleep_mask(p.quiet, self.sleep[1]))
            self._rebuild_next = not self.nl.fill_rows(woke, p.nf)

    def neighbours(self, p, force=False):
        if force or self._rebuild_next or self.nl.needs_rebuild(p.pos, p.nf):
            if (
                self.nl.cell is not None
                and self.nl.n_builds % self.resort_every == 0
                and len(self.nl.cell) == len(p.pos)
            ):
                p = reorder(p, np.argsort(self.nl.cell[: p.nf], kind="stable"))
                self._active = None
            asleep = NO_SLEEPERS if self.sleep is None else asleep_mask(p.quiet, self.sleep[1]).astype(np.uint8)
            (self._build or self.nl.build)(p.pos, p.nf, asleep)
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
        counts = self.nl.nnb[: p.nf]
        if self.typical_row is None:
            self.typical_row = max(float(np.median(counts)), 1.0)
        i = int(np.argmax(counts))
        self.crowded = (
            (int(p.ids[i]), int(counts[i]), p.pos[i].copy()) if counts[i] > CROWDING_FACTOR * self.typical_row else None
        )

    def guard(self, p):
        """The non-penetration guard of the kick-drift kernels for the walls still present."""
        # the walls present change only when walls are removed, which changes the dummy count
        if self._guard_layout != (p.nf, len(p.wall_id)):
            key = tuple(np.unique(p.wall_id[p.nf :]).tolist())
            s = self.setup
            near = GUARD_DISTANCE * s.spacing
            width = s.scene.lattice[0] * s.spacing
            guard = [
                s.span[0],
                s.span[1],
                near,
                near if LEFT in key else -np.inf,
                width - near if RIGHT in key else np.inf,
                s.scene.lattice[1] * s.spacing + 4 * s.spacing,
            ]
            if s.dim == 3:
                near_y = GUARD_DISTANCE * s.spacing_y
                guard += [near_y, s.scene.depth_m - near_y]
            self._guard = np.array(guard)
            self._guard_layout = (p.nf, len(p.wall_id))
        return self._guard

    def time_step(self, p):
        s = self.setup
        c_max, u_max, a_max, div_max = step_limits(p.nf, p.c, p.vel, p.acc, p.grad)
        nu = 0.0
        if s.kin is not None:
            k = self.kernels
            nu = (k.max_kinetic_viscosity_3d if s.dim == 3 else k.max_kinetic_viscosity_2d)(
                nf=p.nf, rho=p.rho, grad=p.grad, kin=s.kin
            )
        c_max = c_max if p.nf else s.c_ref
        dt = min(s.h / (c_max * (1 + 0.6 * s.alpha) + u_max), 0.25 * math.sqrt(s.h / max(s.gravity, a_max)))
        if nu > 0:
            dt = min(dt, 0.125 * s.h * s.h / nu)
        if div_max > 0:
            dt = min(dt, DENSITY_CHANGE_PER_STEP / div_max)
        return s.dt_factor * dt

    def step(self, p, dt, damping=0.0, gravity=None):
        """One step; ``gravity`` (gx, gz) in m/s^2 in the x-z plane, default (0, -g) of the scene
        (the slope-stability test tilts it)."""
        s = self.setup
        gx, gz = (0.0, -s.gravity) if gravity is None else gravity
        p = self.neighbours(p)
        if s.dim == 3:
            return self._step_3d(p, dt, damping, gx, gz)
        nbr, nnb = self.nl.nbr, self.nl.nnb
        k = self.kernels
        act = self.active(p)
        self.awake_steps += len(act)
        self.law_range.add(act, p.rho, p.e_acc)  # the densities the stress update evaluates the law at
        k.extrapolate_wall_velocity_2d(
            pos=p.pos,
            vel=p.vel,
            rho=p.rho,
            dummies=self.dummies(p),
            nbr=nbr,
            nnb=nnb,
            wall_id=p.wall_id,
            h=s.h,
            rho0=s.rho0,
        )
        k.velocity_gradient_2d(
            pos=p.pos, vel=p.vel, vol=self.volumes(p), active=act, nbr=nbr, nnb=nnb, h=s.h, grad=p.grad
        )
        n_art = k.update_stress_2d(
            active=act,
            grad=p.grad,
            dt=dt,
            sig_s=p.sig_s,
            sig_int=p.sig_int,
            sig0=p.sig0,
            strain=p.strain,
            e_acc=p.e_acc,
            rho=p.rho,
            sig_m=p.sig_m,
            art=p.art,
            c=p.c,
            law=s.law.arrays,
            qs=s.qs,
            table=s.table,
            kin=s.kin,
            eps_art=s.eps_art,
        )
        k.extrapolate_wall_stress_2d(
            pos=p.pos, rho=p.rho, sig_m=p.sig_m, dummies=self.dummies(p), nbr=nbr, nnb=nnb, h=s.h, gx=gx, gz=gz
        )
        k.accelerations_2d(
            pos=p.pos,
            vel=p.vel,
            rho=p.rho,
            mass=p.mass,
            sig_m=p.sig_m,
            art=p.art,
            c=p.c,
            active=act,
            nbr=nbr,
            nnb=nnb,
            wall_id=p.wall_id,
            h=s.h,
            w_dp=s.w_dp,
            alpha=s.alpha,
            beta=s.beta,
            gx=gx,
            gz=gz,
            any_art=n_art > 0 or self._asleep_in_tension,
            acc=p.acc,
            wall_push=p.wall_push,
        )
        k.kick_drift_2d(
            active=act,
            dt=dt,
            acc=p.acc,
            vel=p.vel,
            pos=p.pos,
            rho=p.rho,
            sig_m=p.sig_m,
            wall_push=p.wall_push,
            mu_wall=s.mu_wall,
            depth=s.depth_drag,
            damping=damping,
            guard=self.guard(p),
        )
        self._update_sleep(p, act)
        return p

    def _step_3d(self, p, dt, damping, gx, gz):
        s = self.setup
        nbr, nnb = self.nl.nbr, self.nl.nnb
        w = s.scene.depth_m
        k = self.kernels
        act = self.active(p)
        self.awake_steps += len(act)
        self.law_range.add(act, p.rho, p.e_acc)  # the densities the stress update evaluates the law at
        k.extrapolate_wall_velocity_3d(
            pos=p.pos,
            vel=p.vel,
            rho=p.rho,
            dummies=self.dummies(p),
            nbr=nbr,
            nnb=nnb,
            wall_id=p.wall_id,
            h=s.h,
            rho0=s.rho0,
        )
        k.velocity_gradient_3d(
            pos=p.pos, vel=p.vel, vol=self.volumes(p), active=act, nbr=nbr, nnb=nnb, h=s.h, depth=w, grad=p.grad
        )
        n_art = k.update_stress_3d(
            active=act,
            grad=p.grad,
            dt=dt,
            sig_s=p.sig_s,
            sig_int=p.sig_int,
            sig0=p.sig0,
            strain=p.strain,
            e_acc=p.e_acc,
            rho=p.rho,
            sig_m=p.sig_m,
            art=p.art,
            c=p.c,
            law=s.law.arrays,
            qs=s.qs,
            table=s.table,
            kin=s.kin,
            eps_art=s.eps_art,
        )
        k.extrapolate_wall_stress_3d(
            pos=p.pos,
            rho=p.rho,
            sig_m=p.sig_m,
            dummies=self.dummies(p),
            nbr=nbr,
            nnb=nnb,
            wall_id=p.wall_id,
            h=s.h,
            gx=gx,
            gz=gz,
        )
        k.accelerations_3d(
            pos=p.pos,
            vel=p.vel,
            rho=p.rho,
            mass=p.mass,
            sig_m=p.sig_m,
            art=p.art,
            c=p.c,
            active=act,
            nbr=nbr,
            nnb=nnb,
            wall_id=p.wall_id,
            h=s.h,
            w_dp=s.w_dp,
            depth=w,
            alpha=s.alpha,
            beta=s.beta,
            gx=gx,
            gz=gz,
            any_art=n_art > 0 or self._asleep_in_tension,
            acc=p.acc,
            wall_push=p.wall_push,
        )
        k.kick_drift_3d(
            active=act,
            dt=dt,
            acc=p.acc,
            vel=p.vel,
            pos=p.pos,
            wall_push=p.wall_push,
            mu_wall=s.mu_wall,
            damping=damping,
            guard=self.guard(p),
        )
        self._update_sleep(p, act)
        return p

    def volumes(self, p):
        """m/rho of every particle, into a buffer kept between steps (no division per pair)."""
        if self._vol is None or len(self._vol) != len(p.rho):
            self._vol = np.empty(len(p.rho))
        return np.divide(p.mass, p.rho, out=self._vol)

    def filter_density(self, p):
        """Re-estimate the bulk density of the awake parted particles (``sph.density_filter_every``):
        the larger of the Shepard-filtered density and the summed density over the lattice's gain
        (:func:`hybridgran.sph.state.lattice_summation_gain`), the latter at most the bed's rho0 (it
        is there to find crowds; a disordered packing sums a few per cent above a lattice of the same
        density); their tension moves with it. A parted particle carries no stress that would restore
        its density, so continuity alone leaves one loosened amid the dense deposit (Shepard lifts it
        to its neighbours') and lets parted particles crowd unresisted (the summation sees the crowd:
        they carry again). In the paper form, whose stress follows its strain, none of this applies.
        A compressive particle keeps its continuity density, which its stress has answered all along
        (filtered too, fine beds clumped: docs/measurements.md), save one looser than phi_c, the
        loose phase, which takes its neighbours' (Shepard's) density, in every form. A sleeper keeps
        its density, and may have no row to filter with."""
        s = self.setup
        shepard, summed = np.empty(p.nf), np.empty(p.nf)
        kernel = self.kernels.shepard_density_3d if s.dim == 3 else self.kernels.shepard_density_2d
        kernel(
            pos=p.pos,
            rho=p.rho,
            mass=p.mass,
            nf=p.nf,
            nbr=self.nl.nbr,
            nnb=self.nl.nnb,
            h=s.h,
            depth=s.scene.depth_m,
            out=shepard,
            summed=summed,
        )
        act = self.active(p)
        is_parted = p.sig_int[act, :3].sum(axis=1) <= 0.0
        loose = act[~is_parted & (p.rho[act] < s.qs.phi_critical * s.qs.rho_particle)]
        p.rho[loose] = shepard[loose]
        if s.qs.form == PAPER:  # its stress follows its strain, which a density does not move
            return
        parted = act[is_parted]
        rho_old = p.rho[parted]
        crowd = np.minimum(summed[parted] / s.summation_gain, s.rho0)
        p.rho[parted] = np.maximum(shepard[parted], crowd)
        self.kernels.shift_parted_tension(
            active=parted, sig_int=p.sig_int, rho_old=rho_old, rho=p.rho, table=s.table, qs=s.qs
        )

    def check(self, p, step, t, dt, stage="collapse"):
        """Raise InstabilityError naming the term, the particles, the step and the time."""
        s = self.setup
        if self.dt0 is None:
            self.dt0 = dt
        if not math.isfinite(dt) or dt < DT_COLLAPSE * self.dt0:
            raise InstabilityError(
                f"{stage} step {step}, t = {t:.6g} s: time step collapsed to {dt:.3g} s "
                f"(first step {self.dt0:.3g} s); sound speed {p.c[: p.nf].max():.3g} m/s"
            )
        if self.crowded is not None:
            pid, count, pos = self.crowded
            raise InstabilityError(
                f"{stage} step {step}, t = {t:.6g} s, dt = {dt:.3g} s: particles clumping: particle {pid} at x = "
                f"{np.array2string(pos, precision=4)} m has {count} neighbours within the list radius, the settled "
                f"bed's rows {self.typical_row:.0f} (more than {CROWDING_FACTOR:g} times: denser than any granular "
                f"packing; the pairing instability). Lower sph.dt_factor (now {s.scene.sph['dt_factor']}) or raise "
                f"sph.artificial_stress (now {s.scene.sph['artificial_stress']})."
            )
        lo_x, hi_x, lo_z, hi_z = s.bounds
        if all_sound(p.nf, p.pos, p.vel, p.sig_s, p.acc, lo_x, hi_x, lo_z, hi_z, s.u_max):
            return
        code, i = first_bad(p.nf, p.pos, p.vel, p.sig_s, p.acc, lo_x, hi_x, lo_z, hi_z, s.u_max)
        if code == 0:
            return
        what = {
            1: "quasi-static stress (law update) is not finite",
            2: "acceleration (momentum equation: stress divergence, viscosity, artificial stress) is not finite",
            3: "velocity or position is not finite",
            4: f"speed exceeds the runaway limit {s.u_max:.3g} m/s = {RUNAWAY_FACTOR} sqrt(2 g H0)",
            5: f"particle left the domain x in [{lo_x:.4g}, {hi_x:.4g}] m, z in [{lo_z:.4g}, {hi_z:.4g}] m",
        }[code]
        bad = self._bad_particles(p, code)
        listed = ", ".join(str(int(p.ids[k])) for k in bad[:8]) + (" ..." if len(bad) > 8 else "")
        k = bad[0] if len(bad) else i
        raise InstabilityError(
            f"{stage} step {step}, t = {t:.6g} s, dt = {dt:.3g} s: {what}; {len(bad)} particle(s): {listed}; "
            f"first at x = {np.array2string(p.pos[k], precision=4)} m, "
            f"u = {np.array2string(p.vel[k], precision=3)} m/s, "
            f"stress = {np.array2string(p.sig_s[k], precision=3)} Pa. "
            f"Lower sph.dt_factor (now {s.scene.sph['dt_factor']}) or check the law."
        )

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
            return np.nonzero((p.vel[:nf] ** 2).sum(1) > s.u_max**2)[0]
        lo_x, hi_x, lo_z, hi_z = s.bounds
        x, z = p.pos[:nf, 0], p.pos[:nf, -1]
        return np.nonzero((x < lo_x) | (x > hi_x) | (z < lo_z) | (z > hi_z))[0]
