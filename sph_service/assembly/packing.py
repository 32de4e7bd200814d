"""A random packing of equal discs by sequential deposition (2D).

Laboratory columns are poured: their grains sit in a random packing, not in the
hexagonal lattice of the paper's column. A lattice of equal discs can only fail along
its close-packed lines, at 60 degrees to the floor, so the part of a lattice column
behind the line through the gate's foot stands as it was built. This module builds a
deposited packing instead, by the sequential
deposition of Visscher & Bolsterli (1972, Nature 239:504): grains are dropped one at a
time at a uniformly random x between the walls; each falls vertically until it touches
a grain (or a bottom particle), then rolls over that grain, downhill, until it touches
a second one or a wall, and stays where it rests on two grains whose centres bracket its
own x (or on one grain and the wall it leans on). Otherwise it rolls on over the lower
support, or falls off it and drops again. Every grain then touches at least two
others (or one and a wall) at exactly r = d, none closer: :func:`check_deposit` states
what the tests check. On a regular row of equal discs the deposit keeps the row's
triangular order, with vacancies (docs/contact.md sec. 14, "The initial packing"): a
disordered packing needs grains of different sizes.

Pure numpy; the work per grain is bounded by the grains within 2 d of its column
(bins of width d), so a 10^4-grain column builds in seconds.
"""

from __future__ import annotations

import math

import numpy as np

_TOUCH = 1e-7  # relative tolerance of "touching" [-] (the construction is exact up to round-off)


class _Bins:
    """Centres [m] in vertical bins of width d, for the neighbours of one x: the bins
    within ``reach`` of x's hold every centre closer than (reach - 1) d in x."""

    def __init__(self, d: float, width: float, capacity: int):
        self.d = d
        self.x = np.empty((capacity, 2))
        self.n = 0
        self.bins: list[list[int]] = [[] for _ in range(int(width / d) + 3)]

    def add(self, p) -> None:
        self.x[self.n] = p
        self.bins[self._bin(p[0])].append(self.n)
        self.n += 1

    def _bin(self, x: float) -> int:
        return min(max(int(x / self.d) + 1, 0), len(self.bins) - 1)

    def near(self, x: float, reach: int) -> np.ndarray:
        b = self._bin(x)
        idx = [i for k in range(max(b - reach, 0), min(b + reach + 1, len(self.bins))) for i in self.bins[k]]
        return np.asarray(idx, dtype=np.int64)


def deposit(n: int, lo: float, hi: float, d: float, floor_x: np.ndarray, rng: np.random.Generator,
            max_rolls: int = 1000) -> np.ndarray:
    """(n, 2) centres [m] of n discs of diameter d [m] deposited between walls at x = lo and
    x = hi [m] onto fixed discs of the same diameter centred at (floor_x, 0) [m] (the bottom
    row; consecutive ones at most d apart, so that nothing falls through)."""
    if hi - lo < 2 * d:
        raise ValueError(f"geometry: the deposit needs a column at least 2 d wide, got {(hi - lo) / d:.3g} d")
    floor_x = np.asarray(floor_x, dtype=np.float64)
    bins = _Bins(d, hi + d, n + floor_x.size)
    for fx in floor_x:
        bins.add((fx, 0.0))
    first = bins.n
    a, b = lo + 0.5 * d, hi - 0.5 * d
    for _ in range(n):
        bins.add(_place(float(rng.uniform(a, b)), bins, d, a, b, max_rolls))
    return bins.x[first : bins.n].copy()


def holds(p: np.ndarray, contacts: np.ndarray) -> bool:
    """Whether a disc at p [m] rests on two of the discs centred at ``contacts`` (k, 2) [m]
    that touch it, under gravity along -y and without friction: the directions to two of
    them bracket straight down within an angle below pi (each carries a compressive
    force). A contact may be level with p or above it (a disc wedged under an overhang)."""
    if contacts.shape[0] < 2:
        return False
    u = contacts - p
    phi = np.arctan2(u[:, 0], -u[:, 1])  # angle from straight down, positive towards +x [rad]
    left, right = phi[phi <= 0.0], phi[phi >= 0.0]
    return bool(left.size and right.size and (right.min() - left.max()) < math.pi * (1 - 1e-9))


