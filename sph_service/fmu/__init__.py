"""The FMI 2.0 co-simulation FMU (pythonfmu) of the engine; see docs/cosimulation.md.

``build.build_fmu`` writes ``SphGranular.fmu``; ``slave.SphGranular`` is its model;
``cli.add_fmu_parser`` mounts ``sph-service fmu``. Nothing is imported here, so the
CLI does not load pythonfmu until a command needs it.
"""
