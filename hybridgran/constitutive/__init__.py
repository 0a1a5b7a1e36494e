"""The constitutive law of eqs 1-6: its file (:mod:`.lawfile`), Numba form (:mod:`.kernels`), fit
(:mod:`.fit`) and figures (:mod:`.figures`)."""
