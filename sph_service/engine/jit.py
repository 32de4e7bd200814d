"""The engine's numba entry point: ``njit`` and ``prange``, imported by every compiled
module of the engine instead of from numba directly, so that numba's on-disk cache is
made safe (:mod:`.numba_cache`: locked index, engine-wide source stamp) before the first
function is decorated -- and only by modules that compile: the readers and clients that
import a numpy-only engine module (observer, layout) import no numba."""

from numba import njit, prange

from .numba_cache import install

install()

#: LLVM's fast-math flags of the two pair passes (pairs.pair_sums, the density pass; the
#: force pass as hooks.pair_forces compiles it), none that assumes finite values (the
#: divergence checks test for NaN): ``contract`` lets a * b + c become one fused
#: multiply-add, ``reassoc`` reorders sums, ``arcp`` multiplies by a reciprocal where a
#: division was written, ``nsz`` ignores the sign of a zero. Each changes results by
#: round-off only. A grain lying on a mirror wall then leaves it by round-off, and the
#: drift reflects it (effects/mirror_walls.WALL_ROUND_OFF). Measured (docs/accuracy.md,
#: "The peer: PySPH"): the density pass gains with all four, and so does the force pass
#: where it reads the stored pair gradients (the wide kernels); the frictional flow's
#: force pass ran 2.5 % slower with ``reassoc``, so the other force passes take
#: IN_ORDER_FASTMATH, the same flags with the sums added in the order written
#: (hooks.pair_forces chooses).
PAIR_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}  # (numba takes a set, not a frozenset)
IN_ORDER_FASTMATH = PAIR_FASTMATH - {"reassoc"}

__all__ = ["IN_ORDER_FASTMATH", "PAIR_FASTMATH", "njit", "prange"]
