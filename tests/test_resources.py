"""Resource checks before work: memory and time estimates against the machine (monkeypatched limits,
no big runs), and the shear cell's engine parameters checked before LAMMPS starts."""

import math
import re
import warnings
from dataclasses import replace

import pytest

from hybridgran.cli import calibrate as calibrate_cli
from hybridgran.cli import estimates, main
from hybridgran.config.materials import load_materials
from hybridgran.config.scene import load_scene
from hybridgran.dem import shearcell
from hybridgran.errors import HybridgranWarning, InputError


def small_machine(monkeypatch, available_bytes, cpus=2):
    monkeypatch.setattr(
        estimates,
        "machine",
        lambda: {"total_bytes": 2 * available_bytes, "available_bytes": available_bytes, "cpus": cpus},
    )


def test_machine_reads_proc_meminfo():
    host = estimates.machine()
    assert 0 < host["available_bytes"] <= host["total_bytes"] < math.inf and host["cpus"] >= 1


def test_sph_memory_counts_every_depth_layer():
    three = load_scene("one-sided", {"sph.depth_layers": 3})
    six = load_scene("one-sided", {"sph.depth_layers": 6})
    nx, nz = three.lattice
    n3, _, m3, _, _ = estimates.sph_cost(three)
    n6, _, m6, _, _ = estimates.sph_cost(six)
    assert (n3, n6) == (3 * nx * nz, 6 * nx * nz)
    assert m6 - m3 == pytest.approx(3 * nx * nz * estimates.SPH_BYTES_PER_PARTICLE[3])


def test_the_particle_cap_counts_the_depth_layers():
    spacing = math.sqrt(0.08 * 0.059 / 2e6)  # 2e6 particles a layer on the one-sided 80 x 59 mm bed
    load_scene("one-sided", {"physics.dimension": 2, "sph.spacing_m": spacing})  # 2e6: allowed
    with pytest.raises(InputError, match=r"depth_layers.*gives 6\d{6} particles; must give <= 5e6"):
        load_scene("one-sided", {"physics.dimension": 3, "sph.depth_layers": 3, "sph.spacing_m": spacing})


def test_a_run_that_cannot_fit_is_refused_with_the_numbers(monkeypatch):
    small_machine(monkeypatch, 1e9)
    estimates.check_machine("a run", 0.99e9, 1.0)  # fits
    with pytest.raises(
        InputError, match=r"a run: needs about 1\.50 GB of memory, this machine has 1\.00 GB available of 2\.00 GB"
    ):
        estimates.check_machine("a run", 1.5e9, 1.0)


