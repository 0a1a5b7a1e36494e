"""The law each law.form runs with in the tests: the embedded law, and for "mu_i" a copy of it with
a synthetic "mu_i" section (the embedded law's own is flat, mu_2 = mu_s) holding the glass-bead values of Jop,
Forterre & Pouliquen (2006, Nature 441, 727): mu_s = tan 21 deg = 0.38, mu_2 = tan 32.76 deg = 0.64,
I0 = 0.279. phi_max and b_phi are placeholders the SPH does not use."""

import copy
import functools

from hybridgran.constitutive.lawfile import Law

JOP_2006_GLASS_BEADS = {"form": "jop2006", "mu_s": 0.38, "mu_2": 0.64, "I0": 0.279, "phi_max": 0.6, "b_phi": 0.2}


@functools.cache
def law_with_mu_i():
    data = copy.deepcopy(Law.load().data)
    data["mu_i"] = dict(JOP_2006_GLASS_BEADS)
    return Law(data, source="embedded law + Jop et al. 2006 mu(I)")


def law_for(form):
    return law_with_mu_i() if form == "mu_i" else Law.load()


def forms_at_rest():
    """LAW_FORMS for the bed-at-rest tests; "paper" is a known failure (strict xfail): measured on
    2026-12-19 with the law of the paper preset (docs/paper_calibration), the settled bed under eqs 1-6
    as written moves at up to 0.08 m/s within 0.03 s (0.10 m/s without the stress-level extension)."""
    import pytest

    from hybridgran.config.scene import LAW_FORMS

    reason = "eqs 1-6 as written with the paper-preset law do not hold a bed at rest (docs/measurements.md)"
    return [
        pytest.param(f, marks=pytest.mark.xfail(strict=True, reason=reason)) if f == "paper" else f for f in LAW_FORMS
    ]
