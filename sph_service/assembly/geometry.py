"""Initial arrangements of grains, walls and bottom particles.

Conventions: the last axis is vertical (x in 1D, y in 2D, z in 3D); the bottom row of
fixed particles has its centres at height 0, and the grains stand on it.

2D hexagonal column (the paper's case): layer j (j = 0, 1, ...) is at height
(j + 1) (sqrt 3 / 2) d; even layers sit in the hollows of the bottom row
(x = d, 2d, ..., n d), odd layers above the bottom particles (x = d/2, 3d/2, ...).
Every grain then touches its neighbours at exactly r = d. With n grains per layer
the offset rows span n + 1/2 grain diameters, so the column is (n + 1/2) d wide:
for the paper's 10 grains per layer and d = 0.016 m that is 0.168 m, not 0.16 m.

3D column: square layers, alternate layers shifted by (d/2, d/2) and stacked
d/sqrt(2) apart (body-centred), again with every contact at r = d.

1D column: grains stacked at spacing d on one bottom particle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SQRT3_2 = math.sqrt(3.0) / 2.0


@dataclass
class Layout:
    """Grains and boundaries before the engine allocates its buffers.

    x, v: (N, D) initial positions [m] and velocities [m/s].
    walls: list of (name, axis, position [m]); gate_name marks the removable one.
    bottom: (Nb, D) fixed particle centres [m]; bottom_origin, bottom_count: the
    lattice they lie on (spacing d) along the horizontal axes.
    domain_lo, domain_hi: the domain box [m].
    cell_volume: volume per grain of the lattice [m^D] (continuum kernels' mass).
    """

    x: np.ndarray
    v: np.ndarray
    walls: list = field(default_factory=list)
    gate_name: str | None = None
    bottom: np.ndarray | None = None
    bottom_origin: np.ndarray | None = None
    bottom_count: np.ndarray | None = None
    domain_lo: np.ndarray | None = None
    domain_hi: np.ndarray | None = None
    cell_volume: float = 1.0
    column_width: float = 0.0
    column_height: float = 0.0
    grid_top: float = 0.0  # [m] the cell grid's vertical extent (grid_top(); 0: the domain's top)


def hex_layers(per_layer: int, layers: int, s: float, x0: float = 0.0) -> np.ndarray:
    """2D hexagonal layers of spacing s standing on a bottom row at height 0."""
    pts = []
    for j in range(layers):
        y = (j + 1) * SQRT3_2 * s
        off = s if j % 2 == 0 else 0.5 * s
        for i in range(per_layer):
            pts.append((x0 + off + i * s, y))
    return np.array(pts, dtype=np.float64)


def bcc_layers(per_layer: int, layers: int, s: float) -> np.ndarray:
    """3D body-centred layers of spacing s (every contact at r = s), on z = 0."""
    pts = []
    dz = s / math.sqrt(2.0)
    for j in range(layers):
        z = (j + 1) * dz
        off = s if j % 2 == 0 else 0.5 * s
        for iy in range(per_layer):
            for ix in range(per_layer):
                pts.append((off + ix * s, off + iy * s, z))
    return np.array(pts, dtype=np.float64)


def bottom_count(length: float, s: float) -> int:
    """Bottom particles at 0.5 s, 1.5 s, ... whose centres lie in [0, length] [m]."""
    return max(1, int(math.floor(length / s - 0.5 + 1e-9)) + 1)


@dataclass(frozen=True)
class LayoutPlan:
    """The sizes of a scene's layout, computed without laying anything out (for the
    cost estimate at submission, assembly/cost.py). ``domain_lo``/``domain_hi`` [m]:
    the domain box (jitter and hard cases never change it)."""

    grains: int
    bottom: int  # fixed bottom particles
    walls: tuple[str, ...]  # mirror walls, by name
    domain_lo: tuple[float, ...]
    domain_hi: tuple[float, ...]
    grid_top: float = 0.0  # [m] the cell grid's vertical extent (grid_top(); 0: the domain's top)


def grid_top(column_height: float, top: float, d: float) -> float:
    """How high [m] the neighbour grid's cells reach for a column of ``column_height`` [m]
    standing on the floor in a domain ``top`` [m] high, grain diameter d [m]: the default
    domain top's height, max(3 H, H + 10 d), or the domain's top if lower. A grain above
    it is binned into the grid's top row (neighbours.cell_index clamps): the search stays
    exact, since two grains within the search radius are in the same or adjacent rows,
    and a tall open top (the domain rule's, contact/domain_check.py: the energy bound is
    150 m and more at lab scale) costs no cells. Only the grains up there share rows."""
    return min(top, max(3.0 * column_height, column_height + 10.0 * d))


def _lattice_extent(kind: str, dim: int, n: int, L: int, s: float) -> tuple[tuple, tuple]:
    """(min, max) corner of the grains of hex_layers / bcc_layers / the 1D rows [m]."""
    if dim == 1:
        return ((s,), (L * s,)) if kind == "column" else ((0.0,), ((n - 1) * s,))
    lo_x = 0.5 * s if L > 1 else s  # odd layers start at s/2, even ones at s
    hi_x = n * s  # even layers end at s + (n - 1) s
    if dim == 2:
        return (lo_x, SQRT3_2 * s), (hi_x, L * SQRT3_2 * s)
    dz = s / math.sqrt(2.0)
    return (lo_x, lo_x, dz), (hi_x, hi_x, L * dz)


def check_geometry(scene) -> LayoutPlan:
    """Validate the scene's geometry against its effects and return its sizes, without
    allocating the lattice. :func:`build_layout` calls it first: a scene accepted here
    lays out, and a scene refused here is refused with the same message (ValueError
    naming the field) at submission and at build."""
    g = scene.geometry
    dim = scene.dimension
    d = scene.material.grain_diameter
    s = g.spacing * d
    pipe = scene.pipeline
    n, L = g.per_layer, g.layers
    grains = (L if g.kind == "column" else n) if dim == 1 else (n * L if dim == 2 else n * n * L)
    if "gate" in pipe and g.kind not in ("column", "tank"):
        raise ValueError(f"geometry.kind: a {g.kind!r} has no gate; effect 'gate' needs geometry.kind "
                         "'column' or 'tank' (or remove 'gate' from effects)")
    if "gate" in pipe and scene.mirror_walls is None:
        raise ValueError("mirror_walls: effect 'gate' is a mirror wall; the [mirror_walls] table is missing")
    if g.packing == "deposited" and (dim != 2 or g.kind not in ("column", "tank")):
        raise ValueError(f"geometry.packing: 'deposited' is built for 2D columns and tanks, not a "
                         f"{dim}D {g.kind!r} (use 'lattice')")
    if g.packing == "deposited" and "bottom_particles" not in scene.effects:
        raise ValueError("geometry.packing: 'deposited' drops the grains onto the bottom row; "
                         "effect 'bottom_particles' is missing")
    lo_c, hi_c = _lattice_extent(g.kind, dim, n, L, s)
    if g.kind == "cluster":
        c = 1.0 - g.compression
        span = max((h - l) * c for l, h in zip(lo_c, hi_c)) + 2 * d
        half = 0.5 * g.domain_height if g.domain_height is not None else 3.0 * span
        if half < span:
            raise ValueError(f"geometry.domain_height: {2 * half} m is smaller than the cluster ({2 * span} m)")
        return LayoutPlan(grains, 0, (), (0.0,) * dim, (2.0 * half,) * dim)
    if dim == 1:
        top = g.domain_height or 3.0 * L * s + 2 * d
        return LayoutPlan(grains, 1, (), (0.0,), (top,))
    width = (n + 0.5) * s
    height = L * SQRT3_2 * s if dim == 2 else L * s / math.sqrt(2.0)
    top = g.domain_height if g.domain_height is not None else max(3.0 * height, height + 10 * d)
    collapse = "gate" in scene.effects and g.kind != "block"
    # the column's channel (a block is laid out as a column first, _block)
    gate_x = g.gate_position if g.gate_position is not None else width
    length = g.channel_length if g.channel_length is not None else (4.0 * width if collapse else width)
    if gate_x > length:
        raise ValueError("geometry.gate_position: beyond geometry.channel_length")
    if gate_x < hi_c[0]:
        raise ValueError(f"geometry.gate_position: {gate_x} m cuts through the column (needs >= {hi_c[0]:.6g} m)")
    walls = []
    mw = scene.mirror_walls
    if mw is not None:
        if mw.left:
            walls.append("left")
        if collapse:
            walls.append("gate")
        if g.kind == "block" or (mw.right and (not collapse or length > gate_x)):
            walls.append("right")  # a block always has its right wall (the one it hits)
        if dim == 3 and mw.sides:
            walls += ["front", "back"]
        if mw.floor:
            walls.append("floor")
    if g.kind == "block":
        gap = g.wall_gap if g.wall_gap is not None else 2.0 * width
        length = g.channel_length if g.channel_length is not None else width + gap
    nbx = bottom_count(length, s)  # as build_layout lays them out
    nby = bottom_count(width, s) if dim == 3 else 1
    hi = (length, top) if dim == 2 else (length, width, top)
    return LayoutPlan(grains, nbx * nby, tuple(walls), (0.0,) * dim, hi, grid_top(height, top, d))


def build_layout(scene) -> Layout:
    check_geometry(scene)
    g = scene.geometry
    dim = scene.dimension
    d = scene.material.grain_diameter
    s = g.spacing * d
    if g.kind == "column" or g.kind == "tank":
        lay = _column(scene, dim, d, s)
    elif g.kind == "cluster":
        lay = _cluster(scene, dim, d, s)
    else:
        lay = _block(scene, dim, d, s)
    rng = np.random.default_rng(g.seed)
    if g.jitter > 0.0:
        lay.x = lay.x + rng.uniform(-g.jitter * d, g.jitter * d, size=lay.x.shape)
        _keep_inside(lay, d)
    if g.coincident_pairs:
        k = min(g.coincident_pairs, lay.x.shape[0] // 2)
        lay.x[1 : 2 * k : 2] = lay.x[0 : 2 * k : 2]
    if g.on_wall and lay.walls:
        left = [w for w in lay.walls if w[0] == "left"]
        if left:
            _, ax, pos = left[0]
            k = min(g.on_wall, lay.x.shape[0])
            near = np.argsort(lay.x[:, ax])[:k]
            lay.x[near, ax] = pos
    if g.velocity is not None:
        lay.v[:] = np.asarray(g.velocity, dtype=np.float64)
    return lay


def _keep_inside(lay: Layout, d: float):
    """After jitter: keep grains strictly inside walls and above the bottom row."""
    vert = lay.x.shape[1] - 1
    lo = lay.domain_lo.copy()
    hi = lay.domain_hi.copy()
    for name, ax, pos in lay.walls:
        if name in ("left",) or pos <= lay.x[:, ax].min():
            lo[ax] = max(lo[ax], pos)
        else:
            hi[ax] = min(hi[ax], pos)
    lo[vert] = max(lo[vert], 0.0)
    margin = 0.05 * d
    lay.x = np.clip(lay.x, lo + margin, hi - margin)


def _column(scene, dim, d, s) -> Layout:
    g = scene.geometry
    n, L = g.per_layer, g.layers
    if dim == 1:
        x = (np.arange(L, dtype=np.float64)[:, None] + 1.0) * s
        height = L * s
        top = g.domain_height or 3.0 * height + 2 * d
        return Layout(
            x=x, v=np.zeros_like(x), bottom=np.zeros((1, 1)), bottom_origin=np.zeros(0),
            bottom_count=np.zeros(0, dtype=np.int64), domain_lo=np.array([0.0]),
            domain_hi=np.array([top]), cell_volume=s, column_width=0.0, column_height=height,
        )  # fmt: skip
    if dim == 2:
        x = hex_layers(n, L, s)
        width = (n + 0.5) * s
        height = L * SQRT3_2 * s
        cell_volume = SQRT3_2 * s * s
    else:
        x = bcc_layers(n, L, s)
        width = (n + 0.5) * s
        height = L * s / math.sqrt(2.0)
        cell_volume = s**3 / math.sqrt(2.0)
    is_collapse = "gate" in scene.effects
    gate_x = g.gate_position if g.gate_position is not None else width
    length = g.channel_length if g.channel_length is not None else (4.0 * width if is_collapse else width)
    if gate_x > length:
        raise ValueError("geometry.gate_position: beyond geometry.channel_length")
    if gate_x < x[:, 0].max():
        raise ValueError(f"geometry.gate_position: {gate_x} m cuts through the column (needs >= {x[:, 0].max():.6g} m)")
    top = g.domain_height if g.domain_height is not None else max(3.0 * height, height + 10 * d)
    walls = []
    mw = scene.mirror_walls
    if mw is not None:
        if mw.left:
            walls.append(("left", 0, 0.0))
        if is_collapse:
            walls.append(("gate", 0, gate_x))
        if mw.right and (not is_collapse or length > gate_x):
            walls.append(("right", 0, length))
        if dim == 3 and mw.sides:
            walls.append(("front", 1, 0.0))
            walls.append(("back", 1, width))
        if mw.floor:
            # half a layer below the lowest layer: its ghosts continue the lattice
            walls.append(("floor", dim - 1, 0.5 * float(x[:, -1].min())))
    # bottom row: centres at height 0, at the lattice spacing s (= d for one particle per grain),
    # every centre inside the channel, a wall's line included: a grain of the even layers
    # touching the wall at x = (n + 1/2) s rests on the particle at n s and the one on the wall
    nbx = bottom_count(length, s)
    bxs = 0.5 * s + s * np.arange(nbx)
    if dim == 2:
        bottom = np.stack([bxs, np.zeros(nbx)], axis=1)
        b_origin = np.array([0.5 * s])
        b_count = np.array([nbx], dtype=np.int64)
        lo = np.array([0.0, 0.0])
        hi = np.array([length, top])
    else:
        nby = bottom_count(width, s)
        bys = 0.5 * s + s * np.arange(nby)
        X, Y = np.meshgrid(bxs, bys, indexing="xy")  # index = ix + iy * nbx
        bottom = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
        b_origin = np.array([0.5 * s, 0.5 * s])
        b_count = np.array([nbx, nby], dtype=np.int64)
        lo = np.array([0.0, 0.0, 0.0])
        hi = np.array([length, width, top])
    if g.packing == "deposited":
        x = deposited_column(n, L, s, gate_x, bxs, g.seed)
    return Layout(
        x=x, v=np.zeros_like(x), walls=walls, gate_name="gate" if is_collapse else None,
        bottom=bottom, bottom_origin=b_origin, bottom_count=b_count, domain_lo=lo, domain_hi=hi,
        cell_volume=cell_volume, column_width=width, column_height=height, grid_top=grid_top(height, top, d),
    )  # fmt: skip


def deposited_column(per_layer: int, layers: int, s: float, width: float, floor_x: np.ndarray,
                     seed: int) -> np.ndarray:
    """The 2D column of ``packing = "deposited"``: grains of diameter s [m] deposited
    (assembly/packing.py) between x = 0 and ``width`` [m] on the bottom row's discs at
    floor_x [m], more than fill the lattice column of the same size, then levelled as a
    column is struck off in the laboratory: the grains whose centres lie above the
    lattice's top layer, layers (sqrt 3/2) s, are removed. About 0.85 of the lattice's
    grain count remains (random packing fraction ~0.78 against 0.907)."""
    from .packing import deposit

    top = layers * SQRT3_2 * s
    fill = int(1.25 * per_layer * layers) + 2 * per_layer
    x = deposit(fill, 0.0, width, s, floor_x[floor_x < width + s], np.random.default_rng(seed))
    return x[x[:, 1] <= top * (1 + 1e-12)]


def _cluster(scene, dim, d, s) -> Layout:
    """A free patch of grains, compressed by ``compression``, centred in a box of side
    ``domain_height`` (default 6 x its size) with no boundary."""
    g = scene.geometry
    n, L = g.per_layer, g.layers
    if dim == 1:
        x = np.arange(n, dtype=np.float64)[:, None] * s
        cell_volume = s
    elif dim == 2:
        x = hex_layers(n, L, s)
        cell_volume = SQRT3_2 * s * s
    else:
        x = bcc_layers(n, L, s)
        cell_volume = s**3 / math.sqrt(2.0)
    x = x * (1.0 - g.compression)
    centre = 0.5 * (x.min(axis=0) + x.max(axis=0))
    span = float((x.max(axis=0) - x.min(axis=0)).max()) + 2 * d
    half = 0.5 * g.domain_height if g.domain_height is not None else 3.0 * span
    if half < span:
        raise ValueError(f"geometry.domain_height: {2 * half} m is smaller than the cluster ({2 * span} m)")
    x = x - centre + half
    lo = np.zeros(dim)
    hi = np.full(dim, 2.0 * half)
    return Layout(
        x=x, v=np.zeros_like(x), domain_lo=lo, domain_hi=hi, cell_volume=cell_volume,
        column_width=span, column_height=span,
    )  # fmt: skip


def _block(scene, dim, d, s) -> Layout:
    """A block of grains in a box, launched at the right wall (impact case)."""
    lay = _column(scene.model_copy(update={"effects": [e for e in scene.effects if e != "gate"]}), dim, d, s)
    g = scene.geometry
    gap = g.wall_gap if g.wall_gap is not None else 2.0 * lay.column_width
    length = lay.column_width + gap
    if g.channel_length is not None:
        length = g.channel_length
    walls = [w for w in lay.walls if w[0] != "right"]
    if scene.mirror_walls is not None:
        walls.append(("right", 0, length))
    nbx = bottom_count(length, s)
    bxs = 0.5 * s + s * np.arange(nbx)
    if dim == 2:
        lay.bottom = np.stack([bxs, np.zeros(nbx)], axis=1)
        lay.bottom_count = np.array([nbx], dtype=np.int64)
    else:
        nby = int(lay.bottom_count[1])
        bys = 0.5 * s + s * np.arange(nby)
        X, Y = np.meshgrid(bxs, bys, indexing="xy")
        lay.bottom = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
        lay.bottom_count = np.array([nbx, nby], dtype=np.int64)
    lay.walls = walls
    lay.domain_hi = lay.domain_hi.copy()
    lay.domain_hi[0] = length
    return lay
