"""The constitutive law of eqs 1-6 with A1..A6 fitted as smooth functions of scalar strain and bulk
density, and its versioned JSON file (:class:`Law`); its Numba form is :mod:`.kernels`.

Sign convention (project-wide): stress AND strain are compressive positive (soil mechanics; eq 7 as
written, eqs 8-9 with face 1 the lower face), engineering shear strains, 6-vectors ordered
(xx, yy, zz, xy, yz, zx). With it A1..A4 come out positive.

Functional form, for each coefficient k (the secant modulus times strain is a sum of saturating
exponentials, linear in the fitted coefficients)::

    A_k(e, rho) = F_k(e, t) / e,   t = (clip(rho, rho_lo, rho_hi) - rho_lo) / (rho_hi - rho_lo),
    F_k = sum_{i<5} (1 - exp(-e / e_i)) (c[k, i, 0] (1 - t) + c[k, i, 1] t)

with fixed strain scales e_i spaced geometrically over the data's strain range, linear in density
between the loosest and densest states of the data (c[..., 0] at rho_lo, c[..., 1] at rho_hi). Each basis function
is linear at small strain (A_k -> sum c/e_i: an elastic modulus) and saturates at large strain
(A_k ~ F/e: a frictional plateau), so the law stays finite and smooth outside the data instead of
blowing up like a polynomial. e is the scalar normal strain e_n = |(exx, eyy, ezz)| for A1, A2
and the scalar shear strain e_s = |(gxy, gyz, gzx)| for A3..A6. F_k is the stress (A1..A3, Pa)
or stress ratio (A4..A6, -) that the term contributes, which is what the fit matches (fitting the
raw A's would chase their poles where a strain component changes sign). For A4, F4 is the
mobilised friction tau/P in simple shear.
"""

from pathlib import Path

import numpy as np

from hybridgran.constitutive.kernels import LawArrays
from hybridgran.errors import InputError
from hybridgran.io.files import read_json, write_json

FORMAT = "hybridgran-law"
VERSION = 2  # 2 adds the optional "mu_i", "stress_level" and "dilatancy" sections; version 1 is read as before
READABLE_VERSIONS = (1, 2)
N_STRAIN_SCALES = 5  # saturating basis functions per coefficient
N_DENSITY_POWERS = 2  # weights at the loosest and densest data
BRANCHES = ("loading", "unloading")
COEFFICIENTS = ("A1", "A2", "A3", "A4", "A5", "A6")
UNITS = {"A1": "Pa", "A2": "Pa", "A3": "Pa", "A4": "1", "A5": "1", "A6": "1"}


def basis(e, rho, scales, rho_lo, rho_hi):
    """Design functions phi_ij(e, rho) with A_k = sum_ij c_ij phi_ij, (n, N_STRAIN_SCALES, 2) (numpy)."""
    e = np.asarray(e, float)[:, None]
    scales = np.asarray(scales, float)[None, :]
    x = e / scales
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(x > 1e-12, -np.expm1(-x) / np.where(e > 0, e, 1.0), 1.0 / scales)
    t = (
        (np.clip(np.asarray(rho, float), rho_lo, rho_hi) - rho_lo) / (rho_hi - rho_lo)
        if rho_hi > rho_lo
        else np.full(len(e), 0.5)
    )
    return np.stack([phi * (1 - t[:, None]), phi * t[:, None]], axis=-1)


