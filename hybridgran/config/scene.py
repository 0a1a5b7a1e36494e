"""Collapse scenes: a validated TOML schema (units in the key names) shared by the SPH solver and
the DEM cross-check, the built-in scenes and ``--set section.key=value`` overrides.

A scene is a column of grains (``[column]``) standing on a floor (``[domain] length_m``) between a
left wall at x = 0 and a right wall at x = width; the walls named in ``[walls] remove`` are taken
away at t = 0 of the collapse: ``["right"]`` is the one-sided collapse (paper Fig. 4),
``["left", "right"]`` the two-sided one (Fig. 3), ``[]`` a bed that stays in its box.

``[sph]``, ``[physics]`` and ``[law]`` (``form``: which reading of the law) belong to the SPH
solver; ``[dem]`` is reserved for the DEM collapse, whose engineer extends :data:`DEM_FIELDS`.
"""

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType

from hybridgran.config.schema import Field, nest, parse_overrides, read_toml, validate
from hybridgran.errors import InputError

OUTPUT_FIELDS = ("velocity", "packing_fraction", "stress", "strain", "shear_strain")
LAW_FORMS = ("elastoplastic", "paper", "mu_i")  # sph.kernels.constitutive: the quasi-static stress forms

SPH_FIELDS = {
    "sph.spacing_m": Field(float, lo=0.0, lo_open=True, hi=1.0, help="initial particle spacing"),
    "sph.hfac": Field(float, 1.3, lo=1.0, hi=2.5, help="smoothing length over spacing"),
    "sph.dt_factor": Field(float, 1.5, lo=0.0, lo_open=True, hi=1000.0, help="time-step safety factor C"),
    "sph.artificial_viscosity": Field(float, 0.1, lo=0.0, hi=10.0, help="Monaghan alpha"),
    "sph.artificial_viscosity_beta": Field(float, 0.0, lo=0.0, hi=10.0, help="Monaghan beta"),
    "sph.artificial_stress": Field(float, 0.3, lo=0.0, hi=2.0, help="Gray et al. epsilon"),
    "sph.t_end_s": Field(float, 1.0, lo=0.0, lo_open=True, hi=1000.0, help="collapse time limit"),
    "sph.output_interval_s": Field(float, 0.01, lo=0.0, lo_open=True, hi=1000.0),
    "sph.checkpoint_every": Field(int, 10, lo=0, hi=10**6, help="outputs between checkpoints (0: none)"),
    "sph.neighbour_skin": Field(float, 0.1, lo=0.0, hi=1.0, help="Verlet skin over kernel support"),
    "sph.initial_disorder": Field(
        float,
        0.0,
        lo=0.0,
        hi=0.5,
        help="random displacement of the initial lattice, up to +-value/2 spacings per axis (0: a perfect lattice)",
    ),
    "sph.seed": Field(int, 1, lo=0, hi=2**31 - 1, help="seed of the initial disorder"),
    "sph.stop_at_rest": Field(bool, True, help="end the collapse once the deposit is at rest (false: run to t_end_s)"),
    # 30: the example of LIGGGHTS's fix sph/density/corr shepard (after Liu & Liu 2003, Smoothed Particle
    # Hydrodynamics, p. 449): continuity alone leaves single particles loosened amid a dense deposit; it
    # re-estimates the parted and loose particles only (Stepper.filter_density)
    "sph.density_filter_every": Field(
        int, 30, lo=0, hi=10**6, help="steps between re-estimates of parted and loose particles' density (0: never)"
    ),
    "sph.sleep_speed_mps": Field(
        float,
        1e-3,
        lo=0.0,
        hi=1.0,
        help="collapse: particles slower than this (m/s) "
        "for sleep_after_s, with no faster neighbour, sleep (left out of the step) until a "
        "neighbour moves faster (0: never)",
    ),
    "sph.sleep_after_s": Field(
        float, 0.01, lo=0.0, lo_open=True, hi=10.0, help="time below sleep_speed_mps before a particle sleeps"
    ),
    "sph.depth_layers": Field(int, 3, lo=1, hi=64, help="dimension 3: particle layers across the channel depth"),
    "sph.settle_damping_per_s": Field(float, 300.0, lo=0.0, hi=1e5, help="velocity relaxation while settling"),
}

