"""Per-contact history: a fixed-capacity table per grain, keyed by grain ids.

Layout (struct of arrays; row i belongs to the grain stored at array index i, and
moves with it when the grains are permuted into cell order):

    keys[N, K]      int64    partner key: its grain id (>= 0), or a boundary key
                             (:func:`wall_key`, :func:`ghost_key`, :func:`bottom_key`, < 0)
    count[N]        int64    slots in use in row i (slots 0 .. count-1, unordered)
    spring[N, K, 3] float64  tangential spring xi [m] (2D: third component 0)
    roll[N, K, 3]   float64  rolling spring torque M [N m] (2D: only the z component)
    stamp[N, K]     int64    last step the contact was seen
    need[1]         int64    overflow report: the largest row size asked for

Each pair is stored twice, in i's row and in j's (gather-only pair loops: grain i
writes only its own row, so ``prange`` over grains needs no atomics); the laws keep
the two copies exact opposites (sph_service.engine.effects.contact_laws). Per step, for every pair
in contact, grain i calls :func:`touch` (find or insert, stamp it), reads and writes
its slot, and after its pairs :func:`prune` (given how many it touched) drops the contacts not seen this step (a
contact that opens loses its history, as in DEM). A full row sets ``need`` and
:func:`touch` returns -1: the caller evaluates that contact with a fresh (zero)
spring this step and grows the table (:meth:`ContactTable.grown`) before the next,
like the neighbour list's capacity (engine/neighbours.py, stepper status[4]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ..jit import njit, prange

#: boundary keys (all < 0, disjoint ranges; docs/contact.md sec. 8): a grain's own
#: mirror ghost (or wall site) in wall w (row of walls[]) -> -1 - w, in [-MAX_WALLS, -1];
#: bottom particle b -> -1 - MAX_WALLS - b, in (GHOST_KEY0, -1 - MAX_WALLS]; the mirror
#: ghost of *another* grain, of id g, in wall w -> GHOST_KEY0 - (g MAX_WALLS + w), <= GHOST_KEY0.
#: A grain that sees its own ghost and a neighbour's across one wall (s_i + s_j < H for
#: their distances to it) so keeps one spring per ghost; every key is stable across
#: list rebuilds and the reorder (walls' rows and grain ids do not change).
MAX_WALLS = 64
GHOST_KEY0 = -(1 << 40)


def wall_key(w: int) -> int:
    """Key of the contact with the grain's own mirror ghost in wall w (w: row in the
    stepper's walls[])."""
    if not 0 <= w < MAX_WALLS:
        raise ValueError(f"wall index {w} outside [0, {MAX_WALLS})")
    return -1 - w


def ghost_key(w: int, g: int) -> int:
    """Key of the contact with the mirror ghost of another grain, of id g, in wall w."""
    if not 0 <= w < MAX_WALLS:
        raise ValueError(f"wall index {w} outside [0, {MAX_WALLS})")
    if not 0 <= g < (2**62) // MAX_WALLS:
        raise ValueError(f"grain id {g} outside [0, 2^62 / {MAX_WALLS})")
    return GHOST_KEY0 - (g * MAX_WALLS + w)


def bottom_key(b: int) -> int:
    """Key of the contact with fixed bottom particle b (its index in the bottom row)."""
    if not 0 <= b < -GHOST_KEY0 - 1 - MAX_WALLS:
        raise ValueError(f"bottom particle index {b} outside [0, 2^40 - 1 - {MAX_WALLS})")
    return -1 - MAX_WALLS - b


def is_bottom_key(keys):
    """Whether a key (int or array) is a bottom particle's (a fixed disc of diameter d)."""
    return (keys <= -1 - MAX_WALLS) & (keys > GHOST_KEY0)


@njit(cache=True, inline="always")
def mirror_key(w, src, i, ids):
    """Key in row i of the mirror ghost (or wall site) of grain src (array index) in
    wall w: :func:`wall_key` for i's own, :func:`ghost_key` for another grain's."""
    if src == i:
        return -1 - w
    return GHOST_KEY0 - (ids[src] * MAX_WALLS + w)


@njit(cache=True, inline="always")
def find(keys, count, i, key):
    """Slot of the contact (i, key) or -1."""
    for s in range(count[i]):
        if keys[i, s] == key:
            return s
    return -1


@njit(cache=True)
def touch(keys, count, spring, roll, stamp, need, i, key, step):
    """Find or insert the contact (i, key), stamp it with ``step``; returns its slot,
    or -1 when row i is full (``need[0]`` is then raised to the size it needed). A new
    contact starts with zero springs."""
    s = find(keys, count, i, key)
    if s < 0:
        c = count[i]
        if c >= keys.shape[1]:
            if c + 1 > need[0]:
                need[0] = c + 1  # a race between rows writes a smaller value at worst once per row
            return -1
        s = c
        keys[i, s] = key
        for k in range(3):
            spring[i, s, k] = 0.0
            roll[i, s, k] = 0.0
        count[i] = c + 1
    stamp[i, s] = step
    return s