class Law:
    """A fitted law: evaluates A1..A6 and eqs 1-6 in Python and hands the SPH its array form."""

    def __init__(self, data, source="law file"):
        self.data = validate_law(data, source)
        lo, hi = self.data["valid_range"]["bulk_density_kgm3"]
        coef = np.zeros((len(BRANCHES), 6, N_STRAIN_SCALES, N_DENSITY_POWERS))
        for b, name in enumerate(BRANCHES):
            branch = self.data["branches"].get(name) or self.data["branches"]["loading"]
            for k, key in enumerate(COEFFICIENTS):
                coef[b, k] = np.asarray(branch[key]["c"], float)
        scales = np.array([self.data["strain_scales"]["normal"], self.data["strain_scales"]["shear"]], float)
        (en_lo, en_hi), (es_lo, es_hi) = (
            self.data["valid_range"]["normal_strain"],
            self.data["valid_range"]["shear_strain"],
        )
        self.arrays = LawArrays(
            coef, scales, float(lo), float(hi), float(en_lo), float(en_hi), float(es_lo), float(es_hi)
        )

    @classmethod
    def load(cls, path=None):
        """Read a law JSON; ``None`` gives the embedded default shipped with the package."""
        if path is None:
            path = default_law_path()
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: law file not found")
        try:
            data = read_json(path)
        except ValueError as exc:
            raise InputError(f"{path}: not valid JSON ({exc})") from None
        law = cls(data, source=str(path))
        law.path = path
        return law

    def save(self, path):
        return write_json(path, self.data)

    def coefficients(self, e_n, e_s, rho_b, branch="loading"):
        """A1..A6 (n, 6) in SI for arrays of scalar strains and bulk densities (numpy evaluation)."""
        b = BRANCHES.index(branch)
        la = self.arrays
        e_n, e_s, rho_b = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (e_n, e_s, rho_b)))
        dens = (la.rho_lo, la.rho_hi)
        phin = basis(e_n, rho_b, la.scales[0], *dens)
        phis = basis(e_s, rho_b, la.scales[1], *dens)
        out = np.empty((len(e_n), 6))
        for k in range(6):
            phi = phin if k < 2 else phis
            out[:, k] = np.einsum("nij,ij->n", phi, la.coef[b, k])
        return out

    def stress(self, strain, rho_b, branch="loading", sigma0=None):
        """Eqs 1-6 for strains (n, 6) from the reference state, densities (n,) and the reference stress
        sigma0 (n, 6): the stress change sigma - sigma0 (n, 6) in Pa, compressive positive. P of eqs
        4-6 is that of the whole stress, sigma0 + the normal stress change; A1..A3 carry
        :meth:`stress_level_factor` of P0 = |sigma0's normal stresses|. Without sigma0: the A's as
        fitted and P that of the change (a version 1 law's reading)."""
        strain = np.atleast_2d(np.asarray(strain, float))
        e_n = np.linalg.norm(strain[:, :3], axis=1)
        e_s = np.linalg.norm(strain[:, 3:], axis=1)
        a = self.coefficients(e_n, e_s, rho_b, branch)
        if sigma0 is None:  # no reference state given: the A's as fitted (the stress level's reference)
            return stress_from_coefficients(a, strain)
        sigma0 = np.broadcast_to(np.asarray(sigma0, float), strain.shape)
        a[:, :3] *= self.stress_level_factor(np.linalg.norm(sigma0[:, :3], axis=1))[:, None]
        return stress_from_coefficients(a, strain, sigma0)

    @property
    def valid_density_range(self):
        return tuple(self.data["valid_range"]["bulk_density_kgm3"])

    @property
    def mu_i(self):
        """The fitted mu(I) section ({mu_s, mu_2, I0, phi_max, b_phi, ...}) or None (see :func:`mu_of_inertial`)."""
        return self.data.get("mu_i")

    @property
    def dilatancy(self):
        """The "dilatancy" section (beta = k (phi - phi_c)), or None."""
        return self.data.get("dilatancy")

    def stress_level_factor(self, p0_Pa):
        """Factor on A1..A3 at the settled stress level P0 (Pa): (P0 / reference_Pa)^exponent, 1 without the
        optional "stress_level" section (the paper's law: A's of scalar strain and bulk density only)."""
        return level_factor(self.data.get("stress_level"), p0_Pa)


