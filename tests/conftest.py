"""Shared test set-up: nothing a test run writes lands in the repository.

Set here, before any test module imports matplotlib or numba, and exported to every
subprocess the tests start (service, clients, FMU, CLI) through os.environ:

* MPLCONFIGDIR: a temporary folder for the whole session (matplotlib's font cache);
* MPLBACKEND = Agg (no display);
* NUMBA_CACHE_DIR, unless set: a per-user cache outside the checkout, so numba
  compiles each scene structure once per machine (not per session) without writing
  ``__pycache__`` folders into the tree. numba keys its cache files by the source
  file's path, so several checkouts can share the folder.

The working directory of the whole session is a temporary folder too, so a command
that writes to its default output (``runs/``, ``recordings/``, ``hydrostatic.png``)
writes there; tests address repository files through absolute paths.

Expensive set-ups shared by several test modules, built once per session (the suite's
time is watched): ``fmu2`` / ``fmu3`` (SphGranular.fmu for FMI 2.0 and 3.0; FMI 3.0
compiles pythonfmu3's C++ sources on a fresh machine) and ``dask_client`` (one
LocalCluster of two worker processes for every sweep test; tests/test_sweeps.py
SIGKILLs one of its workers, which the nanny restarts).

On a fresh machine (CI) most of the suite's time is numba compiling each distinct
scene structure (StepperSpec x serial/parallel) once, 10-60 s each. To see which
tests bring a new one: ``SPH_TEST_STRUCTURES=FILE pytest ...`` writes FILE (JSON; FILE.gw0, FILE.gw1 under xdist):
every structure this process compiled, with the test that first asked for it and
the seconds that test took (subprocesses -- services, dask workers, FMU hosts --
are not counted).

Tolerances (issue 14): a numeric bound is set against what the test measures on this
code. A bound within 2x the measured value needs no word; a wider one states in the test
(its docstring or a comment) the measured value and why the margin: the bound is the
issue's target or a physical criterion (not a fit to this scene); the flow is chaotic
(after a gate the trajectory follows round-off, the thread count and the platform); or
it is round-off room: a compiled kernel against its plain reference, or the same sums in
another order, measured ~1e-16..1e-14 relative against 1e-12..1e-9, so that another CPU's
fused multiply-adds or a rebuilt list's order cannot fail it. ``pytest.approx()`` with
its default (1e-6 relative, 1e-12 absolute) on a closed form or on a value recomputed
through the same few float operations is such a round-off bound (measured 0 to 1e-15).
Wait timeouts, counts and wall-clock guards on a shared machine are not tolerances in
this sense.
"""

import os
import shutil
import tempfile
from pathlib import Path

import pytest

SESSION_TMP = Path(tempfile.mkdtemp(prefix="sph-tests-"))
os.environ["MPLCONFIGDIR"] = str(SESSION_TMP / "mplconfig")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("NUMBA_CACHE_DIR", str(Path.home() / ".cache" / "sph-service" / "numba"))


@pytest.fixture(scope="session", autouse=True)
def _session_cwd():
    """Run the session in a temporary working directory (before any module fixture)."""
    cwd = SESSION_TMP / "cwd"
    cwd.mkdir(exist_ok=True)
    old = os.getcwd()
    os.chdir(cwd)
    try:
        yield cwd
    finally:
        os.chdir(old)


def pytest_unconfigure(config):
    _write_structures()
    shutil.rmtree(SESSION_TMP, ignore_errors=True)


# ------------------------------------------------- which test compiles which structure
_STRUCTURES_FILE = os.environ.get("SPH_TEST_STRUCTURES")
_STRUCTURES: dict = {}  # (spec repr, parallel) -> nodeid that first asked for it
_DURATIONS: dict = {}  # nodeid -> seconds (setup + call + teardown)
_CURRENT = ["(collection)"]


def pytest_configure(config):
    if not _STRUCTURES_FILE:
        return
    from sph_service.engine import stepper

    original = stepper.make_stepper

    def recording(spec, parallel=True):
        _STRUCTURES.setdefault((repr(spec), bool(parallel)), _CURRENT[0])
        return original(spec, parallel)

    stepper.make_stepper = recording


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    import time

    _CURRENT[0] = item.nodeid
    t0 = time.perf_counter()
    yield
    _DURATIONS[item.nodeid] = time.perf_counter() - t0


def _write_structures():
    if not _STRUCTURES_FILE:
        return
    import json

    rows = [{"test": node, "test_seconds": round(_DURATIONS.get(node, 0.0), 2), "parallel": par, "spec": spec}
            for (spec, par), node in _STRUCTURES.items()]  # fmt: skip
    out = Path(_STRUCTURES_FILE)
    worker = os.environ.get("PYTEST_XDIST_WORKER")  # one file per xdist worker: FILE.gw0, FILE.gw1
    if worker:
        out = out.with_name(f"{out.name}.{worker}")
    out.write_text(json.dumps({"structures": len(rows), "load_average": os.getloadavg(),
                                                  "compiled": rows}, indent=1))  # fmt: skip


@pytest.fixture(scope="session")
def fmu2(tmp_path_factory):
    """SphGranular.fmu (FMI 2.0), built once for every test module that runs it, by the
    command a user types (`sph-service fmu build -o DIR --fmi 2`)."""
    from sph_service.fmu.cli import main

    out = tmp_path_factory.mktemp("fmu2")
    assert main(["fmu", "build", "-o", str(out), "--fmi", "2"]) == 0
    return out / "SphGranular.fmu"


@pytest.fixture(scope="session")
def fmu3(tmp_path_factory):
    """SphGranular.fmu (FMI 3.0, pythonfmu3), built once."""
    pytest.importorskip("pythonfmu3")
    from sph_service.fmu.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu3"), fmi=3)


@pytest.fixture(scope="session")
def dask_client():
    """A dask client of one LocalCluster (two single-threaded worker processes) for the session."""
    from sph_service.sweeps.execute import connect

    client, cluster = connect(n_workers=2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def fuzz_svc(tmp_path_factory):
    """A ``serve`` process with the reliability tests' limits, one per test module."""
    from tests._service import FUZZ_LIMITS, ServiceProcess

    s = ServiceProcess(tmp_path_factory.mktemp("fuzz"), args=FUZZ_LIMITS)
    yield s
    assert s.close() == 0, s.log_path.read_text()[-3000:]
