"""Cost of each pass of the compiled time loop, per particle-step (benchmarks/engine.py --passes).

The production loop (engine/stepper.py) has no timers. Here the step is taken apart: the
same step, pass after pass, in the stepper's order, on the simulation's own arrays, each
pass a compiled driver (_pass_drivers.make_drivers) that calls the very functions the stepper calls with its
structural constants (stepper.pass_structure, integrate.kick_structure: closure
constants, literal in the drivers as in the time loop), and timed where it runs. So one
composed step (:class:`PassStep`) gives the same state as one step of the time loop, bit
for bit (tests/test_benchmarks_passes.py), and the passes are timed in the caches that
the step before them left, once per step, at the rebuild rate the step itself has.

Why not each pass alone. Timed in a loop of its own (repeated calls on a copy of the
state: this module until it was mended), the density pass of the 10^4-grain tank at skin
0.2 d read 56-85 ns per grain where the stepper spends 31-35 (the step with the pass
removed, the same arrays; thread CPU time, load 2-3), and the passes summed to 1.27-1.33
steps: a pass's cost depends on what ran before it (the stepper with the density pass
run twice per step took 86 ns per grain more than with it once, while the one pass adds
31-35 to the step without it), so a pass repeated on its own measures another regime
than the step's. The mended split, 10^4-grain tank, 1 thread, ``--clock cpu``, load
4.4-5.3: sum / step 1.04 / 1.06 at skin 0 (serial twin / parallel compilation), 0.99 /
1.08 at skin 0.2 d, the density pass 25 ns per grain there (provisional).

Passes (the keys of ``ns_per_particle_step``):

* each step: ``kick_drift`` (the walls' and gate's move, integrate.kick_drift with its
  bookings, the rebuild test), ``cell_copy`` (x, u into cell order, at skin 0 only: with a skin
  the grains are in cell order; at a rebuild the walls' bits), ``density`` (pairs.pair_sums: the sum (10) or, with continuity, the pair W_c and
  the compact list), ``continuity`` (its density pass; the next step's old sum T is summed in the
  force pass), ``forces`` (the force loop of the
  stepper: forces.grain_forces, the stores, body forces, divergence checks),
  ``boundary`` (ghosts follow their grains, the bottom row's fit, the ghosts' densities,
  the walls' power, the bottom row's and the pair form's excess shares, the gate's
  energy), ``kick2`` (integrate.kick_relax, relaxation, max |u|);
* at list rebuilds, as they happen in the timed steps: ``binning`` (cell indices,
  counting sort), ``permute`` (every permuted field into cell order; skin 0: every
  ``reorder_interval`` steps), ``ghosts_made`` (ghosts of the grains near a wall, the
  boundary cell list), ``list_build`` (pairs.list_neighbours, mark_rebuilt).

The drivers are compiled for numba's threads where the stepper runs its parallel
compilation (``sim.parallel`` and more than one thread), as serial loops otherwise, and
run at the thread count that is set. ``passes_sum_over_step`` is the sum of the passes of
the composed steps over the time loop's own step (timed in the same round, best round of
``repeats``); what it holds beyond 1 is the composed step's own cost: one Python call per
pass (``call_overhead``: ns per particle-step of as many calls of an empty compiled
function with the same arguments, included in the passes, not subtracted). Cycles are ns
times the CPU clock read from /proc/cpuinfo (``cpu_mhz``; on a VM the nominal one).
Contact effects and rotation are not taken apart (their pass: engine/contact.py).
"""

from __future__ import annotations

import math
import time

from numba import njit

from sph_service.engine import stepper as st
from sph_service.engine.hooks import pair_constants
from sph_service.engine.integrate import max_speed2
from sph_service.engine.kernels import SUPPORT_TOL
from sph_service.engine.neighbours import LS_NB, LS_SKIN
from sph_service.engine.pairs import compact_arrays, most_listed

from _pass_drivers import make_drivers  # (benchmarks/ on sys.path, as for this module)

#: tolerated |sum of the passes / step - 1| before the output flags the figures
SUM_TOLERANCE = 0.1

#: the passes, in the order of the step (at rebuilds only: binning .. list_build)
PASSES = ("kick_drift", "binning", "permute", "cell_copy", "ghosts_made", "list_build", "density", "continuity",
          "forces", "boundary", "kick2")  # fmt: skip
AT_REBUILD = ("binning", "permute", "ghosts_made", "list_build")


@njit(nogil=True)
def _empty(*args):
    return 0


