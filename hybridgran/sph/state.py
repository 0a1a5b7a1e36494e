"""The state of an SPH collapse run: the constants fixed for a run (:class:`Setup`, from the scene,
the law and the materials) and the particles (:class:`Particles`), with the operations on them
that are no time step: the initial lattice bed, removing walls, re-ordering, the energies.
"""

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from hybridgran.column.geometry import CollapseGeometry, floor_span
from hybridgran.config.materials import load_materials
from hybridgran.config.scene import LAW_FORMS
from hybridgran.constitutive.lawfile import Law
from hybridgran.errors import InputError
from hybridgran.sph.kernels.constitutive import Kinetic, QuasiStatic, elastic_moduli_table, steady_friction
from hybridgran.sph.kernels.smoothing import SUPPORT, w2, w3
from hybridgran.sph.walls import WALL_NAMES, extrude_over_depth, n_layers, wall_particles

RUNAWAY_FACTOR = 10.0  # |u| > 10 sqrt(2 g H0): runaway


@dataclass(frozen=True)
class Setup:
    """Everything that stays fixed during a run (SI)."""

    scene: object
    law: object
    materials: object
    dim: int  # 2: plane strain; 3: the channel's depth resolved
    spacing: float  # in the x-z plane
    spacing_y: float  # across the depth (3-D), = depth / depth_layers
    depth_layers: int  # 3-D particle layers across the depth (1 in 2-D)
    h: float
    rho0: float
    mass: float  # kg (3-D) or kg per m of depth (2-D)
    qs: QuasiStatic
    table: np.ndarray
    moduli_source: str
    kin: object  # Kinetic or None (kinetic stress off)
    alpha: float
    beta: float
    eps_art: float
    w_dp: float
    summation_gain: float  # sum_j V0 W_ij over the ideal lattice (lattice_summation_gain)
    gravity: float
    mu_wall: float
    depth_drag: float  # channel depth W for the 2-D side-wall drag, 0 = off
    c_ref: float
    dt_factor: float
    u_max: float
    layers: int
    span: tuple
    bounds: tuple  # lo_x, hi_x, lo_z, hi_z for the "left the domain" check
    geometry: CollapseGeometry
    k0: float  # at-rest ratio of the settled stress (geostatic_stress)
    janssen_length: float  # m; inf where the front/back walls carry no friction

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
    quiet: np.ndarray = field(default=None)  # steps in a row below the sleep speed (sleep.py)
    sig_int: np.ndarray = field(default=None)  # intact quasi-static stress: sig_s = (phi/phi_c)^n sig_int
    sig0: np.ndarray = field(default=None)  # settled geostatic stress (geostatic_stress)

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
        if self.sig_int is None:
            self.sig_int = self.sig_s.copy()
        if self.sig0 is None:
            self.sig0 = np.zeros_like(self.sig_s)

    ALL = ("pos", "vel", "rho", "mass", "sig_m", "art", "c", "wall_id")
    MOVING = ("sig_s", "sig_int", "sig0", "strain", "e_acc", "ids", "grad", "acc", "wall_push", "quiet")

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
    qs = QuasiStatic(
        rho_lo,
        rho_hi,
        rho0 * g * spacing,
        ph["phi_critical"],
        ph["phi_exponent"],
        rho_p,
        rho_lo,
        drho,
        **form_scalars(scene.law_form, law, rho0, materials.diameter_m),
    )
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
    k0 = jaky_k0(shear_plane_friction(qs, law, rho0))
    side_friction = (ph["side_wall_friction"] if dim == 2 else True) and materials.wall_friction > 0
    janssen = scene.depth_m / (2 * materials.wall_friction * k0) if side_friction else math.inf
    w_dp = w3((spacing * spacing * spacing_y) ** (1.0 / 3.0), h) if dim == 3 else w2(spacing, h)
    return Setup(
        scene=scene,
        law=law,
        materials=materials,
        dim=dim,
        spacing=spacing,
        spacing_y=spacing_y,
        depth_layers=depth_layers,
        h=h,
        rho0=rho0,
        mass=mass,
        qs=qs,
        table=table,
        moduli_source=source,
        kin=kin,
        alpha=sp["artificial_viscosity"],
        beta=sp["artificial_viscosity_beta"],
        eps_art=sp["artificial_stress"],
        w_dp=w_dp,
        summation_gain=lattice_summation_gain(dim, spacing, spacing_y, h),
        gravity=g,
        mu_wall=materials.wall_friction,
        depth_drag=scene.depth_m if ph["side_wall_friction"] and dim == 2 else 0.0,
        c_ref=c_ref,
        dt_factor=sp["dt_factor"],
        u_max=RUNAWAY_FACTOR * math.sqrt(2 * g * height),
        layers=layers,
        span=span,
        bounds=bounds,
        geometry=geometry,
        k0=k0,
        janssen_length=janssen,
    )


def form_scalars(form, law, rho0, diameter):
    """The QuasiStatic fields of the law form (sph/kernels/constitutive.py)."""
    out = {"form": LAW_FORMS.index(form), "mu_floor": steady_friction(law, rho0) if form == "elastoplastic" else 0.0}
    level = law.data.get("stress_level")
    if level is not None:
        out.update(level_ref=float(level["reference_Pa"]), level_exp=float(level["exponent"]))
    if form == "elastoplastic" and law.dilatancy is not None:
        out.update(dil_k=float(law.dilatancy["k"]), dil_phi_c=float(law.dilatancy["phi_c"]))
    if form == "mu_i":
        mu_i = law.mu_i
        if mu_i is None:
            raise InputError(
                f"{getattr(law, 'path', 'law file')}: law.form = 'mu_i' needs the law's 'mu_i' section "
                "(mu_s, mu_2, I0); this law has none"
            )
        out.update(diameter=float(diameter), mu_s=float(mu_i["mu_s"]), mu_2=float(mu_i["mu_2"]), i0=float(mu_i["I0"]))
    return out