def _drop(x: float, y_top: float, bins: _Bins, d: float):
    """Fall vertically at x from above y_top [m]: the landing centre and the grain touched."""
    idx = bins.near(x, 2)  # every centre within d of x
    c = bins.x[idx]
    dx = c[:, 0] - x
    ok = (np.abs(dx) < d * (1 - _TOUCH)) & (c[:, 1] < y_top)
    if not ok.any():
        raise ValueError("geometry: a deposited grain found nothing below it (the bottom row has a gap)")
    y = np.where(ok, c[:, 1] + np.sqrt(np.maximum(d * d - dx * dx, 0.0)), -np.inf)
    k = int(np.argmax(y))
    return np.array([x, y[k]]), int(idx[k])


def _place(x: float, bins: _Bins, d: float, a: float, b: float, max_rolls: int) -> np.ndarray:
    p, s = _drop(x, np.inf, bins, d)
    for _ in range(max_rolls):
        idx = bins.near(p[0], 4)  # every centre within 3 d of p: the support's neighbours within 2 d
        c = bins.x[idx]
        r = np.hypot(c[:, 0] - p[0], c[:, 1] - p[1])
        if holds(p, c[r < d * (1 + _TOUCH)]):
            return p  # rests on two grains
        q = bins.x[s]
        side = 1.0 if p[0] >= q[0] else -1.0
        if (side > 0 and p[0] >= b - _TOUCH * d) or (side < 0 and p[0] <= a + _TOUCH * d):
            return p  # leans on the wall it would roll into
        th0 = math.atan2(p[1] - q[1], p[0] - q[0])
        end = 0.0 if side > 0 else math.pi  # rolls down to the height of the support's centre
        span = side * (th0 - end)
        hit, hit_t, hit_p = -1, math.inf, None
        rel = c - q
        dist = np.hypot(rel[:, 0], rel[:, 1])
        for k in np.nonzero((dist < 2 * d) & (dist > _TOUCH * d) & (idx != s))[0]:
            mid = q + 0.5 * rel[k]
            h = math.sqrt(max(d * d - 0.25 * dist[k] ** 2, 0.0))
            perp = np.array([-rel[k, 1], rel[k, 0]]) / dist[k]
            for t_p in (mid + h * perp, mid - h * perp):
                t = side * (th0 - math.atan2(t_p[1] - q[1], t_p[0] - q[0]))
                if 1e-9 < t <= span + 1e-9 and t < hit_t:
                    hit, hit_t, hit_p = int(idx[k]), t, t_p
        wall = b if side > 0 else a
        if abs(wall - q[0]) < d:
            t = side * (th0 - math.acos((wall - q[0]) / d))
            if -1e-9 <= t <= span + 1e-9 and t <= hit_t:
                th = th0 - side * max(t, 0.0)
                return q + d * np.array([math.cos(th), math.sin(th)])  # leans on the wall
        if hit < 0:  # past the support's side (or already below its centre): falls off and drops again
            start = p if span <= 0.0 else q + np.array([side * d, 0.0])
            p, s = _drop(min(max(start[0], a), b), start[1] + 1e-9 * d, bins, d)
            continue
        p = hit_p
        if holds(p, bins.x[[s, hit]]):
            return p  # rests on the two
        s = hit  # both on one side of the vertical: rolls on over the one it reached
    raise ValueError(f"geometry: a deposited grain did not come to rest in {max_rolls} rolls")


def check_deposit(x: np.ndarray, lo: float, hi: float, d: float, floor_x: np.ndarray) -> dict:
    """What sequential deposition guarantees, measured on x (n, 2) [m]: the smallest centre
    distance over d (>= 1 - 1e-7), grains outside [lo + d/2, hi - d/2], and grains that do
    not rest (neither two supports below bracketing x, nor one support and a wall)."""
    allc = np.vstack([np.stack([floor_x, np.zeros_like(floor_x)], axis=1), x])
    dmin, unsupported = math.inf, 0
    for i, p in enumerate(x):
        r = np.hypot(allc[:, 0] - p[0], allc[:, 1] - p[1])
        r[floor_x.size + i] = math.inf
        dmin = min(dmin, float(r.min()))
        touch = allc[r < d * (1 + _TOUCH)]
        if p[0] <= lo + 0.5 * d + 2 * _TOUCH * d:  # a wall is a contact straight to the side
            touch = np.vstack([touch, [[p[0] - d, p[1]]]])
        if p[0] >= hi - 0.5 * d - 2 * _TOUCH * d:
            touch = np.vstack([touch, [[p[0] + d, p[1]]]])
        unsupported += not holds(p, touch)
    outside = int(np.sum((x[:, 0] < lo + 0.5 * d * (1 - _TOUCH)) | (x[:, 0] > hi - 0.5 * d * (1 - _TOUCH))))
    return {"min_distance_over_d": dmin / d, "outside": outside, "unsupported": unsupported}
