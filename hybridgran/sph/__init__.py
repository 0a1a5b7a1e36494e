"""Numba SPH continuum solver for the granular collapse (paper section 2.2, eqs 10-13).

Entry points: :func:`run_collapse` (a scene from :func:`hybridgran.config.scene.load_scene`, a law, a
materials file, an output folder) and the ``hybridgran collapse`` subcommand (:mod:`hybridgran.cli.collapse`).
Modules: ``state`` (the run's constants, the particles, the initial bed), ``stepper`` (one time
step, the time-step rule, the blow-up checks), ``run`` (settle, collapse, outputs, checkpoints),
``kernel_calls`` (keyword entry points to the kernels), ``walls`` (dummy particles), and in
``kernels``: ``smoothing`` (Wendland C2), ``neighbours`` (cell lists), ``constitutive`` (law-based
quasi-static stress, kinetic-theory stress), ``equations2d``/``equations3d`` (the SPH kernels),
``sleep``, ``checks``. Imported lazily, so ``hybridgran --help`` does not load Numba.
"""

__all__ = ["Run", "make_setup", "run_collapse"]


def __getattr__(name):
    if name == "make_setup":
        from hybridgran.sph.state import make_setup

        return make_setup
    if name in __all__:
        from hybridgran.sph import run

        return getattr(run, name)
    raise AttributeError(f"module 'hybridgran.sph' has no attribute {name!r}")
