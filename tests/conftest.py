"""Shared fixtures. Numba compiles each scene structure once per machine (cached on
disk under NUMBA_CACHE_DIR); tests reuse the shipped scenes' structures."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("MPLCONFIGDIR", os.path.join(os.path.dirname(__file__), "..", ".mplconfig"))