class PassStep:
    """Steps of the time loop taken apart into its passes (module docstring), on the
    simulation's own arrays: :meth:`steps` advances ``sim`` as ``sim.advance_to`` does
    (bit for bit), timing each pass where it runs."""

    def __init__(self, sim, parallel: bool):
        if sim.clock[2] == 0.0:
            raise ValueError("PassStep: the simulation must be initialised (sim.initialise())")
        self.sim, self.parallel = sim, bool(parallel)
        self.D = make_drivers(sim.spec, self.parallel)
        spec, p = sim.spec, sim.params
        self.h, self.H, self.d, self.m, self.c = (float(p[k]) for k in (st.P_H, st.P_SUPPORT, st.P_D, st.P_MASS, st.P_C))
        self.rho0, self.gamma, self.c2 = float(p[st.P_RHO0]), float(p[st.P_GAMMA]), self.c * self.c
        self.cscale = self.D["cscale"](self.m, self.h, sim.dim)  # continuity's m / h^D (as the stepper's)
        self.consts, self.pconsts, self.inv_hd, self.H2 = self.D["consts"](p)
        self.pair_c = pair_constants(spec, p)  # the pair terms' constants (engine/hooks.py)
        self.cont = st.stores_pair_wc(spec)
        self.pair_values = st.pass_structure(spec)[1][3:]  # (PAIR_F, CONT): which compact arrays are kept
        self.calls = {k: 0 for k in PASSES}

    def steps(self, k: int, timed: dict | None = None, clock=time.perf_counter) -> None:
        """k steps (``timed``: seconds of each pass added to it, read from ``clock``, and
        the rebuilds)."""
        sim, D = self.sim, self.D
        p, n = sim.params, sim.n
        g = sim.grid
        origin, inv_cell, shape, strides, offsets = g.origin, 1.0 / g.cell, g.shape, g.strides, g.offsets
        skin = float(sim._lstate[LS_SKIN])
        R2 = (self.H + skin) ** 2 * (1.0 + 2.0 * SUPPORT_TOL)
        far = sim.dom_lo.min() - 4.0 * (self.H + skin)
        books = sim._booked()
        perm_f, perm_i = sim._permuted()
        frozen = p[st.P_FROZEN_DENSITY] != 0.0
        summed = not frozen and not self.cont
        m, h, H, c2, rho0, gamma = self.m, self.h, self.H, self.c2, self.rho0, self.gamma
        vmax2 = max_speed2(sim.v, n)
        # with a skin the grains are in cell order: the stepper's xs, vs are x, u (stepper.py)
        xs, vs = (sim.x, sim.v) if skin > 0.0 else (sim._xs, sim._vs)
        rs, ps = (sim.rho, sim.p) if skin > 0.0 else (sim._rs, sim._ps)
        for _ in range(k):
            t0 = clock()
            dt = float(p[st.P_CU] * self.d / (self.c + math.sqrt(vmax2)))
            t = sim.clock[0]
            step = int(sim.clock[1])
            n_bad, rebuild = D["kick_drift"](n, sim.x, sim.v, sim.a, books, dt, m, sim.walls, sim.dom_lo, sim.dom_hi,
                                             sim._x_ref, sim._flag, sim.acc, p, t + dt, sim._wall_ref, sim._lstate)  # fmt: skip
            t = t + dt
            if n_bad:
                raise RuntimeError("PassStep: a grain diverged (run the time loop for the diagnosis)")
            marks = [("kick_drift", t0, clock())]
            if rebuild:
                D["bin"](n, sim.x, origin, inv_cell, shape, strides, sim.cell_of, sim.cell_start, sim.order)
                marks.append(("binning", marks[-1][2], clock()))
                if step % sim.spec.reorder_interval == 0 or skin > 0.0:
                    D["permute"](n, perm_f, perm_i, sim._tmp_f, sim._tmp_i, sim.order)
                    marks.append(("permute", marks[-1][2], clock()))
            D["cell_copy"](n, sim.order, sim.x, sim.v, xs, vs, sim._pos_of, rebuild, sim.tmp_id, sim.walls,
                           H + skin, skin)  # fmt: skip
            marks.append(("cell_copy", marks[-1][2], clock()))
            n_fixed = sim.n_fixed
            if rebuild:
                n_b = D["ghosts_made"](n, sim.x, sim.v, sim.walls, sim.tmp_id, n_fixed, sim.bx, sim.bv, sim.bsrc,
                                       sim.bwall, origin, inv_cell, shape, strides, sim.bcell_of, sim.bcell_start,
                                       sim.border)  # fmt: skip
                marks.append(("ghosts_made", marks[-1][2], clock()))
            else:
                n_b = int(sim._lstate[LS_NB])
            if sim.spec.pressure and rebuild:
                most = D["list"](n, sim.order, sim.cell_of, xs, sim.bx, offsets, sim.cell_start, sim.bcell_start,
                                 sim.border, R2, sim._nbr, sim._nbr_n, sim._lstate, sim.x, sim._x_ref, sim.walls,
                                 sim._wall_ref, n_b)  # fmt: skip
                if most > sim._nbr.shape[1]:
                    raise RuntimeError("PassStep: the neighbour list overflowed (let the time loop grow it first)")
                # the compact arrays as wide as the list's longest row (as the stepper's)
                sim._near, sim._nbr_f, sim._nbr_w = compact_arrays(sim._near, sim._nbr_f, sim._nbr_w, n,
                                                                   most_listed(sim._nbr_n), sim._nbr.shape[1],
                                                                   *self.pair_values)  # fmt: skip
                marks.append(("list_build", marks[-1][2], clock()))
            D["update_ghosts"](sim.x, sim.v, sim.walls, H, n_fixed, n_b, sim.bx, sim.bv, sim.bsrc, sim.bwall, far)
            marks.append(("boundary", marks[-1][2], clock()))
            if sim.spec.pressure:
                advance = self.cont and not frozen
                if advance:
                    D["cont_start"](n, sim.rho, sim.tmp_sca, sim.order, sim.brho, sim.bsrc, n_fixed, n_b)
                    marks.append(("continuity", marks[-1][2], clock()))
                D["density"](n, sim.order, xs, sim.bx, sim._nbr, sim._nbr_n, sim._near, sim._near_n, sim._nbr_f,
                             sim._nbr_w, summed, self.pconsts, m, self.inv_hd, rho0, c2, gamma, advance, self.cscale,
                             sim.cont_t, sim.tmp_sca, sim.brho, sim.rho, sim.p, rs, sim._irs, ps)  # fmt: skip
                marks.append(("density", marks[-1][2], clock()))
                D["after_density"](sim.x, sim.p, sim.rho, sim.order, sim.cell_start, origin, inv_cell, shape, strides,
                                   sim.b_origin, sim.b_count, self.d, p, sim.bin_acc, sim.bp, sim.brho, sim.bsrc,
                                   n_fixed, n_b, rho0, c2, gamma, skin)  # fmt: skip
                marks.append(("boundary", marks[-1][2], clock()))
            n_bad = D["forces"](n, sim.x, sim.v, sim.rho, sim.p, sim.ids, xs, vs, rs, sim._irs, ps,
                                sim.bx, sim.bv, sim.brho, sim.bp, sim.bsrc, sim.bwall, sim.walls, sim.order,
                                sim.dom_lo, sim.dom_hi, sim._near, sim._near_n, sim._nbr_f, sim._nbr_w, sim.cont_t,
                                self.cscale, self.consts, sim.a,
                                sim.a_fric, sim.a_diss, sim.a_bnd, books, p, n_fixed, H, sim._flag,
                                p[st.P_RHO_MAX], self.pair_c)  # fmt: skip
            marks.append(("forces", marks[-1][2], clock()))
            D["after_forces"](self.consts, sim.acc, dt, n, sim.x, sim.rho, sim.p, xs, rs, sim._irs, ps,
                              sim.bx, sim.brho, sim.bp, sim.bwall, sim.walls, sim._near, sim._near_n, sim._nbr_f,
                              n_fixed, H, books, p, t, rho0, c2, gamma, self.H2, self.inv_hd)  # fmt: skip
            marks.append(("boundary", marks[-1][2], clock()))
            if n_bad:
                raise RuntimeError("PassStep: a force diverged (run the time loop for the diagnosis)")
            vmax2 = D["kick2"](n, sim.v, sim.a, books, dt, m, t, p, sim.acc)
            marks.append(("kick2", marks[-1][2], clock()))
            sim.clock[0] = t
            sim.clock[1] = step + 1
            sim.status[3] = n_b
            if timed is not None:
                for name, a, b in marks:
                    timed[name] = timed.get(name, 0.0) + (b - a)
                    self.calls[name] += 1
                timed["rebuilds"] = timed.get("rebuilds", 0) + int(rebuild)

    def call_overhead_s(self) -> float:
        """Seconds of one Python call of an empty compiled function with the force
        driver's arguments (the longest list): what each timed pass holds beyond its work."""
        sim = self.sim
        args = (sim.n, sim.x, sim.v, sim.rho, sim.p, sim.ids, sim._xs, sim._vs, sim._rs, sim._irs, sim._ps, sim.bx,
                sim.bv, sim.brho, sim.bp, sim.bsrc, sim.bwall, sim.walls, sim.order, sim.dom_lo, sim.dom_hi, sim._near,
                sim._near_n, sim._nbr_f, self.consts, sim.a, sim.a_fric, sim.a_diss, sim.a_bnd, sim._booked())  # fmt: skip
        _empty(*args)
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(200):
                _empty(*args)
            best = min(best, (time.perf_counter() - t0) / 200)
        return best


