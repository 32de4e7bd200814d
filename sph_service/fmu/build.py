"""Building ``SphGranular.fmu`` with pythonfmu.

The FMU holds :mod:`sph_service.fmu.slave` as its model script (under a module name of
its own, ``sph_granular_fmu``, so it cannot shadow a host module), pythonfmu's own
Python files and binaries (linux64, win64), and ``sph_service_path.txt``: the directory
that held ``sph_service`` at build time, where the slave looks when the host's
interpreter cannot import it.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

from . import slave

FMU_NAME = "SphGranular.fmu"
SCRIPT_MODULE = "sph_granular_fmu"


def build_fmu(dest_dir=".", *, record_engine_path: bool = True) -> Path:
    """Write ``SphGranular.fmu`` into ``dest_dir`` and return its path."""
    from pythonfmu import FmuBuilder

    dest = Path(dest_dir)
    dest.mkdir(parents=True, exist_ok=True)
    engine_root = Path(slave.__file__).resolve().parents[2]
    path_before = list(sys.path)
    try:
        with tempfile.TemporaryDirectory(prefix="sph_fmu_") as tmp:
            script = Path(tmp) / f"{SCRIPT_MODULE}.py"
            shutil.copy2(slave.__file__, script)
            extra = []
            if record_engine_path:
                recorded = Path(tmp) / "extra" / slave.ENGINE_PATH_FILE
                recorded.parent.mkdir()
                recorded.write_text(str(engine_root) + "\n")
                extra.append(recorded)
            out = FmuBuilder.build_FMU(
                script, dest=dest / FMU_NAME, project_files=extra,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True,
            )  # fmt: skip
    finally:
        # pythonfmu imports the script from the temporary folder and leaves it on
        # sys.path; the FMU's own copy is what a master loads later.
        sys.path[:] = path_before
        sys.modules.pop(SCRIPT_MODULE, None)
    return Path(out)
