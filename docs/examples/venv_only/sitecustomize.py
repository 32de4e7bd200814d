"""For an interpreter embedded in a non-Python FMI master (docs/cosimulation.md).

Such an interpreter takes its prefix from the libpython it runs on, so it sees the base
installation's site-packages beside the virtual environment put on PYTHONPATH. Put this
folder first on PYTHONPATH and the base installation's packages are dropped from
sys.path before anything else is imported: the FMU runs with the environment's packages
only, as that environment's own `python` would.
"""

import site
import sys

_base = set(site.getsitepackages())
_base.add(site.getusersitepackages())
sys.path[:] = [p for p in sys.path if p not in _base]
