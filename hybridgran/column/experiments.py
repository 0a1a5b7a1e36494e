"""Published granular column-collapse results the collapse runs are compared against.

Geometry and symbols (as :mod:`hybridgran.column.deposit` measures them): a column of height H0 and length L0 along the
channel is released onto a horizontal floor; a = H0/L0. One-sided collapse (a gate lifted at one
end, the column backed by a fixed wall): L0 is the column width and L∞ the final runout measured
from the fixed wall. Two-sided collapse: by symmetry the centre line plays the part of the back
wall (a frictionless one), so L0 is the half-width and L∞ is measured from the centre line. H∞ is
the maximum final height of the deposit. W is the channel width across the flow (the distance
between the front and back walls), which the 2-D solver's side-wall drag takes as the scene's
``column.depth_m``.

What was read, and where
------------------------
None of the three primary papers was read in full here. What was read:

[A] The publisher's abstracts of Lube et al. (2005) and Lajeunesse et al. (2005), as copied into the
    bibliography of K. Kumar's PhD thesis (Cambridge, 2015): github.com/kks32/phd-thesis,
    ``References/references.bib``, entries ``Lube2005`` and ``Lajeunesse2005``.
[B] The first page (abstract) of Balmforth & Kerswell (2005), studylib.net/doc/11168842/399.
[C] Kumar (2015), the same repository, ``Chapter2/chapter2.tex`` ("Granular column collapse") and
    ``Chapter4/chapter4.tex`` (the glass-bead table): a secondary source quoting all three papers.
[D] Two public repositories' validation notes found by text search (repositories not identified by
    the search): one tabulates Lagrée, Staron & Popinet (2011, J. Fluid Mech. 686, 378) eq. (3.1)-
    (3.2) for Lube et al. and Lajeunesse et al.; one quotes Lube et al.'s Eq. 4 and Tables I-II.
    Tertiary; used only where they agree with [A]-[C] or are marked unconfirmed.

What that confirms and what it does not
---------------------------------------
- Lube, Huppert, Sparks & Freundt (2005), "Collapses of two-dimensional granular columns",
  Phys. Rev. E 72, 041301. [A] confirms: a two-dimensional collapse "along a horizontal channel",
  "for a variety of materials" (natural grains, not glass beads: sand, rice, sugar per [D]), a = h_i/d_i
  with d_i the initial width, and two flow regimes dividing "at a ∼ 1.8". How the column was
  released is not in [A]; [D] says their series A opened it on both sides at once (d_i the
  half-width), i.e. a two-sided release, which this module cannot confirm. The runout fit
  (L∞ − L0)/L0 = 1.2 a (small a) and 1.9 a^(2/3) (large a) is quoted alike by [C] and both notes
  in [D] (``confirmed=True`` in that sense). Its break is NOT settled: [C] writes a ≲ 2.3 / a ≳ 2.3,
  [D] gives the linear fit below 1.8 and the power law above 2.8 with a transition between, which
  fits [A]'s 1.8; a_break = 2.3 is kept as a drawing convention and ``transition = (1.8, 2.8)``
  records where neither fit is asserted. Final height: H∞/L0 = a^(2/5) at large a is quoted by [D]
  (prefactor ≈ 1, exponent ≈ 0.4); the branch H∞/L0 = a below a = 1.15 is in no source read, so the
  height fit is ``confirmed=False``. Channel width: W = 0.10 m ("side walls 10 cm apart") is only in
  [D]'s note, so ``channel_width_confirmed=False``.
- Lajeunesse, Monnier & Homsy (2005), "Granular slumping on a horizontal surface", Phys. Fluids 17,
  103302. [A] confirms: glass beads of diameter d, a rectangular channel and a semicircular tube
  (2-D and axisymmetric), a = H_i/L_i, power laws for H_f/L_i and ΔL/L_i "whose exponents depend on a
  and on the flow geometry" -- no numbers. The runout fit 1.8 a (a < 3), 2.3 a^(2/3) (a > 3) is
  [D]'s tabulation of Lagrée et al.; [C] instead attributes 1.2 a / 1.9 a^(2/3) (break 2.3) to the
  same channel experiments, so it stays ``confirmed=False``. The 2-D height H_f/L_i = a (a ≲ 0.7),
  a^(1/3) (a ≳ 0.7) is from [C] only: ``confirmed=False``. Neither the channel width nor the bead
  diameter of the 2005 channel was found (the 1.15 mm beads, repose 22°, wall friction angle 24.8°
  of [C]'s Chapter 4 table are Lajeunesse et al. 2004's cylinder experiments).
- Lajeunesse, Mangeney-Castelnau & Vilotte (2004), Phys. Fluids 16, 2371: glass beads released from
  a *cylinder* (axisymmetric; scalings in the radius R0): not comparable with a planar collapse and
  deliberately not used.
- Balmforth & Kerswell (2005), "Granular collapse in two dimensions", J. Fluid Mech. 538, 399-428.
  [B] confirms: "relatively wide channels" and "much narrower slots", four granular media, and
  H/h∞ ∼ a^0.6 (wide), a^0.5 (narrow); (l∞ − L)/L ∼ a^(0.9±0.1) (wide), a^(0.65±0.05) or
  l∞/L ∼ a^(0.55±0.05) (narrow), with prefactors that "show clear material dependence" (none given).
  So only exponents are recorded, not curves. The widths, W = 10 d (narrow slot) and W = 200 d
  (wide), are [C]'s, in grain diameters only (the grain sizes were not found): unconfirmed.

The source paper (Yuu, Umekage, Koga & Mitsui, Fig. 4) reports an angle of repose of
25° in both its computed and measured one-sided collapse of 200 µm glass beads in a 5 mm channel.
"""

