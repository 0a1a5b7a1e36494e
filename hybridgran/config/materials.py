"""Grain and contact properties shared by every engine run (shear cell, DEM collapse, SPH walls).

One TOML file, units in the key names. The reduced Young's modulus (for an affordable DEM time step)
lives here, so the shear cell, the LAMMPS and LIGGGHTS collapses and the report all use the same one.
"""

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from hybridgran.config.schema import Field, read_toml, validate
from hybridgran.io.files import provenance_path

SCHEMA = {
    "particle.diameter_m": Field(float, lo=0.0, lo_open=True, hi=0.1, help="mean grain diameter"),
    "particle.density_kgm3": Field(float, lo=1.0, hi=30000.0, help="solid density"),
    "particle.size_spread": Field(
        float, 0.1, lo=0.0, hi=0.5, help="relative half-width of the uniform diameter distribution"
    ),
    "contact.youngs_modulus_Pa": Field(float, lo=1e3, hi=1e12),
    "contact.poisson_ratio": Field(float, lo=0.0, hi=0.49),
    "contact.restitution": Field(float, lo=0.05, hi=1.0),
    "contact.friction": Field(float, lo=0.0, hi=2.0, help="grain-grain Coulomb friction"),
    "contact.rolling_friction": Field(float, 0.0, lo=0.0, hi=1.0, help="rolling resistance (SDS)"),
    "contact.wall_friction": Field(float, lo=0.0, hi=2.0, help="grain-wall Coulomb friction"),
    "contact.rolling_reference_stress_Pa": Field(
        float,
        500.0,
        lo=0.0,
        lo_open=True,
        hi=1e9,
        help="normal stress whose Hertz overlap sets the rolling stiffness kR of every deck (Fref = stress d^2)",
    ),
    "meta.name": Field(str, "unnamed"),
    "meta.note": Field(str, ""),
}


@dataclass(frozen=True)
class Materials:
    diameter_m: float
    density_kgm3: float
    size_spread: float
    youngs_modulus_Pa: float
    poisson_ratio: float
    restitution: float
    friction: float
    rolling_friction: float
    wall_friction: float
    rolling_reference_stress_Pa: float
    name: str
    note: str
    source: str

    @property
    def shear_modulus_Pa(self):
        return self.youngs_modulus_Pa / (2.0 * (1.0 + self.poisson_ratio))

    def rayleigh_time_s(self, diameter_m=None):
        """Rayleigh wave time of the smallest grain; DEM steps are a fraction of it (Thornton 2015)."""
        d = (diameter_m or self.diameter_m) * (1.0 - self.size_spread)
        nu = self.poisson_ratio
        return math.pi * 0.5 * d * math.sqrt(self.density_kgm3 / self.shear_modulus_Pa) / (0.1631 * nu + 0.8766)

    def as_dict(self):
        """The values for a run's provenance (``source`` as :func:`~hybridgran.io.files.provenance_path`)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["source"] = provenance_path(self.source)
        return out


def load_materials(path=None):
    """Load and validate a materials TOML; ``None`` gives the packaged glass beads."""
    if path is None:
        ref = resources.files("hybridgran") / "data" / "materials" / "glass_beads.toml"
        path = Path(str(ref))
    flat = validate(read_toml(path), SCHEMA, str(path))
    values = {name.split(".", 1)[1]: v for name, v in flat.items()}
    return Materials(source=str(path), **values)