PHYSICS_FIELDS = {
    "physics.kinetic_stress": Field(bool, True, help="add the kinetic-theory collisional stress"),
    "physics.dimension": Field(
        int,
        2,
        choices=(2, 3),
        help="2 = plane strain (side walls as a drag); "
        "3 = the channel's depth resolved (front/back walls as boundaries)",
    ),
    "physics.gravity_mps2": Field(float, 9.81, lo=0.0, lo_open=True, hi=100.0),
    "physics.initial_packing": Field(float, 0.6, lo=0.3, hi=0.74, help="packing of the lattice bed"),
    "physics.phi_critical": Field(float, 0.523, lo=0.1, hi=0.74),
    "physics.phi_exponent": Field(float, 6.0, lo=0.0, hi=50.0),
    "physics.settle_time_s": Field(float, 0.08, lo=0.0, hi=100.0, help="longest settling stage"),
    "physics.side_wall_friction": Field(
        bool,
        True,
        help="dimension 2 only: Coulomb drag of the front/back walls "
        "(in 3-D they are boundaries with the wall friction)",
    ),
}

LAW_FIELDS = {
    "law.form": Field(
        str,
        "elastoplastic",
        choices=LAW_FORMS,
        help="SPH quasi-static stress: 'paper' eqs 1-6 as written, 'elastoplastic' the hypoelastic-plastic "
        "reading, 'mu_i' the mu(I) rheology (the law's mu_i section); see sph/kernels/constitutive.py",
    ),
}

# The DEM cross-check's keys; the DEM engineer adds to this dict.
DEM_FIELDS = {
    "dem.grain_diameter_m": Field(float, 1.5e-3, lo=0.0, lo_open=True, hi=0.1),
    "dem.depth_treatment": Field(str, "walls", choices=("walls", "periodic")),
    "dem.dt_factor": Field(float, 0.2, lo=0.0, lo_open=True, hi=0.5, help="time step / Rayleigh time"),
    "dem.t_end_s": Field(float, 2.0, lo=0.0, lo_open=True, hi=100.0, help="collapse time limit"),
    "dem.output_interval_s": Field(float, 0.01, lo=0.0, lo_open=True, hi=10.0, help="dump interval"),
    "dem.seed": Field(int, 4242, lo=1, hi=2**31 - 1, help="insertion and size RNG seed"),
    "dem.liggghts_rolling": Field(str, "epsd2", choices=("epsd2", "cdt"), help="LIGGGHTS rolling model"),
}

SCHEMA = {
    "scene.name": Field(str, ""),
    "scene.description": Field(str, ""),
    "column.width_m": Field(float, lo=0.0, lo_open=True, hi=100.0, help="column width (one-sided L0)"),
    "column.height_m": Field(float, lo=0.0, lo_open=True, hi=100.0, help="column height H0"),
    "column.depth_m": Field(float, 0.005, lo=0.0, lo_open=True, hi=100.0, help="channel depth W"),
    "domain.length_m": Field(float, lo=0.0, lo_open=True, hi=1000.0, help="floor length"),
    "walls.remove": Field(list, ["right"], choices=("left", "right")),
    "output.vtu": Field(bool, True),
    "output.vtu_compression": Field(
        str, "none", choices=("none", "zlib", "lzma"), help="VTU frames raw (fastest to write) or compressed"
    ),
    "output.figures": Field(bool, True),
    "output.fields": Field(list, list(OUTPUT_FIELDS), choices=OUTPUT_FIELDS),
    **SPH_FIELDS,
    **PHYSICS_FIELDS,
    **LAW_FIELDS,
    **DEM_FIELDS,
}


@dataclass(frozen=True)
class Scene:
    """A validated scene: ``values`` maps 'section.key' to its value; attribute access by section
    (``scene.sph['spacing_m']``) or by the shortcuts below."""

    name: str
    source: str
    values: MappingProxyType

    def section(self, name):
        prefix = name + "."
        return MappingProxyType({k[len(prefix) :]: v for k, v in self.values.items() if k.startswith(prefix)})

    @property
    def sph(self):
        return self.section("sph")

    @property
    def physics(self):
        return self.section("physics")

    @property
    def law_form(self):
        return self.values["law.form"]

    @property
    def dem(self):
        return self.section("dem")

    @property
    def output(self):
        return self.section("output")

    @property
    def width_m(self):
        return self.values["column.width_m"]

    @property
    def height_m(self):
        return self.values["column.height_m"]

    @property
    def depth_m(self):
        return self.values["column.depth_m"]

    @property
    def floor_length_m(self):
        return self.values["domain.length_m"]

    @property
    def removed_walls(self):
        return tuple(sorted(set(self.values["walls.remove"])))

    @property
    def kind(self):
        """'one-sided', 'two-sided' or 'static' (nothing removed)."""
        return {0: "static", 1: "one-sided", 2: "two-sided"}[len(self.removed_walls)]

    @property
    def spacing_m(self):
        return self.values["sph.spacing_m"]

    @property
    def lattice(self):
        """(columns, layers) of the initial particle lattice in the x-z plane."""
        return (max(1, int(round(self.width_m / self.spacing_m))), max(1, int(round(self.height_m / self.spacing_m))))

    def as_dict(self):
        return nest(dict(self.values))