def cpu_mhz() -> float | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("cpu mhz"):
                    return float(line.split(":")[1])
    except (OSError, ValueError):
        pass
    return None


#: the clocks pass_costs reads: wall time, or this process's CPU time (all its threads;
#: on a shared machine the time the process was not running is left out)
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def pass_costs(sim, steps: int, repeats: int = 3, parallel: bool | None = None, clock: str = "wall") -> dict:
    """ns and cycles per particle-step of each pass at ``sim``'s state (initialised).
    Each round runs ``steps`` composed steps (:class:`PassStep`, each pass timed) and
    then ``steps`` steps of the time loop, so that both see the same load on a shared
    machine; the round with the fastest composed steps gives the passes, the fastest
    time loop the step.

    parallel: which compilation of the passes and of the time loop to time (None: the
    one the simulation runs, ``sim.parallel`` and more than one thread; True on one
    thread: the parallel compilation's cost against the serial twin's). clock: "wall"
    or "cpu" (CLOCKS; "cpu" on a loaded machine, for one thread: the figures leave out
    the time the process waited for a core, not the caches the others share)."""
    import numba

    tick = CLOCKS[clock]
    auto = bool(sim.parallel and numba.get_num_threads() > 1)
    parallel = auto if parallel is None else bool(parallel)
    ps = PassStep(sim, parallel)
    n = sim.n

    def stepping():
        if parallel == auto:
            sim.advance_to(1e3, max_steps=steps)
            return
        make = st.make_stepper  # the simulation looks the stepper up here at each call
        st.make_stepper = lambda spec, _parallel=True: make(spec, parallel)
        try:
            sim.advance_to(1e3, max_steps=steps)
        finally:
            st.make_stepper = make

    ps.steps(2)  # compile the drivers, touch the memory
    stepping()  # (the time loop's compilation: compiled or loaded before the timing)
    best_pass, best_step, builds_step = None, math.inf, 0
    for _ in range(repeats):
        timed: dict = {}
        ps.steps(steps, timed, tick)
        if best_pass is None or sum(v for k, v in timed.items() if k != "rebuilds") < best_pass[0]:
            best_pass = (sum(v for k, v in timed.items() if k != "rebuilds"), timed)
        b0 = sim.list_rebuilds
        t0 = tick()
        stepping()
        wall = tick() - t0
        if wall < best_step:
            best_step, builds_step = wall, sim.list_rebuilds - b0
    total_s, timed = best_pass
    scale = 1e9 / (n * steps)
    ns = {k: timed.get(k, 0.0) * scale for k in PASSES if k in timed}
    step_ns = best_step * scale
    total = sum(ns.values())
    overhead = ps.call_overhead_s()
    n_calls = sum(ps.calls.values()) / (repeats * steps)  # pass calls per step
    out = {"clock": clock, "n": n, "n_boundary": int(sim.status[3]), "skin_m": sim.neighbour_skin, "parallel_compilation": parallel,
           "threads": numba.get_num_threads(), "rebuilds_per_step": timed.get("rebuilds", 0) / steps,
           "rebuilds_per_step_time_loop": builds_step / steps, "step_ns": step_ns, "steps_per_round": steps,
           "ns_per_particle_step": ns, "passes_sum_ns": total, "passes_sum_over_step": total / step_ns,
           "passes_sum_within_tolerance": abs(total / step_ns - 1.0) <= SUM_TOLERANCE,
           "calls_per_step": n_calls, "call_overhead_ns_per_particle_step": n_calls * overhead * 1e9 / n}  # fmt: skip
    rebuilt = timed.get("rebuilds", 0)
    if rebuilt:
        out["ns_per_rebuild_per_grain"] = {k: timed[k] * 1e9 / (n * rebuilt) for k in AT_REBUILD if k in timed}
    mhz = cpu_mhz()
    out["cpu_mhz"] = mhz
    if mhz:
        out["cycles_per_particle_step"] = {k: v * mhz * 1e-3 for k, v in ns.items()}
        out["cycles_per_particle_step_total"] = step_ns * mhz * 1e-3
    return out
