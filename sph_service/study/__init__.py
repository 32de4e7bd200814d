"""Studies that measure the engine: what accuracy costs in time (``accuracy``)."""
