"""What each ``hybridgran bench`` suite runs (:data:`SUITES`) and the settings its sections share;
the sizes are chosen for a quiet 2-core machine."""

from dataclasses import dataclass, field

from hybridgran.bench.stability import StabilityGrid
from hybridgran.config.scene import SCHEMA

# the scenes' time-step factor (hybridgran.config.scene): the default the studies mark and sweep around
DEFAULT_DT_FACTOR = SCHEMA["sph.dt_factor"].default
# What counts as "the same answer" for a skip (and the resolution of the benchmark's comparisons).
TOLERANCE = {"err_runout_rel": 0.02, "err_height_rel": 0.02, "err_angle_deg": 1.0, "err_profile_l2": 0.01}

# The resolution, time-step and stability sweeps run the 2-D form (side-wall drag): their coarse
# spacings are wider than three particle layers across the 5 mm channel allow in quasi-3-D. The
# throughput rows run the scene as it is (the built-in scenes are quasi-3-D).
PLANE = {"physics.dimension": 2}
MINI_BED = {
    **PLANE,
    "column.width_m": 0.02,
    "column.height_m": 0.015,
    "domain.length_m": 0.08,
    "physics.settle_time_s": 0.03,
    "sph.t_end_s": 0.2,
    "sph.output_interval_s": 0.02,
}
QUIET = {"output.vtu": False, "output.figures": False, "sph.checkpoint_every": 0}
# a few hundred particles at a scene's own spacing and depth layers: a warm-up that loads the kernels
WARM_UP_BED = {"column.width_m": 0.02, "column.height_m": 0.015, "domain.length_m": 0.08}
TINY_DEM = {
    "column.width_m": 0.012,
    "column.height_m": 0.012,
    "domain.length_m": 0.05,
    "dem.t_end_s": 0.3,
    "output.vtu": False,
    "output.figures": False,
}


@dataclass(frozen=True)
class Suite:
    """Everything a suite runs. Spacings in m (coarse to fine), grain diameters in m."""

    name: str
    description: str
    scene: str = "one-sided"
    sph_settings: dict = field(default_factory=dict)  # on top of the scene for every SPH case
    spacings: tuple = ()
    dt_factors: tuple = (DEFAULT_DT_FACTOR, DEFAULT_DT_FACTOR / 2)
    default_spacing: float = 1.23e-3
    default_dt_factor: float = DEFAULT_DT_FACTOR
    reference_repeats: int = 2  # the finest SPH run again from perturbed starts
    throughput_settings: dict = field(default_factory=dict)
    throughput_steps: int = 100
    throughput_spacings: tuple = (1.23e-3,)
    memory_counts: tuple = ()
    scaling_counts: tuple = ()  # particles of each size of the scaling section, 2-D and quasi-3-D
    depth_layers: tuple = ()  # the depth section's layer counts across the channel (run to rest)
    postprocess_frames: tuple = (5, 40)
    postprocess_atoms: int = 300
    stability: StabilityGrid = None
    stability_settings: dict = field(default_factory=dict)
    skips: bool = True
    skip_repeats: int = 2  # alternating timed runs with / without each skip
    skip_spread_repeats: int = 4  # the skips' baseline again from perturbed starts
    dem_settings: dict = field(default_factory=dict)
    dem_grid: tuple = ()  # (grain diameter, dt factor), coarse to fine
    dem_default: tuple = (SCHEMA["dem.grain_diameter_m"].default, SCHEMA["dem.dt_factor"].default)  # the scenes'
    dem_overhead: bool = True
    shared_machine_scene: str = "one-sided"  # the SPH collapse timed alone and beside a busy process
    shared_machine_settings: dict = field(default_factory=dict)
    shared_machine_repeats: int = 2  # alternating runs of each kind
    shear_grid: tuple = ()  # ({ShearPreset overrides}, ...) ; reference first
    peer: bool = False
    case_timeout_s: float = 300.0


