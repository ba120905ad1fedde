"""The stiff integrator: Rodas5P tableau, step-size control, the numba kernel and the generic solve() API."""