def lattice_summation_gain(dim, spacing, spacing_y, h):
    """sum_j V0 W(|x_i - x_j|) over the bed's infinite lattice (V0 the lattice cell): the summed
    density sum_j m_j W_ij of a particle inside the settled bed over its density, so summed / gain
    reads rho0 there (in 3-D the front/back walls' mirror images continue the lattice)."""
    reach = math.ceil(SUPPORT * h / min(spacing, spacing_y))
    k = np.arange(-reach, reach + 1)
    if dim == 2:
        gx, gz = np.meshgrid(k * spacing, k * spacing)
        return float(sum(w2(r, h) for r in np.hypot(gx, gz).ravel()) * spacing * spacing)
    gx, gy, gz = np.meshgrid(k * spacing, k * spacing_y, k * spacing)
    r = np.sqrt(gx**2 + gy**2 + gz**2).ravel()
    return float(sum(w3(x, h) for x in r) * spacing * spacing * spacing_y)


def shear_plane_friction(qs, law, rho):
    """tan of the friction angle the form carries at bulk density rho: tau/sigma_zz on the plane of a
    steady simple shear, the Coulomb friction of Jaky's K0 (F4 = tau/P itself is not one). The
    elastoplastic cone sqrt(J2) <= mu_m sqrt(3) p returns the normal stresses to equal, sqrt(J2) =
    tau: sqrt(3) mu_ss; the mu_i cone sqrt(J2) <= mu p gives mu_s. The paper form keeps its settled
    normals sigma0 (K0 sigma_zz, K0 sigma_zz, sigma_zz), so P = sigma_zz sqrt(1 + 2 K0^2) there:
    mu = F4 sqrt(1 + 2 K0^2) with K0 = jaky_k0(mu), solved by fixed-point iteration."""
    if qs.form == LAW_FORMS.index("mu_i"):
        return qs.mu_s
    f4 = steady_friction(law, rho)
    if qs.form != LAW_FORMS.index("paper"):
        return math.sqrt(3.0) * f4
    mu = f4
    for _ in range(50):  # a contraction: |d mu / d mu| < 0.2 for any F4 < 1
        mu = f4 * math.sqrt(1.0 + 2.0 * jaky_k0(mu) ** 2)
    return mu


def jaky_k0(mu):
    """At-rest earth pressure ratio K0 = 1 - sin(atan mu) (Jaky 1944)."""
    return 1.0 - math.sin(math.atan(mu))


def geostatic_stress(setup, pos, n_sig):
    """The settled stress at the positions of the lattice bed: sigma_zz the weight of the column
    above (Janssen's where the front/back walls carry friction), sigma_xx = sigma_yy = K0 sigma_zz
    (sph/kernels/constitutive.py). In 3-D the walls' share of the weight reaches them through
    sigma_yz = mu_w K0 sigma_zz (1 - 2 y / W), linear across the depth W: the vertical balance
    d sigma_zz/dz + d sigma_yz/dy = -rho g of the Janssen slice, resolved."""
    z = pos[:, -1]
    depth = np.maximum(setup.scene.lattice[1] * setup.spacing - z, 0.0)
    lam = setup.janssen_length
    weight = setup.rho0 * setup.gravity
    szz = weight * (depth if math.isinf(lam) else lam * -np.expm1(-depth / lam))
    out = np.zeros((len(z), n_sig))
    out[:, 0] = out[:, 1] = setup.k0 * szz
    out[:, 2] = szz
    if n_sig == 6 and not math.isinf(lam):
        out[:, 4] = setup.mu_wall * setup.k0 * szz * (1.0 - 2.0 * pos[:, 1] / setup.scene.depth_m)
    return out


def initial_particles(setup):
    """The lattice bed at the scene's packing, in its geostatic stress, inside all three walls."""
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
    p = Particles(
        nf=nf,
        pos=np.ascontiguousarray(pos),
        vel=np.zeros((n, dim)),
        rho=np.full(n, setup.rho0),
        mass=np.full(n, setup.mass),
        sig_m=np.zeros((n, n_sig)),
        art=np.zeros((n, 3)),
        c=np.full(n, setup.c_ref),
        wall_id=np.concatenate([np.full(nf, -1), wall_ids]).astype(np.int64),
        sig_s=geostatic_stress(setup, bed, n_sig),
        strain=np.zeros((nf, n_sig)),
        e_acc=np.zeros(nf),
        ids=np.arange(nf),
        grad=np.zeros((nf, dim * dim)),
        acc=np.zeros((nf, dim)),
        wall_push=np.zeros((nf, 4 if dim == 3 else 3)),
    )
    p.sig0[:] = p.sig_s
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
    keep[p.nf :] = ~np.isin(p.wall_id[p.nf :], gone)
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


def kinetic_energy(p, depth):
    """J; ``depth`` scales the 2-D masses (per unit depth) to the channel (pass 1 in 3-D)."""
    nf = p.nf
    return 0.5 * depth * float((p.mass[:nf] * (p.vel[:nf] ** 2).sum(1)).sum())


def potential_energy(p, depth, g):
    nf = p.nf
    return depth * g * float((p.mass[:nf] * p.pos[:nf, -1]).sum())