SUITES = {
    "smoke": Suite(
        "smoke",
        "every section at its smallest (development check)",
        sph_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.04, "physics.settle_time_s": 0.01},
        spacings=(3.0e-3, 2.5e-3, 2.0e-3, 1.5e-3),
        default_spacing=2.0e-3,
        throughput_settings={**QUIET, **PLANE, "sph.spacing_m": 4e-3, "physics.settle_time_s": 0.005},
        throughput_steps=20,
        throughput_spacings=(4e-3,),
        memory_counts=(2000,),
        scaling_counts=(10_000, 20_000),
        postprocess_frames=(3, 12),
        postprocess_atoms=100,
        stability=StabilityGrid(
            dt_factors=(DEFAULT_DT_FACTOR, 3.0), spacings=(2.5e-3,), aspect_ratios=(2.0,), timeout_s=120
        ),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.03, "physics.settle_time_s": 0.01},
        dem_settings={**TINY_DEM, "dem.t_end_s": 0.1},
        dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.2)),
        reference_repeats=1,
        skip_repeats=1,
        skip_spread_repeats=1,
        shared_machine_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.04, "physics.settle_time_s": 0.01},
        case_timeout_s=180,
    ),
    "quick": Suite(
        "quick",
        "miniature paper bed (20 x 15 mm): 4 resolutions x 2 safety factors, throughput on the paper "
        "scene, a small stability sweep, skips, post-processor memory, tiny DEM study and overhead",
        sph_settings={**MINI_BED, **QUIET},
        spacings=(2.5e-3, 1.9e-3, 1.4e-3, 1.0e-3),
        default_spacing=1.4e-3,
        throughput_settings={**QUIET, "physics.settle_time_s": 0.01},
        throughput_steps=100,
        throughput_spacings=(1.23e-3,),
        memory_counts=(20000,),
        scaling_counts=(10_000, 100_000),
        postprocess_frames=(5, 50),
        postprocess_atoms=300,
        stability=StabilityGrid(
            dt_factors=(DEFAULT_DT_FACTOR, 3.0, 30.0),
            spacings=(2.5e-3,),
            aspect_ratios=(0.5, 3.0),
            packings=(0.55,),
            stiffness=(4.0,),
            timeout_s=120,
        ),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.08, "physics.settle_time_s": 0.02},
        dem_settings=TINY_DEM,
        dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.4), (1.5e-3, 0.2), (1.2e-3, 0.2)),
        skip_repeats=3,
        skip_spread_repeats=2,
        shared_machine_settings={**QUIET, "physics.settle_time_s": 0.01, "sph.t_end_s": 0.15},  # a short run
        case_timeout_s=300,
    ),
    "full": Suite(
        "full",
        "paper bed at 5 resolutions x 2 safety factors, DEM grain size and time step, shear-cell "
        "particle count and Vs, SPH memory at 1e5 and 1e6 particles, cost against size to 1e6, the "
        "paper bed with 3 / 5 / 7 layers across the channel, PySPH peer, full stability sweep",
        sph_settings={**QUIET, **PLANE, "sph.t_end_s": 1.0},
        spacings=(2.46e-3, 1.74e-3, 1.23e-3, 0.87e-3, 0.615e-3),
        default_spacing=1.23e-3,
        throughput_settings={**QUIET, "physics.settle_time_s": 0.02},
        throughput_steps=500,
        throughput_spacings=(1.23e-3, 0.615e-3),
        memory_counts=(100_000, 1_000_000),
        scaling_counts=(10_000, 100_000, 1_000_000),
        depth_layers=(3, 5, 7),
        postprocess_frames=(20, 400),
        postprocess_atoms=2000,
        stability=StabilityGrid(
            dt_factors=(0.375, 0.75, 1.5, 2.0, 3.0, 4.0),
            spacings=(4e-3, 2.5e-3, 1.6e-3, 1.0e-3),
            aspect_ratios=(0.5, 1.0, 2.0, 3.0, 4.0),
            packings=(0.52, 0.57, 0.62),
            stiffness=(0.25, 4.0, 16.0),
            default_spacing=1.6e-3,
            long_factor=10.0,
            disorder=0.3,
            timeout_s=600,
        ),
        stability_settings={**MINI_BED, **QUIET, "sph.t_end_s": 0.3},
        dem_settings={"output.vtu": False, "output.figures": False},
        dem_grid=((1.8e-3, 0.2), (1.5e-3, 0.4), (1.5e-3, 0.2), (1.5e-3, 0.1), (1.2e-3, 0.2), (1.0e-3, 0.2)),
        shear_grid=(
            {"velocity_mps": 0.001},
            {"velocity_mps": 0.003},
            {"velocity_mps": 0.01},
            {"velocity_mps": 0.01, "natoms": 3000},
            {"velocity_mps": 0.01, "natoms": 6000},
        ),
        peer=True,
        shared_machine_settings=QUIET,  # the paper bed to rest, as `hybridgran collapse` runs it
        case_timeout_s=3600,
    ),
}