def test_a_long_run_is_warned_of_unless_yes(monkeypatch):
    small_machine(monkeypatch, 1e12)
    with pytest.warns(HybridgranWarning, match=r"a run: estimated to take about 3\.0 h \(over 2\.0 h\) on 2 CPU"):
        estimates.check_machine("a run", 1.0, 3 * 3600.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        estimates.check_machine("a run", 1.0, 3 * 3600.0, yes=True)
        estimates.check_machine("a run", 1.0, 3600.0)


@pytest.mark.parametrize(
    "argv",
    [
        ["collapse", "--scene", "one-sided"],
        ["crosscheck", "--engine", "lammps"],
        ["validate", "--preset", "quick"],
        ["calibrate", "--preset", "quick"],
    ],
)
def test_every_command_refuses_a_run_the_machine_cannot_hold(argv, tmp_path, monkeypatch, capsys):
    small_machine(monkeypatch, 10e6)  # 10 MB: less than any run's process
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(r"error: .*needs about [\d.]+ GB of memory, .* 0\.01 GB available", err[0])
    assert not (out / "summary.json").exists()


def test_collapse_memory_estimate_is_the_sum_of_its_parts(monkeypatch, capsys):
    scene = load_scene("one-sided")
    n, _, memory, _, _ = estimates.sph_cost(scene)
    assert memory == estimates.SPH_BASE_BYTES + n * estimates.SPH_BYTES_PER_PARTICLE[3]
    small_machine(monkeypatch, memory * 0.999)
    assert main(["collapse", "--dry-run"]) == 0  # a dry run only prints
    assert f"peak memory (the process): {memory / 1e6:.0f} MB" in capsys.readouterr().out


# ---- the shear cell's parameters, checked before LAMMPS starts ------------------------------------
@pytest.fixture
def glass():
    return load_materials()


def test_too_few_grains_for_the_measurement_cell_are_refused(glass):
    cfg = shearcell.PRESETS["quick"]
    with pytest.raises(InputError, match=r"--natoms 10: .* gap of -[\d.]+ mm .* use --natoms >= (\d+)") as err:
        calibrate_cli.check_preset(replace(cfg, natoms=10), glass)
    least = int(re.search(r">= (\d+)", str(err.value)).group(1))
    calibrate_cli.check_preset(replace(cfg, natoms=least), glass)  # the bound it names is enough
    with pytest.raises(InputError, match="--natoms"):
        calibrate_cli.check_preset(replace(cfg, natoms=least - 15), glass)


def test_a_plate_speed_past_the_dense_regime_is_refused(glass):
    cfg = shearcell.PRESETS["quick"]
    gap, d = shearcell.gap_estimate_m(cfg, glass), glass.diameter_m
    sigma = min(cfg.normal_stresses_Pa)  # the largest I at a fixed speed: the lowest normal stress
    v_limit = 0.5 * math.sqrt(sigma / glass.density_kgm3) * gap / d  # I = (Vs / gap) d / sqrt(sigma / rho)
    calibrate_cli.check_preset(replace(cfg, velocity_mps=0.99 * v_limit), glass)
    with pytest.raises(InputError, match=rf"I = 0\.505 at {sigma:g} Pa .* use --velocity <= {v_limit:.3g}"):
        calibrate_cli.check_preset(replace(cfg, velocity_mps=1.01 * v_limit), glass)


def test_a_time_step_past_the_rayleigh_criterion_is_refused(glass):
    with pytest.raises(InputError, match=r"dt_factor 0\.8 x the Rayleigh time; must be <= 0\.5"):
        calibrate_cli.check_preset(replace(shearcell.PRESETS["quick"], dt_factor=0.8), glass)


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--natoms", "10"], "use --natoms >= "),
        (["--velocity", "5"], "dense flow"),
        (["--velocity", "-1"], "must be finite and > 0"),
        (["--velocity", "nan"], "must be finite and > 0"),
        (["--jobs", "0"], "must be >= 1"),
        (["--np", "0"], "must be >= 1"),
    ],
)
def test_calibrate_refuses_bad_engine_parameters_before_lammps(flags, message, tmp_path, capsys):
    try:
        rc = main(["calibrate", *flags, "--out", str(tmp_path / "c")])
    except SystemExit as exc:  # argparse's own one line
        rc = exc.code
    assert rc == 2 and message in capsys.readouterr().err


def test_a_slower_plate_scales_the_calibration_time(glass):
    cfg = shearcell.PRESETS["quick"]
    slow = replace(cfg, velocity_mps=1e-5)
    steady = sum(
        c.strain * (2 if c.unload else 1) / c.velocity_mps for c in shearcell.cases_of(cfg, glass) if c.path == "steady"
    )
    quasi = [c for c in shearcell.cases_of(slow, glass) if c.path != "steady"]
    expected = (steady + sum(c.strain * 2 / 1e-5 for c in quasi)) / sum(
        c.strain * (2 if c.unload else 1) / c.velocity_mps for c in shearcell.cases_of(cfg, glass)
    )
    assert calibrate_cli.speed_ratio(cfg, slow, glass) == pytest.approx(expected)
    assert all(c.unload for c in quasi)


MEASURE_LMP = """
import resource, subprocess, sys
subprocess.run(sys.argv[2:], cwd=sys.argv[1], capture_output=True, check=True)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""


@pytest.mark.slow
@pytest.mark.lammps
def test_the_dem_memory_estimate_holds_at_a_size_it_was_not_measured_at(tmp_path):
    """The line through the peaks at 2,171 and 17,368 grains placed, at 1 mm grains (about 7,000)."""
    import subprocess
    import sys

    from hybridgran import engines
    from hybridgran.dem import collapse

    scene = collapse.resolve_scene("one-sided", "quick", {"dem.grain_diameter_m": 1.0e-3})
    glass = load_materials()
    variables = {**collapse.deck_variables(scene, glass, "lammps"), "t_settle_max": 0.05, "t_max": 0.01}
    engine = engines.get("lammps")
    cmd = engine.command(engines.deck_path(engine.deck_name), variables)
    peak = int(
        subprocess.run(
            [sys.executable, "-c", MEASURE_LMP, str(tmp_path), *cmd],
            env=engine.environment(),
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    placed = int(re.search(r"HYBRIDGRAN grains (\d+)", (tmp_path / "log.lammps").read_text()).group(1))
    assert placed == pytest.approx(estimates.DEM_OVERFILL * collapse.estimated_grains(scene, glass), rel=0.01)
    assert estimates.dem_bytes(placed, 1) == pytest.approx(peak, rel=0.15)