def stress_from_coefficients(a, strain, sigma0=None):
    """Eqs 1-6 with given A's (n, 6), strains (n, 6) and reference stress sigma0 (n, 6) (default 0) ->
    stress changes (n, 6); P is the norm of the whole normal stress, sigma0 + change."""
    exx, eyy, ezz, gxy, gyz, gzx = strain.T
    sx = a[:, 0] * exx + a[:, 1] * (eyy + ezz) + a[:, 2] * (gxy + gzx)
    sy = a[:, 0] * eyy + a[:, 1] * (exx + ezz) + a[:, 2] * (gxy + gyz)
    sz = a[:, 0] * ezz + a[:, 1] * (eyy + exx) + a[:, 2] * (gzx + gyz)
    s0 = np.zeros((len(strain), 3)) if sigma0 is None else np.asarray(sigma0, float)[:, :3]
    p = np.sqrt((s0[:, 0] + sx) ** 2 + (s0[:, 1] + sy) ** 2 + (s0[:, 2] + sz) ** 2)
    txy = (a[:, 3] * gxy + a[:, 4] * gzx + a[:, 5] * gyz) * p
    tyz = (a[:, 3] * gyz + a[:, 4] * gxy + a[:, 5] * gzx) * p
    tzx = (a[:, 3] * gzx + a[:, 4] * gyz + a[:, 5] * gxy) * p
    return np.column_stack([sx, sy, sz, txy, tyz, tzx])


def default_law_path():
    from importlib import resources

    return Path(str(resources.files("hybridgran") / "data" / "laws" / "default_law.json"))


