"""What a scene will cost before it is built: particles, steps and memory.

The service refuses a run at submission when its cost exceeds a limit
(docs/protocol.md, "Limits"), instead of failing it at build or holding a worker for
hours. Nothing here allocates the lattice: the sizes come from
:func:`~sph_service.assembly.geometry.check_geometry`, the same validation the build
runs first, so a scene whose cost can be computed also lays out.

- particles: grains + fixed bottom particles + ghost slots. The engine keeps one
  ghost slot per grain and mirror wall (``Simulation.bx``); they are particles the
  neighbour search and the boundary pass walk over.
- steps: the CFL bound (docs/model.md: dt = C_u d / (c_s + max |u|) <= C_u d / c_s), so
  ``end_time c_s / (C_u d)`` is the fewest steps the run can take.
- memory: the bytes of the arrays ``Simulation.__init__`` allocates (per grain, per
  boundary slot, per grid cell, the neighbour list), plus what the run holds besides
  them: the float32 frame copies queued for the recorders and the publisher, and the
  layout's temporaries at build (:data:`BUILD_BYTES_PER_GRAIN`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..engine import stepper as st
from ..engine.kernels import KERNELS, SUPPORT
from ..engine.neighbours import PAD
from ..engine.simulation import DEFAULT_SKIN, neighbour_capacity
from .builder import spec_for
from .geometry import check_geometry

#: bytes per grain the layout takes while it is built (hex_layers / bcc_layers build a
#: Python list of tuples: a tuple of D floats and its list slot, ~100 bytes in 2D)
BUILD_BYTES_PER_GRAIN = 160
#: the small arrays of every Simulation (parameters, clock, walls, accumulators) [bytes]
FIXED_BYTES = 4096
#: frames of one run that may be in memory at once: the publisher's queue (8 by
#: default), the recorders' queue and the one being encoded
FRAMES_IN_FLIGHT = 16


@dataclass(frozen=True)
class Cost:
    """A scene's cost. particles = grains + bottom + ghost_slots."""

    grains: int
    bottom: int
    ghost_slots: int
    particles: int
    steps: float  # fewest steps to end_time (the CFL bound)
    grid_cells: int
    memory_bytes: int

    def to_dict(self) -> dict:
        return asdict(self)


def estimate_cost(scene) -> Cost:
    """The cost of ``scene``. Raises ValueError (naming the field) for a geometry that
    cannot be laid out, as the build would."""
    plan = check_geometry(scene)
    spec = spec_for(scene)
    dim = scene.dimension
    spacing = scene.geometry.spacing * scene.material.grain_diameter
    n = plan.grains
    n_walls = len(plan.walls) if spec.walls else 0
    n_fixed = plan.bottom if spec.bottom else 0
    ghosts = n * n_walls
    slots = max(n_fixed + ghosts, 1)
    steps = scene.end_time * scene.material.sound_speed / (scene.integrator.courant * spacing)

    # the grid of Simulation.set_neighbour_skin (neighbours.Grid over the domain padded
    # by the list radius H + skin, cells of side (H + skin) / reach; vertically up to
    # the plan's grid_top, geometry.grid_top)
    h = scene.kernel.smoothing_scale * spacing
    H = SUPPORT[KERNELS[scene.kernel.kind]] * h + DEFAULT_SKIN * scene.material.grain_diameter
    reach = st.cell_reach(spec)
    cell = H / reach
    cells = 1
    tops = list(plan.domain_hi)
    if plan.grid_top > 0.0:
        tops[-1] = min(tops[-1], plan.grid_top)
    for lo, hi in zip(plan.domain_lo, tops):
        extent = (hi + H) - (lo - H)
        cells *= int(math.floor(extent / cell)) + 1 + 2 * PAD

    f = 4 if scene.integrator.precision == "float32" else 8
    i8 = 8
    vec = dim * f
    # per grain: x v a tmp_vec _xs _x_ref (always), a_diss _vs (dissipation), a_fric (friction),
    # a_bnd (walls or bottom), a_bexcess (bottom: the excess work's share), rho p _rs _irs _ps
    # (pressure), tmp_sca, cont_t (continuity)
    vectors = 6 + (1 if spec.dissipation else 0) + (1 if spec.friction else 0) \
        + (1 if (spec.walls or spec.bottom) else 0) + (1 if (spec.dissipation or spec.friction) else 0) \
        + (1 if spec.bottom else 0)
    scalars = 1 + (5 if spec.pressure else 0) + (1 if spec.pressure and scene.integrator.density == "continuity" else 0)
    ints = 6  # ids cell_of order tmp_id _pos_of _flag
    per_grain = vectors * vec + scalars * f + ints * i8
    if spec.pressure:
        cap = neighbour_capacity(dim, H, spacing, reach)
        per_grain += 2 * (cap * 4 + 4)  # the int32 list and the step's compact list within H, their counts
        if st.stores_pair_gradients(spec):
            per_grain += cap * 8
        if st.stores_pair_wc(spec):  # continuity: each pair's W_c
            per_grain += cap * 8
    per_slot = 2 * vec + 2 * f + 4 * i8  # bx bv brho bp bsrc bwall bcell_of border
    per_cell = 2 * i8  # cell_start, bcell_start
    frame = n * (2 * dim * 4 + 2 * 4 + 4)  # positions velocities (float32), density pressure, ids
    memory = (n * per_grain + slots * per_slot + (cells + 1) * per_cell + max(n_fixed, 1) * 5 * 8
              + FRAMES_IN_FLIGHT * frame + n * BUILD_BYTES_PER_GRAIN + FIXED_BYTES)
    return Cost(grains=n, bottom=n_fixed, ghost_slots=ghosts, particles=n + n_fixed + ghosts,
                steps=float(steps), grid_cells=int(cells), memory_bytes=int(memory))


def allocated_bytes(sim) -> int:
    """The bytes of every numpy array a Simulation holds (what :func:`estimate_cost`
    estimates, less the frames and the build's temporaries)."""
    seen, total = set(), 0
    for value in list(vars(sim).values()) + list(vars(sim.grid).values()):
        if isinstance(value, np.ndarray) and id(value) not in seen:
            seen.add(id(value))
            total += value.nbytes
    return total
