"""Numba SPH continuum solver for the granular collapse (paper section 2.2, eqs 10-13).

Entry points: :func:`run_collapse` (a scene from :func:`hybridgran.config.scene.load_scene`, a law, a
materials file, an output folder) and the ``hybridgran collapse`` subcommand (:mod:`.cli`).
Modules: ``smoothing`` (Wendland C2), ``neighbours`` (cell lists), ``constitutive`` (law-based
quasi-static stress, kinetic-theory stress), ``equations2d`` (the SPH kernels), ``walls`` (dummy
particles), ``solver`` (the loop, outputs, checks), ``jit`` (Numba flags, cache guard).
Imported lazily, so ``hybridgran --help`` does not load Numba.
"""
__all__ = ["Run", "make_setup", "run_collapse"]


def __getattr__(name):
    if name in __all__:
        from hybridgran.sph import solver

        return getattr(solver, name)
    raise AttributeError(f"module 'hybridgran.sph' has no attribute {name!r}")