from dataclasses import dataclass

import numpy as np

PAPER_ANGLE_OF_REPOSE_DEG = 25.0
PAPER_ANGLE_SOURCE = (
    "Yuu, Umekage, Koga & Mitsui (source paper), Fig. 4: one-sided collapse of "
    "200 um glass beads, computed and measured angle of repose 25 deg"
)
PAPER_CHANNEL_WIDTH_M = 0.005  # the paper's Table 1: the container is 5 mm deep


@dataclass(frozen=True)
class PiecewisePowerLaw:
    """y = c1 a^p1 for a < a_break, c2 a^p2 for a >= a_break; ``confirmed`` says whether the numbers
    were checked against a source that quotes the paper (see the module docstring); ``transition``
    (a_lo, a_hi), where given, is the range in which the source asserts neither branch."""

    key: str
    short: str
    quantity: str
    c1: float
    p1: float
    c2: float
    p2: float
    a_break: float
    citation: str
    confirmed: bool = True
    transition: tuple | None = None

    def __call__(self, a):
        a = np.asarray(a, dtype=float)
        if np.any(~np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"aspect ratio a = H0/L0 must be finite and > 0, got {a}")
        value = np.where(a < self.a_break, self.c1 * a**self.p1, self.c2 * a**self.p2)
        return float(value) if value.ndim == 0 else value

    def in_transition(self, a):
        return self.transition is not None and self.transition[0] < a < self.transition[1]

    def branches(self, a):
        """(lower branch, upper branch) at a: the two values the fit allows inside the transition."""
        return self.c1 * a**self.p1, self.c2 * a**self.p2

    @property
    def formula(self):
        def term(c, p):
            return (
                ("a" if p == 1 else f"a^{_exponent(p)}")
                if c == 1
                else (f"{c:g} a" if p == 1 else f"{c:g} a^{_exponent(p)}")
            )

        return (
            f"{self.quantity} = {term(self.c1, self.p1)} for a < {self.a_break:g}, "
            f"{term(self.c2, self.p2)} for a > {self.a_break:g}"
        )

    @property
    def source(self):
        note = "" if self.confirmed else " [quoted via a secondary source; not confirmed]"
        if self.transition:
            note += f" (transition {self.transition[0]:g} < a < {self.transition[1]:g}: neither branch asserted)"
        return f"{self.citation}: {self.formula}{note}"


def _exponent(p):
    for num, den in ((2, 3), (2, 5), (1, 2), (1, 3)):
        if abs(p - num / den) < 1e-12:
            return f"({num}/{den})"
    return f"{p:g}"


@dataclass(frozen=True)
class ExperimentChannel:
    """The channel and grains of a data set. Lengths in m; None where no source read gives them."""

    key: str
    citation: str
    material: str
    channel_width_m: float | None
    channel_width_confirmed: bool
    channel_width_in_grains: float | None = None
    grain_diameter_m: float | None = None
    note: str = ""


LUBE_2005_CITATION = "Lube, Huppert, Sparks & Freundt (2005) Phys. Rev. E 72, 041301 (quasi-2-D channel)"
LAJEUNESSE_2005_CITATION = "Lajeunesse, Monnier & Homsy (2005) Phys. Fluids 17, 103302 (quasi-2-D channel, glass beads)"
BALMFORTH_KERSWELL_2005_CITATION = "Balmforth & Kerswell (2005) J. Fluid Mech. 538, 399-428"