def validate_law(data, source="law file"):
    """Check format, version, shapes and ranges; raise one InputError line naming ``source``, the field
    and what is allowed (the kernels would otherwise fail deep inside, or run on nonsense)."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else data
        raise InputError(f"{source}: 'format' must be {FORMAT!r}, got {_short(got)}")
    if data.get("version") not in READABLE_VERSIONS:
        raise InputError(
            f"{source}: 'version' is {_short(data.get('version'))}; this hybridgran reads versions "
            f"{list(READABLE_VERSIONS)} (re-run 'hybridgran calibrate' to write one)"
        )
    for key in ("branches", "strain_scales", "valid_range"):
        if not isinstance(data.get(key), dict):
            got = "missing" if key not in data else f"got {_short(data[key])}"
            raise InputError(f"{source}: {key!r} must be an object, {got}")
    branches = data["branches"]
    if "loading" not in branches:
        raise InputError(f"{source}: 'branches' must contain 'loading', got {sorted(branches)}")
    for name, branch in branches.items():
        if name not in BRANCHES:
            raise InputError(f"{source}: unknown branch {name!r}; allowed {list(BRANCHES)}")
        for key in COEFFICIENTS:
            term = branch.get(key) if isinstance(branch, dict) else None
            _finite_array(
                source,
                f"branches.{name}.{key}.c",
                term.get("c") if isinstance(term, dict) else None,
                (N_STRAIN_SCALES, N_DENSITY_POWERS),
            )
    for key in ("normal", "shear"):
        scales = _finite_array(source, f"strain_scales.{key}", data["strain_scales"].get(key), (N_STRAIN_SCALES,))
        if not np.all(scales > 0):
            allowed = f"{N_STRAIN_SCALES} positive strains"
            raise InputError(f"{source}: strain_scales.{key} must be {allowed}, got {_short(scales.tolist())}")
    for key, unit in (("bulk_density_kgm3", " kg/m3"), ("normal_strain", ""), ("shear_strain", "")):
        field = f"valid_range.{key}"
        pair = _finite_array(source, field, data["valid_range"].get(key), (2,), f"[lo, hi]{unit}, two finite numbers")
        lo, hi = float(pair[0]), float(pair[1])
        if not 0 < lo < hi:
            raise InputError(f"{source}: {field} must be [lo, hi]{unit} with 0 < lo < hi, got {_short([lo, hi])}")
    _validate_mu_i(data.get("mu_i"), source)
    _validate_dilatancy(data.get("dilatancy"), source)
    _validate_stress_level(data.get("stress_level"), source)
    return data


def _positive(source, field, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise InputError(f"{source}: {field} must be a finite number > 0, got {_short(value)}")
    return float(value)


def _validate_mu_i(section, source):
    """The optional "mu_i" section: mu(I) = mu_s + (mu_2 - mu_s)/(I0/I + 1), phi(I) = phi_max - b_phi I."""
    if section is None:
        return
    if not isinstance(section, dict):
        raise InputError(f"{source}: 'mu_i' must be an object, got {_short(section)}")
    mu_s, mu_2 = (_positive(source, f"mu_i.{k}", section.get(k)) for k in ("mu_s", "mu_2"))
    _positive(source, "mu_i.I0", section.get("I0"))
    if not mu_2 >= mu_s:
        raise InputError(f"{source}: mu_i.mu_2 must be >= mu_i.mu_s ({mu_s:.4g}), got {mu_2:.4g}")
    phi_max = _positive(source, "mu_i.phi_max", section.get("phi_max"))
    if not phi_max < 0.75:
        raise InputError(f"{source}: mu_i.phi_max must lie in (0, 0.75), got {phi_max:.4g}")
    b_phi = section.get("b_phi")
    if isinstance(b_phi, bool) or not isinstance(b_phi, (int, float)) or not np.isfinite(b_phi):
        raise InputError(f"{source}: mu_i.b_phi must be a finite number, got {_short(b_phi)}")


def _validate_dilatancy(section, source):
    """The optional "dilatancy" section: beta = k (phi - phi_c), k finite, phi_c in (0, 0.75)."""
    if section is None:
        return
    if not isinstance(section, dict):
        raise InputError(f"{source}: 'dilatancy' must be an object, got {_short(section)}")
    k = section.get("k")
    if isinstance(k, bool) or not isinstance(k, (int, float)) or not np.isfinite(k):
        raise InputError(f"{source}: dilatancy.k must be a finite number, got {_short(k)}")
    phi_c = _positive(source, "dilatancy.phi_c", section.get("phi_c"))
    if not phi_c < 0.75:
        raise InputError(f"{source}: dilatancy.phi_c must lie in (0, 0.75), got {phi_c:.4g}")


def _validate_stress_level(section, source):
    """The optional "stress_level" section: A1..A3 scale as (P0 / reference_Pa)^exponent."""
    if section is None:
        return
    if not isinstance(section, dict):
        raise InputError(f"{source}: 'stress_level' must be an object, got {_short(section)}")
    _positive(source, "stress_level.reference_Pa", section.get("reference_Pa"))
    n = section.get("exponent")
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not 0 <= n <= 2:
        raise InputError(f"{source}: stress_level.exponent must be a number in [0, 2], got {_short(n)}")


def level_factor(section, p0_Pa):
    """(P0 / reference_Pa)^exponent of a "stress_level" section (P0 floored at 1e-3 reference); 1 for None."""
    if section is None:
        return np.ones_like(np.asarray(p0_Pa, float))
    p0 = np.maximum(np.asarray(p0_Pa, float), 1e-3 * section["reference_Pa"])
    return (p0 / section["reference_Pa"]) ** section["exponent"]


def mu_of_inertial(mu_i, inertial):
    """mu(I) = mu_s + (mu_2 - mu_s) / (I0 / I + 1) (Jop, Forterre & Pouliquen 2006, Nature 441, 727)."""
    inertial = np.asarray(inertial, float)
    return mu_i["mu_s"] + (mu_i["mu_2"] - mu_i["mu_s"]) / (mu_i["I0"] / np.maximum(inertial, 1e-300) + 1.0)


def phi_of_inertial(mu_i, inertial):
    """phi(I) = phi_max - b_phi I (linear dilatancy law, GDR MiDi 2004, Eur. Phys. J. E 14, 341)."""
    return mu_i["phi_max"] - mu_i["b_phi"] * np.asarray(inertial, float)


def _finite_array(source, field, value, shape, what=None):
    """``value`` as a float array of ``shape`` with finite entries, else an InputError naming the field."""
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
        what = what or f"{'x'.join(map(str, shape))} finite numbers"
        got = "missing" if value is None else f"got {_short(value)}"
        raise InputError(f"{source}: {field} must be {what}, {got}")
    return arr


def _short(value, limit=120):
    """``value`` for a message: numbers to 4 digits, cut at ``limit`` characters."""

    def text(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(map(text, v)) + "]"
        return repr(v)

    out = text(value)
    return out if len(out) <= limit else out[: limit - 3] + "..."
