"""The SPH engine: kernels, neighbour search, effects and the integrator.

Nothing in this package imports an I/O library (zenoh, mcap, rerun, pythonfmu):
observers attach to a run through :mod:`sph_service.engine.observer`.
"""
