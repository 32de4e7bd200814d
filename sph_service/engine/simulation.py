"""The engine's Python face: state, stepping, energy and save/restore.

A :class:`Simulation` owns the grain arrays and the compiled time loop. It knows
nothing of files except its own ``.npz`` state; runs with observers live in
:mod:`sph_service.runner`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from . import stepper as st
from .effects.registry import ACC_SLOTS, BOOKINGS, EFFECTS, PARAM_SLOTS, all_fields, fields_for
from .contact import contact_spring_energy, inertia_of
from .eos import specific_internal_energy
from .neighbours import LS_BUILDS, LS_SKIN, LS_VALID, N_LSTATE, Grid
from .observer import Frame, Wall

#: 2: params[] and acc[] laid out by the effects registry (effects/registry.py);
#: 3: acc[] holds the moving walls' work and power (effects/mirror_walls.py);
#: 4: acc[] holds the bottom row's excess work (effects/bottom_particles.py);
#: 5: the neighbour list that lives across steps (LIST_STATE). A version-4 state loads
#: with a new list (results then differ by round-off from the run that wrote it)
#: 6: acc[] holds the pair form's and the gate removal's bookings (effects/pressure.py,
#: effects/gate.py): the slots after them moved
#: 7: acc[] holds the wall sites' bookings (effects/mirror_walls.py): the slots after them moved
STATE_VERSION = 7
#: the last version without the neighbour list: loaded with a list built anew
LIST_FREE_VERSION = 4
#: what a state file keeps of the neighbour list kept across steps (neighbours.py),
#: so that a restored run continues bit for bit: the list, the grains and walls at its
#: last rebuild, its ghosts' sources, the binning of the rebuild
LIST_STATE = ("_nbr", "_nbr_n", "_x_ref", "_wall_ref", "_lstate", "bsrc", "bwall", "order", "cell_start")

#: the neighbour list's default skin [grain diameters d] (engine/neighbours.py): the
#: fastest of 0 / 0.1 / 0.2 / 0.3 / 0.4 d on 1 and 2 threads for 10^4 grains of a
#: collapsing column, idle machine (benchmarks/results/skin_scan.json, README)
DEFAULT_SKIN = 0.2

SERIAL_BELOW = st.SERIAL_BELOW  # (contact scenes: stepper.serial_below)

#: initial contact-table slots per grain (effects/contact_history.py): a grain of equal discs touches at
#: most 6 others, of equal spheres 12, plus walls and bottom particles; a fuller row grows the table
CONTACT_SLOTS = {1: 4, 2: 10, 3: 20}


def neighbour_capacity(dim: int, support: float, d: float, reach: int = 1) -> int:
    """Initial slots per grain of the neighbour list (stepper.py, density pass): room
    for 1.75 times the mean number of candidates, the grains of a dense packing of
    spacing ``d`` [m] in the (2 reach + 1)^D cells of side H / reach (H = ``support``
    [m]) around a grain, in multiples of 4: 20 for the composite kernel in 2D (3^D
    cells, 10.4 candidates, 6-8 of them neighbours). A more crowded scene grows the list."""
    density = {1: 1.0, 2: 2.0 / np.sqrt(3.0), 3: np.sqrt(2.0)}[dim]  # grains per d^D
    count = 1.75 * density * ((2 * reach + 1) / reach * support / d) ** dim
    return int(4 * np.ceil(count / 4.0))


class DivergenceError(RuntimeError):
    """The run produced non-physical values; the message names step, time and grain."""

    def __init__(self, message, *, code, step, time, particle):
        super().__init__(message)
        self.code = code
        self.step = step
        self.time = time
        self.particle = particle


@dataclass
class Meta:
    """What the engine needs to know about a scene beyond the arrays (SI units)."""

    name: str
    dim: int
    grain_diameter: float  # d [m] (particle spacing of the lattice)
    gravity: np.ndarray  # g [m/s^2]
    wall_names: tuple[str, ...]
    gate_index: int  # -1: no gate
    pipeline: tuple[str, ...]
    column_width: float = 0.0  # [m]
    column_height: float = 0.0  # [m]
    grid_top: float = 0.0  # [m] the cell grid's vertical extent (assembly/geometry.grid_top; 0: the domain's top)
    extra: dict = field(default_factory=dict)


class Simulation:
    """Grains, boundaries and the compiled stepper of one scene."""

    def __init__(self, spec, params, meta, x, v, walls, bottom, b_origin, b_count, dom_lo, dom_hi, dtype,
                 parallel: bool | None = None, skin: float | None = None):
        """parallel: run the time loop on numba's threads when there are more than one
        (None: from stepper.serial_below(spec) grains on); otherwise, and always on a
        single numba thread, the serial twin runs (stepper.make_stepper).
        skin: the neighbour list's skin [m] (set_neighbour_skin; None: DEFAULT_SKIN d)."""
        self.spec = spec
        self.meta = meta
        self.params = np.ascontiguousarray(params, dtype=np.float64)
        self.dtype = np.dtype(dtype)
        n, dim = x.shape
        self.n = n
        self.dim = dim
        f = self.dtype
        self.x = np.ascontiguousarray(x, dtype=f)
        self.v = np.ascontiguousarray(v, dtype=f)
        self.a = np.zeros((n, dim), dtype=f)
        # the effects' fields (effects/registry.py): allocated for the effects the spec
        # compiles in, zero-length otherwise (the compiled signature stays fixed)
        self.named = tuple(e.name for e in EFFECTS.values() if getattr(spec, e.spec_flag))
        named_fields = fields_for(self.named)
        self.fields = {}
        for name, fd in all_fields().items():
            on = name in named_fields and (fd.when is None or fd.when(spec))
            sym = {"dim": dim, "rot": 3 if dim == 3 else 1, "slots": CONTACT_SLOTS[dim]}  # base.SHAPE_SYMBOLS
            shape = tuple((n if on else 0) if k == "n" else sym[k] if k in sym else int(k) for k in fd.shape)
            dt_ = {"float": f, "float64": np.float64, "int": np.int64}[fd.dtype]
            fill = params[PARAM_SLOTS[fd.fill]] if isinstance(fd.fill, str) else fd.fill
            self.fields[name] = np.full(shape, fill, dtype=dt_)
            setattr(self, name, self.fields[name])
        self.ids = np.arange(n, dtype=np.int64)
        self.walls = np.ascontiguousarray(walls, dtype=np.float64).reshape(-1, st.N_WALL_COLS)
        n_fixed = bottom.shape[0] if spec.bottom else 0
        cap = n_fixed + (n * self.walls.shape[0] if spec.walls else 0)
        self.n_fixed = n_fixed
        self.bx = np.zeros((max(cap, 1), dim), dtype=f)
        if n_fixed:
            self.bx[:n_fixed] = bottom
        self.bottom = np.asarray(bottom, dtype=np.float64).reshape(-1, dim)
        self.bv = np.zeros_like(self.bx)
        self.brho = np.full(self.bx.shape[0], params[st.P_RHO0], dtype=f)
        self.bp = np.zeros(self.bx.shape[0], dtype=f)
        self.bsrc = np.full(self.bx.shape[0], st.BOTTOM, dtype=np.int64)
        self.bwall = np.full(self.bx.shape[0], -1, dtype=np.int64)
        self.b_origin = np.asarray(b_origin, dtype=np.float64).reshape(-1)
        self.b_count = np.asarray(b_count, dtype=np.int64).reshape(-1)
        self.dom_lo = np.asarray(dom_lo, dtype=np.float64)
        self.dom_hi = np.asarray(dom_hi, dtype=np.float64)
        self.cell_of = np.zeros(n, dtype=np.int64)
        self.order = np.zeros(n, dtype=np.int64)
        self.bcell_of = np.zeros(self.bx.shape[0], dtype=np.int64)
        self.border = np.zeros(self.bx.shape[0], dtype=np.int64)
        self.tmp_sca = np.zeros(n, dtype=f)
        self.tmp_id = np.zeros(n, dtype=np.int64)
        self.bin_acc = np.zeros((max(n_fixed, 1), 5), dtype=np.float64)
        # the grains' x in cell order, for the neighbour loops (u, rho, 1/rho, P: the
        # effects' workspace fields _vs, _rs, _irs, _ps)
        self._xs = np.zeros((n, dim), dtype=f)
        self._pos_of = np.zeros(n, dtype=np.int64)
        self._flag = np.zeros(n, dtype=np.int64)  # per-grain divergence codes
        # the neighbour list (stepper.py; kept across steps within a skin, neighbours.py)
        # and the grains and walls at its last rebuild
        self._x_ref = np.zeros((n, dim), dtype=f)
        self._wall_ref = self.walls.copy()
        self._lstate = np.zeros(N_LSTATE, dtype=np.float64)
        self.set_neighbour_skin(DEFAULT_SKIN * float(params[st.P_D]) if skin is None else skin)
        self.clock = np.zeros(3, dtype=np.float64)  # t [s], step, forces initialised
        self.acc = np.zeros(st.N_ACC, dtype=np.float64)
        self.status = np.zeros(5, dtype=np.int64)  # code, step, grain, n_boundary, list size
        self.cstate = np.zeros(2, dtype=np.int64)  # contact table: overflow need, pass counter
        self.parallel = n >= st.serial_below(spec) if parallel is None else bool(parallel)
        self.energy0 = None
        perm_f, perm_i = self._permuted()
        self._tmp_f = np.zeros((n, max(a.shape[1] for a in perm_f)), dtype=f)
        self._tmp_i = np.zeros((n, max(a.shape[1] for a in perm_i)), dtype=np.int64)

    def set_neighbour_skin(self, skin: float) -> None:
        """The neighbour list's skin [m] (engine/neighbours.py): pairs within H + skin
        are listed and the list is kept until a grain moved more than skin / 2 (less
        twice a wall's move); 0 rebuilds it every step. Rebins the cell grid (cells of
        side (H + skin) / reach) and starts a new list; results change by round-off
        only (the order of the sums)."""
        skin = float(skin)
        if not (skin >= 0.0 and np.isfinite(skin)):
            raise ValueError(f"neighbour skin: must be a finite length >= 0 m, got {skin!r}")
        spec, n, dim = self.spec, self.n, self.dim
        H = float(self.params[st.P_SUPPORT])
        reach = st.cell_reach(spec)
        R = H + skin
        top = min(self.dom_hi[-1], self.meta.grid_top or np.inf)  # grains above share its top row
        self.grid = Grid(self.dom_lo - R, np.append(self.dom_hi[:-1], top) + R, R / reach, reach)
        self.cell_start = np.zeros(self.grid.n_cells + 1, dtype=np.int64)
        self.bcell_start = np.zeros(self.grid.n_cells + 1, dtype=np.int64)
        n_list = n if spec.pressure else 0
        self._nbr = np.zeros((n_list, neighbour_capacity(dim, R, float(self.params[st.P_D]), reach)), dtype=np.int32)
        self._nbr_n = np.zeros(n_list, dtype=np.int32)
        self._near_n = np.zeros(n_list, dtype=np.int32)
        self._pair_arrays()
        self._lstate[:] = 0.0
        self._lstate[LS_SKIN] = skin

    @property
    def neighbour_skin(self) -> float:
        """The neighbour list's skin [m]."""
        return float(self._lstate[LS_SKIN])

    @property
    def list_rebuilds(self) -> int:
        """How many times the neighbour list was built (a diagnostic)."""
        return int(self._lstate[LS_BUILDS])

    def _pair_arrays(self, width: int = 0):
        """The compact list of the pairs within H (pairs.pair_sums; per step, not state) and
        its pairs' (dW/dr)/r (wide kernels), W_c (continuity); ``width`` entries a row (the
        stepper widens them to the list's longest row, :meth:`_call` keeps that)."""
        shape = (self._nbr.shape[0], int(width))
        self._near = np.zeros(shape, dtype=np.int32)
        self._nbr_f = np.zeros(shape if st.stores_pair_gradients(self.spec) else (0, 0), dtype=np.float64)
        self._nbr_w = np.zeros(shape if st.stores_pair_wc(self.spec) else (0, 0), dtype=np.float64)

    def _permuted(self):
        """What travels with the grains into cell order: (n, k) views of x, u and the
        permute=True fields (any shape), floats and ints apart, and of ids and cell_of."""
        n = self.n
        fields = all_fields()
        perm = [self.x, self.v] + [getattr(self, k) for k in self.fields if fields[k].permute and self.fields[k].size]
        rows = lambda a: a.reshape(n, -1) if a.ndim != 1 else a.reshape(n, 1)  # noqa: E731
        floats = tuple(rows(a) for a in perm if a.dtype == self.dtype)
        ints = (rows(self.ids), rows(self.cell_of)) + tuple(rows(a) for a in perm if a.dtype == np.int64)
        if len(floats) + len(ints) != len(perm) + 2:
            raise ValueError("fields: a permuted field has neither the scene's precision nor int64")
        return floats, ints

    def _booked(self):
        """The force shares the kicks book (stepper.kick_component), padded to MAX_BOOKS."""
        books = tuple(getattr(self, name) for name, _ in st.booked_shares(self.spec))
        pad = books[0] if books else np.zeros((0, self.dim), dtype=self.dtype)
        return books + (pad,) * (st.MAX_BOOKS - len(books))

    # ------------------------------------------------------------------ stepping
    @property
    def time(self) -> float:
        return float(self.clock[0])

    @property
    def step(self) -> int:
        return int(self.clock[1])

    def _call(self, t_end: float, max_steps: int) -> int:
        g = self.grid
        advance = st.make_stepper(self.spec, self.parallel and numba.get_num_threads() > 1)
        step0 = self.step
        code = advance(
            st.Grains(self.x, self.v, self.a, self.ids, self.rho, self.p, self.cont_t, self.a_diss, self.a_fric,
                      self.a_bnd),
            st.Boundary(self.bx, self.bv, self.brho, self.bp, self.bsrc, self.bwall, self.n_fixed, self.b_origin,
                        self.b_count, self.bin_acc),
            st.Cells(g.origin, 1.0 / g.cell, g.shape, g.strides, g.offsets, self.cell_of, self.cell_start, self.order,
                     self.bcell_of, self.bcell_start, self.border),
            st.Work(self._xs, self._vs, self._rs, self._irs, self._ps, self._pos_of, self._flag, self.tmp_sca,
                    self.tmp_id, self._tmp_f, self._tmp_i),
            st.Lists(self._nbr, self._nbr_n, self._near, self._near_n, self._nbr_f, self._nbr_w, self._x_ref,
                     self._wall_ref, self._lstate),
            st.Control(self.walls, self.params, self.dom_lo, self.dom_hi, self.clock, self.acc, self.status),
            st.Permuted(*self._permuted()), self._booked(), float(t_end), int(max_steps),
            st.Contacts(self.omega, self.alpha, self.c_keys, self.c_count, self.c_spring, self.c_roll, self.c_stamp,
                        self.cstate),
        )  # fmt: skip
        if code == st.OK and self.cstate[0] > self.c_keys.shape[1]:
            self._grow_contacts()
            if self.time < t_end and self.step - step0 < max_steps:
                return self._call(t_end, max_steps - (self.step - step0))
        if self.status[4] > self._nbr.shape[1]:
            # some grain had more neighbours than the list holds: the stepper used a
            # bigger list for the rest of that call; keep that size from now on
            # (the list grown inside the call is gone: the next call rebuilds it)
            self._nbr = np.zeros((self._nbr.shape[0], int(self.status[4])), dtype=np.int32)
            self._pair_arrays()
            self._lstate[LS_VALID] = 0.0
        elif self._nbr_n.size and self._nbr_n.max() > self._near.shape[1]:  # (pairs.compact_arrays)
            self._pair_arrays(min(int(self._nbr_n.max()) * 3 // 2, self._nbr.shape[1]))
        return code

    def _grow_contacts(self):
        """A contact row overflowed (cstate[0]: the size it needed): the table grows to
        1.5 x that, its contents kept (the overflowing contacts were new: zero springs)."""
        k_old = self.c_keys.shape[1]
        k_new = max(int(self.cstate[0]) + int(self.cstate[0]) // 2, k_old + 1)
        for name in ("c_keys", "c_spring", "c_roll", "c_stamp"):
            old = self.fields[name]
            new = np.full((old.shape[0], k_new) + old.shape[2:], -1 if name == "c_stamp" else 0, dtype=old.dtype)
            new[:, :k_old] = old
            self.fields[name] = new
            setattr(self, name, new)
        self.cstate[0] = 0
        width = max(a.shape[1] for a in self._permuted()[0])
        if width > self._tmp_f.shape[1]:
            self._tmp_f = np.zeros((self.n, width), dtype=self.dtype)
        width = max(a.shape[1] for a in self._permuted()[1])
        if width > self._tmp_i.shape[1]:
            self._tmp_i = np.zeros((self.n, width), dtype=np.int64)

    def initialise(self):
        """Evaluate densities, pressures and forces at the current positions."""
        if self.clock[2] == 0.0:
            self._check(self._call(self.time, 0))
            if self.energy0 is None:
                self.energy0 = self.energy()

    def refresh_forces(self):
        """Re-evaluate densities, pressures and forces at the current state.

        For an input that changed between two ``advance_to`` calls (gravity, gate, wall
        velocity): without it the first half-kick of the next step would still use the
        accelerations computed with the old input. Raises DivergenceError."""
        self.clock[2] = 0.0
        self.initialise()

    def advance_to(self, t_end: float, max_steps: int = 2**62) -> None:
        """Advance until simulated time ``t_end`` [s] (the last step is shortened to land
        on it exactly) or ``max_steps`` steps. Raises DivergenceError."""
        self.initialise()
        self._check(self._call(t_end, max_steps))

    def _check(self, code: int):
        if code == st.OK:
            return
        step, pid = int(self.status[1]), int(self.status[2])
        raise DivergenceError(
            f"diverged at step {step}, t = {self.time:.6g} s, grain {pid}: {st.STATUS_TEXT.get(code, code)}",
            code=code, step=step, time=self.time, particle=pid,
        )  # fmt: skip

    # ------------------------------------------------------------------ inputs
    def wall_index(self, name: str) -> int:
        return self.meta.wall_names.index(name)

    def set_wall_velocity(self, name: str, velocity: float):
        """Velocity of a wall along its normal axis [m/s] (a piston)."""
        self.walls[self.wall_index(name), st.W_VEL] = velocity

    def set_gravity(self, g):
        g = np.asarray(g, dtype=np.float64)
        self.params[st.P_G0 : st.P_G0 + self.dim] = g
        self.meta.gravity = g.copy()

    def open_gate(self, at_time: float | None = None, lift_speed: float | None = None):
        """Open the gate at ``at_time`` [s] (default now), removed or lifted."""
        if self.meta.gate_index < 0:
            raise ValueError("this scene has no gate")
        self.params[st.P_GATE_T0] = self.time if at_time is None else at_time
        if lift_speed is not None:
            self.params[st.P_GATE_SPEED] = lift_speed

    def set_gate_lift(self, height: float):
        """Lower edge of the gate [m] above its closed position; >= domain top removes it."""
        g = self.meta.gate_index
        if g < 0:
            raise ValueError("this scene has no gate")
        self.params[st.P_GATE_T0] = 1e300  # manual control: no timed opening
        if height >= self.dom_hi[-1]:
            self.walls[g, st.W_ACTIVE] = 0.0
        else:
            self.walls[g, st.W_ACTIVE] = 1.0
            self.walls[g, st.W_YLOW] = self.params[st.P_GATE_Y0] + height

    @property
    def gate_open(self) -> bool:
        g = self.meta.gate_index
        if g < 0:
            return False
        return self.walls[g, st.W_ACTIVE] == 0.0 or self.walls[g, st.W_YLOW] > self.params[st.P_GATE_Y0]

    # ------------------------------------------------------------------ diagnostics
    def energy(self) -> dict:
        """Energy budget [J] (2D: J per metre of thickness).

        kinetic + potential + internal (sum m e(rho), e from the EOS) is the mechanical
        energy E. ``work_dissipation`` and ``work_friction`` are the work done by those
        forces since the start (<= 0), ``removed_relaxation`` the kinetic energy that
        relaxation took out (>= 0). ``unaccounted`` = E - E0 - W_dissipation - W_friction
        + removed_relaxation: what the discretisation itself created (> 0) or lost
        (< 0). It stays near zero for a conservative scheme; the paper's composite
        derivative makes it grow (docs/model.md, finding 2), and so does the bottom row,
        whose extrapolated pressure is not derived from a potential.
        ``work_walls`` (effect mirror_walls) is the work of moving walls on the grains and
        ``work_wall_correction`` that of the wall correction's share of the force (effect
        wall_correction); both enter ``unaccounted`` as work (``power_walls`` [W] does not).
        ``work_boundary`` (diagnostic only) is the work of the ghost and bottom-particle
        pressure forces; most of it is paid back by the internal energy the same
        contacts store, so it is not part of the budget.
        """
        m = float(self.params[st.P_MASS])
        v = self.v.astype(np.float64)
        x = self.x.astype(np.float64)
        ke = 0.5 * m * float((v * v).sum())
        if self.spec.rotation:  # I |omega|^2 / 2 (effect rotation)
            ke += 0.5 * inertia_of(m, float(self.params[st.P_D]), self.dim) * float((self.omega.astype(np.float64) ** 2).sum())
        g = np.asarray(self.meta.gravity, dtype=np.float64) if self.spec.gravity else np.zeros(self.dim)
        pe = -m * float((x @ g).sum())
        if self.spec.pressure:
            e = specific_internal_energy(self.rho, self.params[st.P_RHO0], self.params[st.P_C], self.params[st.P_GAMMA])
            ie = m * float(e.sum())
        else:
            ie = 0.0
        es = contact_spring_energy(self) if self.c_keys.size else 0.0  # a potential term (contact springs)
        out = {
            "kinetic": ke,
            "potential": pe,
            "internal": ie,
            "total": ke + pe + ie + es,
        }
        if self.c_keys.size:
            out["contact_spring"] = es
        for key, slot in ACC_SLOTS.items():
            out[key] = float(self.acc[slot])
        if self.energy0 is not None:
            # the effects' bookings in acc[] order: the work of a force enters with its
            # sign, energy removed (relaxation) with the opposite, diagnostics not at all
            u = out["total"] - self.energy0["total"]
            for key, b in BOOKINGS.items():
                if b.sign:
                    u = u - b.sign * out[key]
            out["unaccounted"] = u
        return out

    def current_walls(self) -> tuple[Wall, ...]:
        out = []
        top = float(self.dom_hi[-1])
        for i, name in enumerate(self.meta.wall_names):
            w = self.walls[i]
            if w[st.W_ACTIVE] == 0.0:
                continue
            side = 1 if w[st.W_POS] <= 0.5 * (self.dom_lo[int(w[0])] + self.dom_hi[int(w[0])]) else -1
            out.append(Wall(int(w[0]), float(w[st.W_POS]), side, float(max(w[st.W_YLOW], self.dom_lo[-1])), top, name))
        return tuple(out)

    def sorted_view(self):
        """(order) that puts grains in id order."""
        return np.argsort(self.ids, kind="stable")

    def frame(self, scalars=None) -> Frame:
        o = self.sorted_view()
        f4 = np.float32
        n = self.n
        rho = self.rho[o].astype(f4) if self.spec.pressure else np.full(n, self.params[st.P_RHO0], f4)
        p = self.p[o].astype(f4) if self.spec.pressure else np.zeros(n, f4)
        return Frame(
            time=self.time, step=self.step, positions=self.x[o].astype(f4), velocities=self.v[o].astype(f4),
            density=rho, pressure=p, ids=self.ids[o].astype(np.int32), scalars=dict(scalars or {}),
            walls=self.current_walls(),
        )  # fmt: skip

    # ------------------------------------------------------------------ state
    #: brho (the bottom particles' densities weigh the next step's pair increments) and
    #: cont_t are state of density by continuity; summation recomputes brho every step
    _STATE_ARRAYS = ("x", "v", "a", "ids", "walls", "params", "clock", "acc", "brho") + tuple(
        k for k, fd in all_fields().items() if fd.state)

    def save(self, path) -> None:
        """Write the whole engine state to ``path`` (.npz). Restoring it into a
        Simulation built from the same scene continues bit-for-bit identically."""
        arrays = {k: getattr(self, k) for k in self._STATE_ARRAYS + LIST_STATE}
        e0 = self.energy0 or {}
        np.savez(
            path, version=np.array(STATE_VERSION), energy0=np.array([e0.get("total", np.nan)]),
            energy0_keys=np.array(list(e0.keys())), energy0_vals=np.array(list(e0.values()), dtype=np.float64),
            **arrays,
        )  # fmt: skip

    def restore(self, path) -> None:
        with np.load(path) as z:
            version = int(z["version"])
            if version not in (LIST_FREE_VERSION, STATE_VERSION):
                raise ValueError(f"state file version {version}, expected {STATE_VERSION} (or {LIST_FREE_VERSION})")
            if version == LIST_FREE_VERSION:
                self.set_neighbour_skin(self.neighbour_skin)  # a new list, built at the next step
            else:
                self._restore_list(z)
            for k in self._STATE_ARRAYS:
                cur = getattr(self, k)
                if k not in z.files and (cur.size == 0 or (k == "brho" and not self.cont_t.size)):
                    continue  # a state written before the field existed, for a scene without it
                new = z[k]
                if k in ("c_keys", "c_spring", "c_roll", "c_stamp") and new.shape[:1] + new.shape[2:] == (
                        cur.shape[:1] + cur.shape[2:]) and new.shape[1] != cur.shape[1]:
                    cur = np.zeros(new.shape, dtype=cur.dtype)  # a contact table grown in the saved run
                    self.fields[k] = cur
                    setattr(self, k, cur)
                if new.shape != cur.shape or new.dtype != cur.dtype:
                    raise ValueError(f"state file: {k} has shape {new.shape} {new.dtype}, scene needs {cur.shape} {cur.dtype}")
                cur[...] = new
            keys = [str(s) for s in z["energy0_keys"]]
            self.energy0 = dict(zip(keys, (float(v) for v in z["energy0_vals"]))) if keys else None

    def _restore_list(self, z) -> None:
        """The neighbour list's part of a state file (LIST_STATE), with its skin."""
        if float(z["_lstate"][LS_SKIN]) != self.neighbour_skin:
            self.set_neighbour_skin(float(z["_lstate"][LS_SKIN]))
        if z["_nbr"].shape[0] == self._nbr.shape[0] and z["_nbr"].shape[1] != self._nbr.shape[1]:
            self._nbr = np.zeros(z["_nbr"].shape, dtype=np.int32)  # a list grown in the saved run
            self._pair_arrays()
        for k in LIST_STATE:
            cur, new = getattr(self, k), z[k]
            if new.shape != cur.shape or new.dtype != cur.dtype:
                raise ValueError(f"state file: {k} has shape {new.shape} {new.dtype}, scene needs {cur.shape} {cur.dtype}")
            cur[...] = new
