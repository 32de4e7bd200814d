"""The compiled time loop: neighbours, effects and the kick-drift-kick integrator.

:func:`make_stepper` returns one numba function, specialised on the *structure* of a
scene (dimension, kernel, derivative, which effects run). Structural switches are
closure constants, so a disabled effect's code is not in the compiled function at
all; numeric parameters travel in the ``params`` array, so changing c_s or mu does
not recompile. One call advances many steps (until ``t_end`` or ``max_steps``), which
is what makes small scenes fast: no Python round trip per step.

The effects' terms (engine/effects/, one module each; how to add one: its package
docstring) are written into the time loop at their hooks by engine/hooks.py: each
``<hook>_terms(...)`` statement below is a marker that :func:`make_stepper` replaces by
the calls of the scene's terms, with the loop's own arrays (no argument copies).

Per step (docs/model.md "Time integration"), with dt = C_u d / (c_s + max|u|):

    u <- u + a dt/2             (kick; the work of each booked force share is booked)
    x <- x + u dt               (drift; wall-crossing and domain checks)
    walls and gate move         (mirror ghosts follow their grains and walls)
    neighbour list              rebuilt only when a grain moved more than skin / 2 since
                                its last rebuild (engine/neighbours.py; skin 0: every step)
    rho_i = sum_j m W_ij        (10), ghosts and bottom particles included, over the list;
                                the same pass lists the pairs within H apart (pairs.pair_sums:
                                the later passes loop over those only); or, with
                                density "continuity", each pair's increment integrated
                                exactly over the step (docs/model.md 5, engine/continuity.py)
    P_i = EOS(rho_i)            (5); bottom P extrapolated from the grains above
    a_i = -sum_j m [(P_i+P_j)/(rho_i rho_j) + Pi_ij] grad_i W_ij + g    (11)
    a_i += friction_i, contacts (effects/friction.py; engine/contact.py); u <- u + a dt/2 (kick)
    u <- u exp(-dt/tau)         (relaxation, only while it is on)

Interaction loops are gather-only (particle i writes only its own entries), so the
``prange`` loops need no atomics; every pass has a plain reference in
:mod:`sph_service.testing.reference`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from .jit import njit, prange

from .contact import contact_structure
from .continuity import CONTINUITY, continuity_start, continuity_start_serial
from .effects.friction import FRICTION_STIFF_GUARD  # noqa: F401 (stepper.FRICTION_STIFF_GUARD: testing.reference)
from .effects.mirror_walls import BOTTOM, N_WALL_COLS, W_ACTIVE, W_AXIS, W_POS, W_VEL, W_YLOW  # noqa: F401
from .effects.mirror_walls import WALL_ROUND_OFF, append_ghosts, update_ghosts, wall_bits, walls_moved
from .effects.registry import body_switches, body_terms
from .effects.relaxation import relaxation_factor
from .forces import grain_forces
from .hooks import STAMP as HOOK_STAMP, compose, file_lines, pair_forces, pair_structure
from .integrate import book, first_bad, kick_drift, kick_relax, kick_structure, max_speed2, stop, store
from .kernels import SUPPORT_TOL, kernel_f_q2
from .layout import *  # noqa: F401,F403 (P_*, ACC_*, status codes, StepperSpec: importable from here)
from .neighbours import LS_NB, LS_SKIN, build_cell_list, cell_index, mark_rebuilt, max_displacement2, needs_rebuild
from .neighbours import permute_rows, permute_rows_serial, sort_into_cells
from .pairs import compact_arrays, list_neighbours, most_listed, pair_sums, pair_sums_serial
from .twins import renamed_serial


def pass_structure(spec: StepperSpec):
    """The structural constants of the pair passes (closure constants of the time loop,
    and of benchmarks/_passes.py's drivers): (LSTRUCT for pairs.list_neighbours, PSTRUCT
    for pairs.pair_sums, STRUCT for forces.grain_forces, W0 = sigma_D f(0), the self term
    of (10))."""
    dim = spec.dim
    boundary = spec.walls or spec.bottom
    # the force pass reads velocities (a pair term uses one, or the contact pass runs);
    # it computes u_ij . x_ij and 1/(rho_bar (r^2 + eps h^2)) where a pair term uses them
    pair_vel, vdx = pair_structure(spec)
    vel = pair_vel or contact_structure(spec)[1]
    cont = spec.pressure and spec.density == CONTINUITY
    # the stencil: (2 reach + 1)^(D-1) rows of ROW = 2 reach + 1 consecutive cells
    # (Grid.offsets is sorted); the middle row holds the grain's own cell
    row = 2 * cell_reach(spec) + 1
    o_mid = (row ** (dim - 1) // 2) * row
    # Wide kernels (support 2h: ~60 candidates per grain in 2D, ~20 inside) keep each
    # pair's (dW/dr)/r for the force pass, which then needs no square root and no
    # kernel evaluation; the compact kernels (R = 1: 6-8 neighbours) let the force pass
    # take its own root (fewer passes over memory). Friction needs the unit direction
    # and keeps the plain force pass. Density by continuity keeps each pair's W_c
    # (nbr_w) for its density pass and for the force pass, which sums the next step's
    # old sum T (continuity.py).
    pair_f = stores_pair_gradients(spec)
    return ((dim, boundary, row, o_mid), (spec.kernel, spec.derivative, dim, pair_f, cont),
            (dim, dim - 1, spec.kernel, spec.derivative, boundary, vel, vdx, spec.friction, pair_f, cont),
            kernel_f_q2.py_func(spec.kernel, dim, 0.0))  # fmt: skip


def step_terms(**site):
    """Marker of hook "step" in :func:`make_stepper`'s time loop, replaced there by the
    calls of its terms (engine/hooks.py); the keyword arguments give the site's value of
    a name (registry.HOOK_NAMES). Same for the other hooks' markers below."""
    raise RuntimeError("a hook marker runs only as replaced by engine/hooks.compose")


