"""The SPH run counts the particle-steps at which the law is evaluated outside its valid density
range (summary.json ``law_clamped_fraction``) and warns once when there are any."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from hybridgran.config.scene import load_scene
from hybridgran.errors import LawRangeWarning
from hybridgran.sph.kernels.checks import law_range_scan
from hybridgran.sph.run import run_collapse
from hybridgran.sph.stepper import Stepper

# a 2-D one-sided bed of 16 x 12 particles for 0.02 s (as in test_api.py); no sleep, so every
# granular particle is in every step's stress update
TINY = {
    "physics.dimension": 2,
    "sph.spacing_m": 0.005,
    "sph.t_end_s": 0.02,
    "sph.sleep_speed_mps": 0.0,
    "output.vtu": False,
    "output.figures": False,
}
# a law of looser beds: the embedded law with its density range put at 1390-1488 kg/m3 (the range of the
# calibration of 2026-12-13); the scenes' packing 0.6 of 2500 kg/m3 grains is 1500 kg/m3, above it
RHO_LO, RHO_HI = 1390.0, 1488.0


@pytest.fixture(scope="module")
def loose_law(tmp_path_factory):
    from hybridgran.constitutive.lawfile import default_law_path

    data = json.loads(default_law_path().read_text())
    data["valid_range"]["bulk_density_kgm3"] = [RHO_LO, RHO_HI]
    path = tmp_path_factory.mktemp("law") / "loose_law.json"
    path.write_text(json.dumps(data))
    return path


def test_scan_counts_against_numpy():
    rng = np.random.default_rng(3)
    rho = rng.uniform(1300.0, 1600.0, 500)
    e_acc = rng.uniform(0.0, 0.5, 500)
    active = np.sort(rng.choice(500, 300, replace=False))
    n_rho, r_min, r_max, n_strain, e_max = law_range_scan(active, rho, e_acc, RHO_LO, RHO_HI, 0.27)
    r, e = rho[active], e_acc[active]
    assert n_rho == np.count_nonzero((r < RHO_LO) | (r > RHO_HI))
    assert (r_min, r_max, e_max) == (r.min(), r.max(), e.max())
    assert n_strain == np.count_nonzero(e > 0.27)


def test_bed_denser_than_the_law_is_counted_and_warned_once(monkeypatch, loose_law):
    """The fraction equals a count of the densities each step starts from, taken independently."""
    outside, total = [], []
    step = Stepper.step

    def counting_step(self, p, *args, **kwargs):
        rho = p.rho[: p.nf]
        outside.append(np.count_nonzero((rho < RHO_LO) | (rho > RHO_HI)))
        total.append(p.nf)
        return step(self, p, *args, **kwargs)

    monkeypatch.setattr(Stepper, "step", counting_step)
    scene = load_scene("one-sided", TINY)
    with pytest.warns(LawRangeWarning) as record:
        summary = run_collapse(scene, law=loose_law, progress=False)
    assert len([w for w in record if issubclass(w.category, LawRangeWarning)]) == 1
    assert outside[0] == total[0]  # the lattice starts at 0.6 x 2500 = 1500 kg/m3, above the range
    assert summary["law_clamped_fraction"] == sum(outside) / sum(total)
    assert summary["law_clamped_fraction"] > 0.95
    assert summary["law_density_range_kgm3"] == [RHO_LO, RHO_HI]
    lo, hi = summary["law_density_visited_kgm3"]
    assert lo <= 1500.0 <= hi and hi > RHO_HI
    message = str(record[0].message)
    assert f"[{RHO_LO:.0f}, {RHO_HI:.0f}] kg/m3" in message and "calibrate a law whose density range covers" in message


def test_bed_inside_the_range_reports_zero_and_does_not_warn(loose_law):
    scene = load_scene("one-sided", {**TINY, "physics.initial_packing": 0.58})
    with warnings.catch_warnings():
        warnings.simplefilter("error", LawRangeWarning)
        summary = run_collapse(scene, law=loose_law, progress=False)
    assert summary["law_clamped_fraction"] == 0.0
    lo, hi = summary["law_density_visited_kgm3"]
    assert RHO_LO <= lo <= 1450.0 <= hi <= RHO_HI


def test_cli_prints_the_warning_as_one_line(tmp_path, loose_law):
    sets = [arg for key, value in TINY.items() for arg in ("--set", f"{key}={str(value).lower()}")]
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "hybridgran",
        "collapse",
        "--scene",
        "one-sided",
        *sets,
        "--law",
        str(loose_law),
        "--out",
        str(out),
    ]
    cmd.append("--quiet")
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "HYBRIDGRAN_QUIET": "1"})
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "warning" in line.lower()]
    assert len(lines) == 1 and lines[0].startswith("hybridgran: warning: law "), proc.stderr
    assert json.loads((out / "summary.json").read_text())["law_clamped_fraction"] > 0.95