@njit(cache=True)
def remove(keys, count, spring, roll, stamp, i, s):
    """Drop slot s of row i (the last slot moves into it)."""
    last = count[i] - 1
    if s != last:
        keys[i, s] = keys[i, last]
        stamp[i, s] = stamp[i, last]
        for k in range(3):
            spring[i, s, k] = spring[i, last, k]
            roll[i, s, k] = roll[i, last, k]
    count[i] = last


@njit(cache=True)
def prune(keys, count, spring, roll, stamp, need, i, step, seen):
    """Drop the contacts of row i not seen at ``step``; ``seen`` is the number of
    contacts grain i touched this step, so that ``need[0]`` reports the exact row size
    an overflowing row needs."""
    if seen > keys.shape[1] and seen > need[0]:
        need[0] = seen
    s = 0
    while s < count[i]:
        if stamp[i, s] != step:
            remove(keys, count, spring, roll, stamp, i, s)
        else:
            s += 1


@njit(cache=True, parallel=True)
def permute_rows(order, keys, count, spring, roll, stamp, keys2, count2, spring2, roll2, stamp2):
    """Row s of the output = row order[s] of the input (the stepper's reorder: x[s] <-
    x[order[s]]). Keys are grain ids, so they need no renaming."""
    n = order.shape[0]
    K = keys.shape[1]
    for s in prange(n):
        j = order[s]
        c = count[j]
        count2[s] = c
        for q in range(c):
            keys2[s, q] = keys[j, q]
            stamp2[s, q] = stamp[j, q]
            for k in range(3):
                spring2[s, q, k] = spring[j, q, k]
                roll2[s, q, k] = roll[j, q, k]
        for q in range(c, K):
            keys2[s, q] = 0
            stamp2[s, q] = -1


@dataclass
class ContactTable:
    """The history arrays of N grains with capacity K contacts per grain."""

    keys: np.ndarray
    count: np.ndarray
    spring: np.ndarray
    roll: np.ndarray
    stamp: np.ndarray
    need: np.ndarray

    @classmethod
    def empty(cls, n: int, capacity: int) -> "ContactTable":
        if n < 0 or capacity < 1:
            raise ValueError(f"contact table: n = {n} must be >= 0 and capacity = {capacity} >= 1")
        return cls(
            keys=np.zeros((n, capacity), np.int64), count=np.zeros(n, np.int64),
            spring=np.zeros((n, capacity, 3)), roll=np.zeros((n, capacity, 3)),
            stamp=np.full((n, capacity), -1, np.int64), need=np.zeros(1, np.int64),
        )  # fmt: skip

    @property
    def capacity(self) -> int:
        return self.keys.shape[1]

    @property
    def overflowed(self) -> bool:
        return int(self.need[0]) > self.capacity

    def arrays(self):
        return self.keys, self.count, self.spring, self.roll, self.stamp

    def grown(self, capacity: int | None = None) -> "ContactTable":
        """A copy with capacity max(asked, 1.5 x needed); the need flag cleared."""
        new_k = capacity or max(int(self.need[0]) + int(self.need[0]) // 2, self.capacity + 1)
        if new_k < self.capacity:
            raise ValueError(f"contact table: capacity {new_k} below the current {self.capacity}")
        t = ContactTable.empty(self.keys.shape[0], new_k)
        k = self.capacity
        t.keys[:, :k], t.spring[:, :k], t.roll[:, :k], t.stamp[:, :k] = self.keys, self.spring, self.roll, self.stamp
        t.count[:] = self.count
        return t

    def permuted(self, order: np.ndarray) -> "ContactTable":
        """Rows reordered with the grains: new row s = old row order[s]."""
        t = ContactTable.empty(self.keys.shape[0], self.capacity)
        t.need[:] = self.need
        permute_rows(np.asarray(order, np.int64), *self.arrays(), *t.arrays())
        return t

    def spring_energy(self, k_t: float, k_r: float) -> float:
        """Elastic energy stored in the springs [J] (2D: J/m): each pair is stored twice,
        so half of sum k_t |xi|^2 / 2 + |M|^2 / (2 k_r) over all slots."""
        mask = np.arange(self.capacity)[None, :] < self.count[:, None]
        e = 0.5 * k_t * np.sum((self.spring**2).sum(-1)[mask])
        if k_r > 0.0:
            e += np.sum((self.roll**2).sum(-1)[mask]) / (2.0 * k_r)
        return 0.5 * float(e)
