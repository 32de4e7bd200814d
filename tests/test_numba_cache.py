"""numba's on-disk cache shared by processes that compile at once (engine/numba_cache.py).

Two spawned processes compile, in lockstep, different closure variants of one function
(as two pytest-xdist or Dask workers compile two scene structures of the stepper) into
one cache folder; a third process then loads every variant and calls it. Each variant
returns its own closed-over constant, so a variant that loaded another one's code
returns a wrong value. The interleaving that corrupts numba's index is made certain
rather than left to chance. In the control run (numba's own save/load) the two
processes meet at a barrier after every index read (both read it before either
writes), the first writes its index before the second does, and its data file after
the second's: the index on disk is the second's, the data file of the same name the
first's, for every variant. With the lock, which holds a process's whole save, a
barrier inside it would deadlock, so there each process pauses after reading the index
and the first again before writing its data (the lock must give every variant its own
code whatever the interleaving)."""

from __future__ import annotations

import multiprocessing as mp
import time

import pytest
from numba import njit

#: pauses of the interleaving with the lock [s]: far longer than an index read or write
READ_PAUSE = 0.3
WRITE_PAUSE = 0.6
VARIANTS = 3


def make(k):
    """A compiled closure over the constant k: one cache index, one overload per k."""
    K = k

    def f(x):
        return x + K

    return njit(cache=True)(f)


def _compile(locked, first, ks, barrier, done):
    from numba.core import caching

    from sph_service.engine import numba_cache

    (numba_cache.install if locked else numba_cache.uninstall)()
    cls = caching.IndexDataCacheFile
    read, write_index, write = cls._load_index, cls._save_index, cls._save_data

    def slow_read(self):
        out = read(self)
        if locked:
            time.sleep(READ_PAUSE)
        else:
            barrier.wait()  # both processes have read the index (they read it as often)
        return out

    def ordered_index(self, overloads):
        # control: the first process's index is written first, the second's over it
        if not first:
            barrier.wait()
        write_index(self, overloads)
        if first:
            barrier.wait()

    def slow_write(self, name, data):
        if locked:
            if first:
                time.sleep(WRITE_PAUSE)
            write(self, name, data)
            return
        # control: the second process's data file is written first, the first's over it
        if first:
            barrier.wait()
        write(self, name, data)
        if not first:
            barrier.wait()

    cls._load_index, cls._save_data = slow_read, slow_write
    if not locked:
        cls._save_index = ordered_index
    for k in ks:
        barrier.wait()
        make(k)(0)
    done.put(True)


def _load_all(ks, out):
    from sph_service.engine import numba_cache

    numba_cache.install()
    out.put({k: make(k)(0) for k in ks})


def _run(tmp_path, monkeypatch, locked):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # read by the children's numba at import
    ctx = mp.get_context("spawn")
    barrier, q = ctx.Barrier(2, timeout=60), ctx.Queue()  # (a broken run fails instead of hanging)
    ks = [range(0, 2 * VARIANTS, 2), range(1, 2 * VARIANTS, 2)]
    procs = [ctx.Process(target=_compile, args=(locked, i == 0, ks[i], barrier, q)) for i in (0, 1)]
    for p in procs:
        p.start()
    for _ in procs:
        assert q.get(timeout=120)
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    loader = ctx.Process(target=_load_all, args=(range(2 * VARIANTS), q))
    loader.start()
    values = q.get(timeout=120)
    loader.join(timeout=60)
    return {k: v for k, v in values.items() if v != k}


def test_processes_compiling_variants_at_once_each_load_their_own_code(tmp_path, monkeypatch):
    assert _run(tmp_path, monkeypatch, locked=True) == {}


def test_control_numbas_own_cache_hands_one_variant_anothers_code(tmp_path, monkeypatch):
    """The race the lock removes, shown with numba's own save/load: if this stops
    failing to be wrong (a numba release that locks its index), the lock may go."""
    wrong = _run(tmp_path, monkeypatch, locked=False)
    assert wrong, "numba's unlocked cache no longer mixes up variants under this interleaving"


def test_engine_digest_changes_with_any_engine_source(tmp_path):
    """The digest behind every package function's cache stamp moves when any .py file of
    the tree changes -- a file of another module than the compiled function's own --
    and not when a non-source file does."""
    from sph_service.engine.numba_cache import engine_digest

    (tmp_path / "effects").mkdir()
    (tmp_path / "stepper.py").write_text("A = 1\n")
    (tmp_path / "effects" / "friction.py").write_text("MU = 0.5\n")
    d0 = engine_digest(str(tmp_path))
    engine_digest.cache_clear()
    (tmp_path / "notes.txt").write_text("not a source")
    assert engine_digest(str(tmp_path)) == d0
    engine_digest.cache_clear()
    (tmp_path / "effects" / "friction.py").write_text("MU = 0.6\n")
    assert engine_digest(str(tmp_path)) != d0
    engine_digest.cache_clear()


def test_a_package_function_is_stamped_with_the_engine_digest():
    """An engine function's cache entry is stamped with (its own file's hash, the engine
    digest), so that a stepper compiled against an older effects/*.py is never loaded."""
    from numba.core import caching

    from sph_service.engine import kernels, numba_cache

    cache_file = kernels.kernel_df._cache._cache_file
    own = numba_cache._ORIGINAL[(caching._SourceFileBackedLocatorMixin, "get_source_stamp")](kernels.kernel_df._cache._impl.locator)
    assert cache_file._source_stamp == (own, numba_cache.engine_digest())


def test_every_compiled_engine_module_imports_numba_through_the_jit_module():
    """A module that took ``njit`` from numba directly could decorate before the lock and
    the engine-wide stamp are installed (engine/jit.py)."""
    import pathlib
    import re

    import sph_service.engine as engine

    root = pathlib.Path(engine.__file__).parent
    direct = [str(p.relative_to(root)) for p in root.rglob("*.py") if p.name not in ("jit.py", "numba_cache.py")
              and re.search(r"^\s*from numba import .*\b(njit|jit|prange)\b", p.read_text(), re.M)]  # fmt: skip
    assert direct == []