def builtin_scenes():
    """Names of the scenes shipped with the package."""
    folder = Path(str(resources.files("hybridgran") / "data" / "scenes"))
    return sorted(p.stem for p in folder.glob("*.toml"))


def scene_path(name_or_path):
    """A built-in scene name or a path to a scene TOML."""
    text = str(name_or_path)
    if text in builtin_scenes():
        return Path(str(resources.files("hybridgran") / "data" / "scenes" / f"{text}.toml"))
    path = Path(text)
    if not path.is_file():
        raise InputError(f"scene {text!r}: not a built-in scene ({', '.join(builtin_scenes())}) and no such file")
    return path


def load_scene(name_or_path, overrides=None):
    """Load and validate a scene. ``overrides``: {'section.key': value} or a list of 'key=value'
    strings (``--set``), applied on top of the file before validation."""
    path = scene_path(name_or_path)
    raw = read_toml(path)
    if overrides:
        if not isinstance(overrides, dict):
            overrides = parse_overrides(list(overrides), SCHEMA)
        for key, value in overrides.items():
            if key not in SCHEMA:
                raise InputError(f"--set {key}: unknown key; known keys: {sorted(SCHEMA)}")
            value = SCHEMA[key].check(key, value, "--set")  # blame the override, not the scene file
            section, name = key.split(".", 1)
            raw.setdefault(section, {})[name] = value
    where = str(path)
    flat = validate(raw, SCHEMA, where)
    check_scene(flat, where)
    name = flat["scene.name"] or path.stem
    return Scene(name=name, source=str(path), values=MappingProxyType(flat))


def check_scene(flat, where):
    """Cross-field checks: the lattice fits the bed, the floor is as long as the column, times agree."""
    width, height = flat["column.width_m"], flat["column.height_m"]
    spacing = flat["sph.spacing_m"]
    limit = 0.5 * min(width, height)
    if spacing > limit:
        raise InputError(
            f"{where}: 'sph.spacing_m' = {spacing!r} is too large for the bed "
            f"({width} m x {height} m); must be <= {limit} (two particles across)"
        )
    if len(set(flat["walls.remove"])) != len(flat["walls.remove"]):
        raise InputError(f"{where}: 'walls.remove' lists a wall twice: {flat['walls.remove']}")
    if flat["walls.remove"] and flat["domain.length_m"] < width:
        raise InputError(
            f"{where}: 'domain.length_m' = {flat['domain.length_m']!r} is shorter than the "
            f"column; must be >= column.width_m = {width}"
        )
    if flat["sph.output_interval_s"] > flat["sph.t_end_s"]:
        raise InputError(
            f"{where}: 'sph.output_interval_s' = {flat['sph.output_interval_s']!r} must be "
            f"<= sph.t_end_s = {flat['sph.t_end_s']}"
        )
    if flat["physics.dimension"] == 3:
        depth, layers = flat["column.depth_m"], flat["sph.depth_layers"]
        support = 2.0 * flat["sph.hfac"] * (spacing * spacing * depth / layers) ** (1.0 / 3.0)
        if support > depth:
            raise InputError(
                f"{where}: dimension 3: the kernel support {support:.4g} m (2 hfac x mean spacing) "
                f"exceeds the channel depth column.depth_m = {depth}; the front/back mirrors need "
                f"support <= depth: use a smaller 'sph.spacing_m' or more 'sph.depth_layers'"
            )
    n = math.ceil(width / spacing) * math.ceil(height / spacing)
    if flat["physics.dimension"] == 3:
        n *= flat["sph.depth_layers"]
    if n > 5_000_000:
        raise InputError(
            f"{where}: 'sph.spacing_m' = {spacing!r} (x 'sph.depth_layers' in dimension 3) gives {n} particles; "
            "must give <= 5e6"
        )