after_density_terms = after_forces_terms = kick_terms = force_share_terms = step_terms
pair_consts_terms = pair_zero_terms = pair_store_terms = step_terms


#: below this many grains the time loop is the serial twin (make_stepper(spec, False)): each parallel
#: loop costs a fork/join that outweighs the work of a few thousand grains (and stalls on a busy machine)
SERIAL_BELOW = 4000
#: ... and with the contact pass (engine/contact.py), whose work per grain is ~6x a resting column's
#: (benchmarks/results/contact_cost.json): the parallel loops took 0.84 of the serial time at 1000, 2000
#: and 3720 grains of the lab a = 2 contact column, bit for bit the same (2 threads, idle machine;
#: benchmarks/results/serial_crossover_contact.json); below, 1.81 / 0.95 / 1.03 / 0.88 at 200 / 400 /
#: 600 / 1000 grains (serial_crossover_contact_small.json, d4c0568): a wash at 400-600, a loss at 200.
SERIAL_BELOW_CONTACT = 1000


def serial_below(spec: StepperSpec) -> int:
    """The grain count from which a Simulation runs the parallel time loop (on > 1 thread)."""
    return SERIAL_BELOW_CONTACT if contact_structure(spec)[1] else SERIAL_BELOW


@functools.lru_cache(maxsize=None)
def make_stepper(spec: StepperSpec, parallel: bool = True):
    """Compile (or load from numba's cache) the time loop for one scene structure.

    parallel: True compiles the ``prange`` loops as OpenMP loops over numba's threads;
    False compiles them as plain loops, for scenes too small to gain from threads.
    The serial twin also never touches the GIL while it runs: numba's parallel loops
    take the GIL for an instant at every launch (numba/np/ufunc/parallel.py, the
    gufunc wrapper calls PyGILState_Ensure), so a parallel loop beside a busy Python
    thread -- a recorder, a service handler -- waits for that thread's switch
    interval (5 ms by default) at every one of its many launches per step.
    """
    DIM = spec.dim
    VERT = spec.dim - 1  # the last axis is vertical (x in 1D, y in 2D, z in 3D)
    KERNEL = spec.kernel
    DERIV = spec.derivative
    PRESSURE = spec.pressure
    BODY_ON = body_switches(spec)  # hook "body" (gravity): a constant tuple; off terms leave no code
    WALLS = spec.walls
    BOTTOM_ON = spec.bottom
    BOUNDARY = spec.walls or spec.bottom
    RELAX = spec.relaxation
    CSTRUCT, CONTACT, TABLE, _ = contact_structure(spec)  # contact effects (engine/contact.py)
    REORDER = spec.reorder_interval
    CONT = spec.pressure and spec.density == CONTINUITY
    # the booked force shares (layout.booked_shares): their acc[] slots, padded
    BOOKS = booked_shares(spec)
    NB = len(BOOKS)
    SLOTS = tuple(s for _, s in BOOKS) + (0,) * (MAX_BOOKS - NB)
    S0, S1, S2, S3, S4, S5 = SLOTS
    PAIR_F = stores_pair_gradients(spec)
    LSTRUCT, PSTRUCT, STRUCT, W0 = pass_structure(spec)
    VEL = STRUCT[5]  # the force pass reads velocities (pair terms, contacts)
    PAIR_KEY = pair_forces(spec)[1]  # the composed force pass (hooks.pair_forces): its key
    KICKS = kick_structure(spec)  # the kick loops' (integrate.kick_drift, kick_relax)
    STAMP = HOOK_STAMP  # (a closure constant: numba's cache key then follows it)

    def advance(grains, bnd, cells, work, lists, ctl, perm, books, t_end, max_steps, cont):
        # the constants the hooks' terms may name (registry.HOOK_NAMES), and the stamp of
        # the terms outside the engine (hooks.STAMP): closure constants of this loop
        _hook_constants = (STAMP, PAIR_KEY, STRUCT, CONT, BOTTOM_ON, CSTRUCT, DIM, VERT)  # noqa: F841
        # the structures unpacked to locals, before any prange loop (layout.py)
        x, v, a, ids, rho, p, cont_t, a_diss, a_fric, a_bnd = grains
        bx, bv, brho, bp, bsrc, bwall, n_fixed, b_origin, b_count, bin_acc = bnd
        origin, inv_cell, shape, strides, offsets, cell_of, cell_start, order, bcell_of, bcell_start, border = cells
        xs, vs, rs, irs, ps, pos_of, flag, tmp_sca, tmp_id, tmp_f, tmp_i = work
        nbr, nbr_n, near, near_n, nbr_f, nbr_w, x_ref, wall_ref, lstate = lists
        walls, params, dom_lo, dom_hi, clock, acc, status = ctl
        perm_f, perm_i = perm
        n = x.shape[0]
        h = params[P_H]
        H = params[P_SUPPORT]
        H2 = H * H * (1.0 + 2.0 * SUPPORT_TOL)
        m = params[P_MASS]
        rho0 = params[P_RHO0]
        c = params[P_C]
        c2 = c * c
        gamma = params[P_GAMMA]
        mu = params[P_MU]
        eps_h2 = params[P_EPS] * h * h
        mu_hc = mu * h * c
        inv_h = 1.0 / h
        inv_h2 = 1.0 / (h * h)
        cu = params[P_CU]
        d = params[P_D]
        d_over_h = d / h
        inv_hd = 1.0 / h**DIM
        cscale = m / h ** x.shape[1]  # continuity's m / h^D (a run-time power, as continuity.py's)
        inv_hd1 = 1.0 / h ** (DIM + 1)
        rho_max = params[P_RHO_MAX]
        wall_tol = WALL_ROUND_OFF * d  # a wall crossing by round-off is reflected (mirror_walls)
        tiny2 = (1e-12 * h) ** 2
        consts = (m, eps_h2, mu_hc, inv_h, inv_hd1, d_over_h, tiny2)
        # the pair terms' constants (hook "pair": their arguments' parts over params[])
        pair_c = pair_consts_terms()

        t = clock[0]
        step = int(clock[1])
        initialised = clock[2] != 0.0
        steps_done = 0
        n_b = n_fixed
        status[0] = OK
        status[4] = nbr.shape[1]
        if PRESSURE:  # the compact arrays: as wide as the list's longest row (pairs.compact_arrays)
            near, nbr_f, nbr_w = compact_arrays(near, nbr_f, nbr_w, nbr.shape[0], most_listed(nbr_n), nbr.shape[1], PAIR_F,
                                                CONT)
        # pairs.pair_sums, with the compact list's radius^2 (a little beyond every support test)
        pconsts = (H2, inv_h, inv_h2, d_over_h, inv_hd1 * inv_h, h, H * H * (1.0 + 4.0 * SUPPORT_TOL))
        skin = lstate[LS_SKIN]  # the neighbour list's skin [m] (neighbours.py)
        # with a skin every rebuild permutes the grains into cell order (order[s] = s
        # from the first step on): the cell-ordered copies are the arrays themselves
        # (the density passes' rs[s] = rho[s], ps[s] = p[s] then store the same value)
        in_order = skin > 0.0
        if in_order:
            xs = x
            vs = v
            rs = rho
            ps = p
        R2 = (H + skin) ** 2 * (1.0 + 2.0 * SUPPORT_TOL)  # its radius, squared
        far = dom_lo.min() - 4.0 * (H + skin)  # an inactive ghost's coordinates (out of reach)
        disp2 = 0.0
        # max |u|^2 for the CFL step: here once, then in the fused end-of-step pass
        vmax2 = max_speed2(v, n)

        while True:
            dt = 0.0
            drifted = False
            if initialised:
                if steps_done >= max_steps or t >= t_end or (TABLE and cont.cstate[0] > cont.keys.shape[1]):
                    break  # (a contact row overflowed: the Simulation grows the table and goes on)
                # ---- CFL step (docs/model.md: dt = C_u d / (c_s + max |u|)) -------------
                dt = cu * d / (c + math.sqrt(vmax2))
                if t + dt >= t_end * (1.0 - 1e-14) or t + dt >= t_end:
                    dt = t_end - t
                # ---- hook "step" (walls move, gate opens), from the registry ----------
                t_new = t + dt
                step_terms(t=t_new, fac=1.0)
                # ---- first kick (booking the work of each force share), then drift
                # with crossing and domain checks (a code per grain), in one pass ----
                w0, w1, w2, w3, w4, w5, n_bad, disp2 = kick_drift(KICKS, n, x, v, a, books, dt, m, walls, wall_tol,
                                                                  dom_lo, dom_hi, x_ref, flag)  # fmt: skip
                kick_terms(t=t_new, fac=1.0)  # hook "kick": the angular velocity's half kick (rotation)
                drifted = True
                book(acc, NB, S0, S1, S2, S3, S4, S5, w0, w1, w2, w3, w4, w5)
                t = t_new
                if n_bad > 0:
                    # the first non-finite grain, else the first grain that left
                    return stop(first_bad(flag, n, NONFINITE), flag, ids, status, clock, t, step + 1)

            # ================= force evaluation at the new positions =================
            # ---- the neighbour list is rebuilt when a pair within H now may have been
            # beyond H + skin at its last rebuild (neighbours.py: largest grain
            # displacement + twice the largest wall move > skin / 2; skin 0: every step)
            if not drifted:
                disp2 = max_displacement2(x, x_ref, n)
            w_move, w_changed = walls_moved(walls, wall_ref) if WALLS else (0.0, False)
            rebuild = needs_rebuild(lstate, disp2, w_move, w_changed)
            if rebuild:
                for i in prange(n):
                    cell_of[i] = cell_index(x[i], origin, inv_cell, shape, strides)
                sort_into_cells(cell_of, n, cell_start, order)
                # ---- permute the grains into cell order (skin 0: every REORDER steps):
                # every permute=True field (layout.Permuted: (n, k) views) -------------
                if step % REORDER == 0 or skin > 0.0:
                    for arr in perm_f:
                        permute_rows(arr, tmp_f, order, n)
                    for arr in perm_i:
                        permute_rows(arr, tmp_i, order, n)
                    for s in prange(n):
                        order[s] = s
            # ---- the grains' positions (and velocities) in cell order -----------
            # The neighbour loops then read contiguous memory. At a rebuild the same
            # pass marks which walls each grain is within H + skin of (a bit per wall,
            # into the tmp_id scratch), for the ghosts below. With a skin the grains
            # themselves are in cell order (order[s] = s): xs, vs are x, u (above).
            if not in_order or (WALLS and rebuild):
                for s in prange(n):
                    j = order[s]
                    pos_of[j] = s
                    if not in_order:
                        for k in range(DIM):
                            xs[s, k] = x[j, k]
                        if VEL:
                            for k in range(DIM):
                                vs[s, k] = v[j, k]
                    if WALLS and rebuild:
                        tmp_id[j] = wall_bits(x, j, walls, H + skin, VERT, skin)
            # ---- mirror ghosts: made at a rebuild for the grains within H + skin of
            # an active wall, each step at their grains' mirror images (or out of
            # reach, effects/mirror_walls.update_ghosts) ----------------------------
            n_b = n_fixed if rebuild else int(lstate[LS_NB])
            if WALLS and rebuild:
                n_b = append_ghosts(x, v, walls, tmp_id, n, n_b, bx, bv, bsrc, bwall, params[P_WALL_SITES], skin)
            if BOUNDARY and rebuild:
                build_cell_list(bx, n_b, origin, inv_cell, shape, strides, bcell_of, bcell_start, border)

            # ---- neighbour list (pairs.list_neighbours: a cell walk; the force pass
            # then loops over the ~6-8 listed neighbours, not the ~10 candidates of 9
            # cells). Capacity (jax-md style): when some grain has more candidates than
            # a row holds, the pass runs again with a bigger list (it only reads
            # positions), and status[4] tells the caller to keep the bigger size. -----
            if PRESSURE and rebuild:
                while True:
                    cap = nbr.shape[1]
                    most = 0
                    listed = 0
                    for si in prange(n):
                        i = order[si]
                        n_cand, cnt = list_neighbours(LSTRUCT, si, cell_of[i], xs, bx, offsets, cell_start, bcell_start,
                                                      border, R2, nbr, i)  # fmt: skip
                        most = max(most, n_cand)
                        listed = max(listed, cnt)
                        nbr_n[i] = cnt
                    if most <= cap:
                        break
                    nbr = np.empty((nbr.shape[0], most + most // 2), dtype=np.int32)
                    status[4] = nbr.shape[1]
                near, nbr_f, nbr_w = compact_arrays(near, nbr_f, nbr_w, nbr.shape[0], listed, nbr.shape[1], PAIR_F, CONT)
                mark_rebuilt(lstate, x, x_ref, walls, wall_ref, n_b)
            if WALLS:
                update_ghosts(x, v, walls, H, VERT, n_fixed, n_b, bx, bv, bsrc, bwall, far, params[P_WALL_SITES])
            if PRESSURE:
                # ---- density (10) and pressure (5) over the list; the pairs within H
                # listed apart (near: the later passes loop over these only), with
                # their kernel values for those passes (pairs.pair_sums) ---------------
                frozen = params[P_FROZEN_DENSITY] != 0.0
                # with continuity the summation gives the density at step 0 only
                summed = not frozen and (not CONT or (step == 0 and not initialised))
                # continuity: the same pass advances the density by the exact pair
                # increments (continuity.py; 1 / rho^n in cell order into tmp_sca first)
                advance = CONT and not frozen and not summed
                if advance:
                    continuity_start(n, rho, tmp_sca, order, brho, bsrc, n_fixed, n_b)
                pair_sums(PSTRUCT, n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, W0, pconsts, m,
                          inv_hd, rho0, c2, gamma, advance, cscale, cont_t, tmp_sca, brho, rho, p, rs, irs,
                          ps)  # fmt: skip
                # ---- hook "after_density" (the bottom row's pressure and density) ----
                after_density_terms(t=t, fac=1.0)
                # ---- ghosts carry their grain's density and pressure ---------------
                for k in range(n_fixed, n_b):
                    brho[k] = rho[bsrc[k]]
                    bp[k] = p[bsrc[k]]

            # ---- accelerations (11) over the step's pairs within H, with divergence checks
            # grain-grain and grain-boundary pairs share one loop body; they differ in
            # where the neighbour's fields are read and in which sum (a_i vs a_bnd)
            # the pressure force goes to. Hook "pair" (dissipation, friction): composed into
            # grain_forces (hooks.pair_forces), which returns each term's sums (pq).
            n_bad = 0
            for i in prange(n):
                if PRESSURE:
                    ai0, ai1, ai2, bi0, bi1, bi2, t0, t1, t2, pq, wt = grain_forces(
                        i, STRUCT, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, brho, bp, bsrc, bwall, walls, order,
                        dom_lo, dom_hi, near, near_n, nbr_f, nbr_w, pair_c, consts,
                    )  # fmt: skip
                    if CONT:  # the old sum T of the next step's exact pair increments (continuity.py)
                        cont_t[i] = cscale * wt
                else:
                    ai0 = ai1 = ai2 = bi0 = bi1 = bi2 = t0 = t1 = t2 = 0.0
                    pq = pair_zero_terms()  # (the same tuple of zeros)
                store(a, i, DIM, t0, t1, t2)
                pair_store_terms()  # hook "pair": each term's sums into its booked share
                if BOUNDARY and PRESSURE:
                    store(a_bnd, i, DIM, bi0, bi1, bi2)
                # ---- hook "force_share" (wall_correction: its share replaces the paper's pressure)
                force_share_terms(pa0=ai0 + bi0, pa1=ai1 + bi1, pa2=ai2 + bi2)
                # ---- hook "body": per-grain body forces (gravity), from the registry --
                body_terms(BODY_ON, a, i, params, DIM)
                # divergence checks on the new forces
                code = OK
                if PRESSURE:
                    if not (rho[i] == rho[i]):
                        code = NONFINITE_FORCE
                    elif rho[i] > rho_max:
                        code = DENSITY_BOUND
                if code == OK:
                    for k in range(DIM):
                        if not (a[i, k] == a[i, k]) or abs(a[i, k]) > 1e300:
                            code = NONFINITE_FORCE
                flag[i] = code
                if code != OK:
                    n_bad += 1

            # ---- hook "after_forces": the walls' power, the bottom row's and the pair
            # form's booked shares, the gate's removal energy, the contact pass (adds to a)
            after_forces_terms(t=t, fac=1.0)
            if n_bad > 0:
                return stop(first_bad(flag, n, OK), flag, ids, status, clock, t, step + (1 if initialised else 0))

            if not initialised:
                initialised = True
                clock[2] = 1.0
                continue

            # ---- second kick, relaxation (hook "grain" of the kick), and max |u| for
            # the next step (one pass; each sum is its own reduction) ----------------
            relax_on = False
            fac = 1.0
            if RELAX:
                relax_on, fac = relaxation_factor(t, dt, params[P_RELAX_UNTIL], params[P_RELAX_RATE])
            w0, w1, w2, w3, w4, w5, removed, vmax2 = kick_relax(KICKS, n, v, a, books, dt, m, relax_on, fac)
            book(acc, NB, S0, S1, S2, S3, S4, S5, w0, w1, w2, w3, w4, w5)
            removed += kick_terms(t=t, fac=fac if relax_on else 1.0)  # hook "kick": its second half kick
            if RELAX:
                if relax_on:
                    acc[ACC_RELAXATION] += removed
            step += 1
            steps_done += 1

        clock[0] = t
        clock[1] = step
        status[3] = n_b
        return OK

    if parallel:
        return njit(cache=True, parallel=True, fastmath=False, nogil=True)(compose(advance, spec, source=_SOURCE))
    # the serial twin calls the continuity passes' serial twins under the same names: a
    # parallel pass inside it would fork/join and take the GIL at every step. (Through
    # its globals, not its closure: numba's cache key hashes closure contents, and a
    # dispatcher's hash differs from one process to the next.)
    twins = {"continuity_start": continuity_start_serial, "permute_rows": permute_rows_serial,
             "pair_sums": pair_sums_serial}  # fmt: skip
    serial = renamed_serial(compose(advance, spec, serial=True, source=_SOURCE), twins)
    # (numba's default error model here, unlike the continuity twins: with
    # error_model="numpy" this loop ran 15-25 % slower on one thread, A/B measured)
    return njit(cache=True, fastmath=False, nogil=True)(serial)


#: this file's lines at import (hooks.compose rewrites make_stepper's time loop from them)
_SOURCE = file_lines(__file__)