LUBE_2005_RUNOUT = PiecewisePowerLaw(
    "lube2005",
    "Lube et al. (2005)",
    "(L∞ − L0)/L0",
    1.2,
    1.0,
    1.9,
    2.0 / 3.0,
    2.3,
    LUBE_2005_CITATION,
    transition=(1.8, 2.8),
)
LUBE_2005_FINAL_HEIGHT = PiecewisePowerLaw(
    "lube2005", "Lube et al. (2005)", "H∞/L0", 1.0, 1.0, 1.0, 2.0 / 5.0, 1.15, LUBE_2005_CITATION, confirmed=False
)
LAJEUNESSE_2005_RUNOUT = PiecewisePowerLaw(
    "lajeunesse2005",
    "Lajeunesse et al. (2005)",
    "(L∞ − L0)/L0",
    1.8,
    1.0,
    2.3,
    2.0 / 3.0,
    3.0,
    LAJEUNESSE_2005_CITATION,
    confirmed=False,
)
LAJEUNESSE_2005_FINAL_HEIGHT = PiecewisePowerLaw(
    "lajeunesse2005",
    "Lajeunesse et al. (2005)",
    "H∞/L0",
    1.0,
    1.0,
    1.0,
    1.0 / 3.0,
    0.7,
    LAJEUNESSE_2005_CITATION,
    confirmed=False,
)

RUNOUT_SCALINGS = {s.key: s for s in (LUBE_2005_RUNOUT, LAJEUNESSE_2005_RUNOUT)}
FINAL_HEIGHT_SCALINGS = {s.key: s for s in (LUBE_2005_FINAL_HEIGHT, LAJEUNESSE_2005_FINAL_HEIGHT)}

CHANNELS = {
    c.key: c
    for c in (
        ExperimentChannel(
            "lube2005",
            LUBE_2005_CITATION,
            "natural grains (sand, rice, sugar)",
            0.10,
            False,
            note="W = 0.10 m only in a tertiary note quoting the paper ([D])",
        ),
        ExperimentChannel(
            "lajeunesse2005",
            LAJEUNESSE_2005_CITATION,
            "glass beads",
            None,
            False,
            note="neither W nor the bead diameter was found in a source read",
        ),
        ExperimentChannel(
            "balmforth_kerswell2005_narrow",
            BALMFORTH_KERSWELL_2005_CITATION,
            "four granular media",
            None,
            False,
            channel_width_in_grains=10.0,
            note="'much narrower slots' [B]; W = 10 d from Kumar (2015) [C]; d not found",
        ),
        ExperimentChannel(
            "balmforth_kerswell2005_wide",
            BALMFORTH_KERSWELL_2005_CITATION,
            "four granular media",
            None,
            False,
            channel_width_in_grains=200.0,
            note="'relatively wide channels' [B]; W = 200 d from Kumar (2015) [C]; d not found",
        ),
    )
}

BALMFORTH_KERSWELL_2005 = {
    "citation": BALMFORTH_KERSWELL_2005_CITATION,
    "runout_exponent": {"wide channel": (0.9, 0.1), "narrow slot": (0.65, 0.05)},
    "final_height_exponent": {"wide channel": 0.4, "narrow slot": 0.5},
    "note": "(L∞ − L)/L ∼ a^n and H∞/L ∼ a^m (from H/H∞ ∼ a^0.6 wide, a^0.5 narrow); "
    "prefactors are material dependent, so no curve is drawn",
    "read": "abstract, studylib.net/doc/11168842/399",
}


def runout_scaling(a, source="lube2005"):
    """Normalised runout (L∞ − L0)/L0 at aspect ratio a = H0/L0, from a published fit.

    a: float or array (> 0). source: "lube2005" (default) or "lajeunesse2005" (unconfirmed quote).
    Returns (value, source string with the citation and the formula used).
    """
    law = _lookup(RUNOUT_SCALINGS, source)
    return law(a), law.source


def final_height_scaling(a, source="lube2005"):
    """Normalised final height H∞/L0 at aspect ratio a = H0/L0, from a published fit.

    a: float or array (> 0). source: "lube2005" or "lajeunesse2005" (both unconfirmed quotes).
    Returns (value, source string).
    """
    law = _lookup(FINAL_HEIGHT_SCALINGS, source)
    return law(a), law.source


def _lookup(table, source):
    try:
        return table[source]
    except KeyError:
        raise ValueError(f"unknown scaling source {source!r}; known: {', '.join(table)}") from None
