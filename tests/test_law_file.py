"""The law file's reader: a malformed file (the packaged default law with one field changed) is one
InputError line naming the file, the field and what is allowed, from Law.load and from the CLI."""

import json
import math
import re

import numpy as np
import pytest

from hybridgran.cli import main
from hybridgran.constitutive.lawfile import Law, default_law_path


def default_data():
    return json.loads(default_law_path().read_text())


def _drop_normal_strain(d):
    del d["valid_range"]["normal_strain"]


def _set(*keys, value):
    def change(d):
        for key in keys[:-1]:
            d = d[key]
        d[keys[-1]] = value(d[keys[-1]]) if callable(value) else value

    return change


def _numbers(values):
    """The reader's rendering of numbers in a message (4 significant digits), as a regex."""
    return re.escape(", ".join(f"{v:.4g}" for v in values))


DEFAULT = default_data()
CASES = [
    (_drop_normal_strain, r"valid_range\.normal_strain must be \[lo, hi\], two finite numbers, missing"),
    (_set("branches", value="loading"), r"'branches' must be an object, got 'loading'"),
    (_set("branches", "unloading", value=[1, 2]), r"branches\.unloading\.A1\.c must be 5x2 finite numbers, missing"),
    (
        _set("valid_range", "bulk_density_kgm3", value=[1390.0, 1440.0, 1488.0]),
        r"valid_range\.bulk_density_kgm3 must be \[lo, hi\] kg/m3, two finite numbers, got \[1390, 1440, 1488\]",
    ),
    (
        _set("valid_range", "bulk_density_kgm3", value=[1450.0, 1450.0]),
        r"valid_range\.bulk_density_kgm3 must be \[lo, hi\] kg/m3 with 0 < lo < hi, got \[1450, 1450\]",
    ),
    (
        _set("valid_range", "shear_strain", value=lambda r: r[::-1]),
        r"valid_range\.shear_strain must be \[lo, hi\] with 0 < lo < hi, got \["
        + _numbers(DEFAULT["valid_range"]["shear_strain"][::-1])
        + r"\]",
    ),
    (
        _set("branches", "loading", "A4", "c", value=lambda c: [[math.nan, c[0][1]], *c[1:]]),
        r"branches\.loading\.A4\.c must be 5x2 finite numbers, got \[\[nan, ",
    ),
    (
        _set("branches", "loading", "A1", "c", value=lambda c: [["a", "b"], *c[1:]]),
        r"branches\.loading\.A1\.c must be 5x2 finite numbers, got \[\['a', 'b'\]",
    ),
    (
        _set("strain_scales", "shear", value=lambda s: [*s[:4], math.inf]),
        r"strain_scales\.shear must be 5 finite numbers, got \["
        + _numbers(DEFAULT["strain_scales"]["shear"][:4])
        + r", inf\]",
    ),
    (
        _set("strain_scales", "normal", value=lambda s: [-s[0], *s[1:]]),
        r"strain_scales\.normal must be 5 positive strains, got \["
        + _numbers([-DEFAULT["strain_scales"]["normal"][0]])
        + ", ",
    ),
    (
        _set("valid_range", "normal_strain", value=[math.nan, 0.04]),
        r"valid_range\.normal_strain must be \[lo, hi\], two finite numbers, got \[nan, 0\.04\]",
    ),
    (_set("dilatancy", "phi_c", value=0.9), r"dilatancy\.phi_c must lie in \(0, 0\.75\), got 0\.9"),
    (_set("dilatancy", "k", value=math.nan), r"dilatancy\.k must be a finite number, got nan"),
]


def write_law(tmp_path, change):
    data = default_data()
    change(data)
    path = tmp_path / "law.json"
    path.write_text(json.dumps(data))  # json writes NaN and Infinity, and reads them back
    return path


def test_the_unchanged_default_law_loads(tmp_path):
    law = Law.load(write_law(tmp_path, lambda d: None))
    assert law.valid_density_range == tuple(default_data()["valid_range"]["bulk_density_kgm3"])


@pytest.mark.parametrize("change, message", CASES, ids=[m.split(" must")[0].replace("\\", "") for _, m in CASES])
def test_a_malformed_law_file_is_one_input_error_naming_file_and_field(tmp_path, change, message):
    path = write_law(tmp_path, change)
    with pytest.raises(Exception) as info:
        Law.load(path)
    assert type(info.value).__name__ == "InputError", repr(info.value)
    text = str(info.value)
    assert "\n" not in text
    assert re.match(re.escape(f"{path}: ") + message, text), text


def test_the_cli_reports_a_malformed_law_as_one_line(tmp_path, capsys):
    path = write_law(tmp_path, _drop_normal_strain)
    assert main(["collapse", "--law", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"hybridgran collapse: error: {path}: valid_range.normal_strain")


def test_the_dilatancy_fit_recovers_a_linear_law():
    """beta = k (phi - phi_c) through exact points gives back k and phi_c, with zero residual."""
    from hybridgran.constitutive.fit import fit_dilatancy

    phi = np.array([0.56, 0.58, 0.60, 0.63])
    fit = fit_dilatancy({"packing_fraction": phi, "dilatancy": 5.0 * (phi - 0.559), "normal_stress_Pa": [100] * 4})
    assert fit["k"] == pytest.approx(5.0, rel=1e-9) and fit["phi_c"] == pytest.approx(0.559, rel=1e-9)
    assert fit["rms"] < 1e-12
