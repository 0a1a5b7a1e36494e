"""The engine-neutral collapse: geometry, deposit measures, outputs, published experiments.

Calling the package, ``hybridgran.collapse(...)``, runs an SPH collapse (:func:`hybridgran.api.collapse`).
"""
from hybridgran.api import callable_package

callable_package(__name__)
