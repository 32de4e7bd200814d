"""The compiled pass drivers of benchmarks/_passes.py: for one scene structure, each pass
of the time loop as its own compiled function that calls the very functions the stepper
calls, with the stepper's structural constants (stepper.pass_structure,
integrate.kick_structure), so that the passes composed in the stepper's order give its
step bit for bit (_passes.PassStep times them; tests/test_benchmarks_passes.py)."""

from __future__ import annotations

import functools

from numba import njit, prange

from sph_service.engine import stepper as st
from sph_service.engine.continuity import continuity_start, continuity_start_serial
from sph_service.engine.contact import contact_structure
from sph_service.engine.effects.bottom_particles import bottom_excess, bottom_pressure
from sph_service.engine.effects.gate import gate_removal_energy, move_gate
from sph_service.engine.effects.mirror_walls import (WALL_ROUND_OFF, append_ghosts, move_walls, update_ghosts,
                                                     wall_bits, walls_moved, walls_power)  # fmt: skip
from sph_service.engine.effects.pressure import pair_form_excess, pair_form_excess_serial
from sph_service.engine.effects.registry import body_switches, body_terms
from sph_service.engine.effects.relaxation import relaxation_factor
from sph_service.engine.effects.wall_correction import correction_share
from sph_service.engine.forces import grain_forces  # noqa: F401 (a template: hooks.compose binds the scene's)
from sph_service.engine.hooks import compose, pair_forces
from sph_service.engine.stepper import pair_store_terms, pair_zero_terms  # noqa: F401 (markers, for hooks.compose)
from sph_service.engine.integrate import book, kick_drift, kick_relax, kick_structure, store
from sph_service.engine.kernels import SUPPORT_TOL
from sph_service.engine.layout import ACC_RELAXATION, ACC_SLOTS, MAX_BOOKS, OK, WCORR_SLOTS, booked_shares
from sph_service.engine.numba_cache import engine_digest
from sph_service.engine.neighbours import (build_cell_list, cell_index, mark_rebuilt, needs_rebuild, permute_rows,
                                           permute_rows_serial, sort_into_cells)  # fmt: skip
from sph_service.engine.pairs import list_neighbours, pair_sums, pair_sums_serial
from sph_service.engine.twins import renamed_serial


@functools.lru_cache(maxsize=None)
def make_drivers(spec, parallel: bool) -> dict:
    """The pass drivers for one scene structure: closures over the stepper's constants,
    each the stepper's code of that pass (stepper.make_stepper), compiled for numba's
    threads (``parallel``) or as plain loops."""
    if contact_structure(spec)[1] or contact_structure(spec)[3]:
        raise NotImplementedError("benchmarks/_passes.py: the contact effects' pass is not taken apart")
    LS, PS, S, W0 = st.pass_structure(spec)
    # numba's cache keys a function by its own file (and the closure): the engine's
    # digest in every driver's closure recompiles them when the engine changes, as
    # sph_service/engine/numba_cache.py does for the package's own functions
    ENGINE = engine_digest().hex()
    DIM, VERT = spec.dim, spec.dim - 1
    PRESSURE, WALLS, BOTTOM_ON, GATE = spec.pressure, spec.walls, spec.bottom, spec.gate
    BOUNDARY = spec.walls or spec.bottom
    RELAX = spec.relaxation
    VEL = S[5]
    CONT = st.stores_pair_wc(spec)
    BODY_ON = body_switches(spec)
    KS = kick_structure(spec)
    BOOKS = booked_shares(spec)
    NB = len(BOOKS)
    S0, S1, S2, S3, S4, S5 = tuple(s for _, s in BOOKS) + (0,) * (MAX_BOOKS - NB)
    names = [f for f, _ in BOOKS]
    WC_BOOK = names.index("a_wcorr") if spec.wall_correction and PRESSURE else -1
    BX_BOOK = names.index("a_bexcess") if BOTTOM_ON and PRESSURE else -1
    PF_BOOK = names.index("a_pform") if "a_pform" in names else -1
    GATE_BOOK = GATE and PRESSURE and not CONT
    GATE_E, GATE_T = ACC_SLOTS["work_gate_removal"], ACC_SLOTS["gate_removal_time"]

    def d_kick_drift(n, x, v, a, books, dt, m, walls, dom_lo, dom_hi, x_ref, flag, acc, params, t_new, wall_ref,
                     lstate):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        if WALLS:
            move_walls(walls, dt)
        if GATE:
            move_gate(walls, int(params[st.P_GATE_INDEX]), t_new, params[st.P_GATE_T0], params[st.P_GATE_SPEED],
                      params[st.P_GATE_Y0], dom_hi[VERT])  # fmt: skip
        w0, w1, w2, w3, w4, w5, n_bad, disp2 = kick_drift(KS, n, x, v, a, books, dt, m, walls,
                                                          WALL_ROUND_OFF * params[st.P_D], dom_lo, dom_hi, x_ref,
                                                          flag)  # fmt: skip
        book(acc, NB, S0, S1, S2, S3, S4, S5, w0, w1, w2, w3, w4, w5)
        w_move, w_changed = walls_moved(walls, wall_ref) if WALLS else (0.0, False)
        return n_bad, needs_rebuild(lstate, disp2, w_move, w_changed)

    def d_bin(n, x, origin, inv_cell, shape, strides, cell_of, cell_start, order):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        for i in prange(n):
            cell_of[i] = cell_index(x[i], origin, inv_cell, shape, strides)
        sort_into_cells(cell_of, n, cell_start, order)

    def d_permute(n, perm_f, perm_i, tmp_f, tmp_i, order):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        for arr in perm_f:
            permute_rows(arr, tmp_f, order, n)
        for arr in perm_i:
            permute_rows(arr, tmp_i, order, n)
        for s in prange(n):
            order[s] = s

    def d_cell_copy(n, order, x, v, xs, vs, pos_of, rebuild, tmp_id, walls, reach, skin):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        in_order = skin > 0.0  # (the stepper's: xs, vs are x, u themselves)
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
                    tmp_id[j] = wall_bits(x, j, walls, reach, VERT, skin)

    def d_ghosts_made(n, x, v, walls, tmp_id, n_fixed, bx, bv, bsrc, bwall, origin, inv_cell, shape, strides, bcell_of,
                      bcell_start, border):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        n_b = n_fixed
        if WALLS:
            n_b = append_ghosts(x, v, walls, tmp_id, n, n_b, bx, bv, bsrc, bwall)
        if BOUNDARY:
            build_cell_list(bx, n_b, origin, inv_cell, shape, strides, bcell_of, bcell_start, border)
        return n_b

    def d_list(n, order, cell_of, xs, bx, offsets, cell_start, bcell_start, border, R2, nbr, nbr_n, lstate, x, x_ref,
               walls, wall_ref, n_b):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        most = 0
        for si in prange(n):
            i = order[si]
            n_cand, cnt = list_neighbours(LS, si, cell_of[i], xs, bx, offsets, cell_start, bcell_start, border, R2,
                                          nbr, i)  # fmt: skip
            most = max(most, n_cand)
            nbr_n[i] = cnt
        if most <= nbr.shape[1]:
            mark_rebuilt(lstate, x, x_ref, walls, wall_ref, n_b)
        return most

    def d_update_ghosts(x, v, walls, H, n_fixed, n_b, bx, bv, bsrc, bwall, far):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        if WALLS:
            update_ghosts(x, v, walls, H, VERT, n_fixed, n_b, bx, bv, bsrc, bwall, far)

    def d_density(n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, pconsts, m, inv_hd, rho0, c2,
                  gamma, advance, cscale, cont_t, inv_old, brho, rho, p, rs, irs, ps):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        pair_sums(PS, n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, W0, pconsts, m, inv_hd, rho0, c2,
                  gamma, advance, cscale, cont_t, inv_old, brho, rho, p, rs, irs, ps)  # fmt: skip

    def d_cont_start(n, rho, tmp_sca, order, brho, bsrc, n_fixed, n_b):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        continuity_start(n, rho, tmp_sca, order, brho, bsrc, n_fixed, n_b)

    def d_cscale(m, h, dim):
        return m / h**dim  # (the stepper's continuity scale: a run-time power)

    def d_after_density(x, p, rho, order, cell_start, origin, inv_cell, shape, strides, b_origin, b_count, d, params,
                        bin_acc, bp, brho, bsrc, n_fixed, n_b, rho0, c2, gamma, skin):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        if BOTTOM_ON:
            bottom_pressure(x, p, order, cell_start, origin, inv_cell, shape, strides, VERT, b_origin, b_count, d,
                            params[st.P_BOTTOM_Y], params[st.P_BOTTOM_WINDOW], bin_acc, bp, brho, n_fixed, rho0, c2,
                            gamma, 0.5 * skin)  # fmt: skip
        for k in range(n_fixed, n_b):
            brho[k] = rho[bsrc[k]]
            bp[k] = p[bsrc[k]]

    PAIR_KEY = pair_forces(spec)[1]  # the stepper's composed force pass (engine/hooks.py): its key

    def d_forces(n, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, brho, bp, bsrc, bwall, walls, order, dom_lo, dom_hi,
                 near, near_n, nbr_f, nbr_w, cont_t, cscale, consts, a, a_fric, a_diss, a_bnd, books, params, n_fixed,
                 H, flag, rho_max, pair_c):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        PAIR_KEY  # noqa: B018 (the composed force pass's key, into the closure)
        n_bad = 0
        for i in prange(n):
            if PRESSURE:
                ai0, ai1, ai2, bi0, bi1, bi2, t0, t1, t2, pq, wt = grain_forces(
                    i, S, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, brho, bp, bsrc, bwall, walls, order, dom_lo,
                    dom_hi, near, near_n, nbr_f, nbr_w, pair_c, consts,
                )  # fmt: skip
                if CONT:
                    cont_t[i] = cscale * wt
            else:
                ai0 = ai1 = ai2 = bi0 = bi1 = bi2 = t0 = t1 = t2 = 0.0
                pq = pair_zero_terms()
            store(a, i, DIM, t0, t1, t2)
            pair_store_terms()  # (hooks.compose: the pair terms' sums into their booked shares)
            if BOUNDARY and PRESSURE:
                store(a_bnd, i, DIM, bi0, bi1, bi2)
            if WC_BOOK >= 0:
                correction_share(i, S, consts, x, rho, p, xs, rs, ps, bx, brho, bp, near, near_n, nbr_f, walls, params,
                                 WCORR_SLOTS, BOTTOM_ON, n_fixed, H, a, books[WC_BOOK], ai0 + bi0, ai1 + bi1)  # fmt: skip
            body_terms(BODY_ON, a, i, params, DIM)
            code = OK
            if PRESSURE:
                if not (rho[i] == rho[i]):
                    code = st.NONFINITE_FORCE
                elif rho[i] > rho_max:
                    code = st.DENSITY_BOUND
            if code == OK:
                for k in range(DIM):
                    if not (a[i, k] == a[i, k]) or abs(a[i, k]) > 1e300:
                        code = st.NONFINITE_FORCE
            flag[i] = code
            if code != OK:
                n_bad += 1
        return n_bad

    d_forces = compose(d_forces, spec)  # the stepper's composition: grain_forces and its pair-term stores

    def d_after_forces(consts, acc, dt, n, x, rho, p, xs, rs, irs, ps, bx, brho, bp, bwall, walls, near, near_n, nbr_f,
                       n_fixed, H, books, params, t, rho0, c2, gamma, H2, inv_hd):  # fmt: skip
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        walls_power(S, consts, acc, st.ACC_WALLS, st.ACC_WALL_POWER, dt, n, x, rho, p, bx, brho, bp, bwall, walls,
                    near, near_n, nbr_f, n_fixed, H)  # fmt: skip
        if BX_BOOK >= 0:
            bottom_excess(S, consts, CONT, n, x, rho, p, bx, brho, bp, near, near_n, nbr_f, n_fixed,
                          params[st.P_BOTTOM_Y], H, books[BX_BOOK])  # fmt: skip
        if PF_BOOK >= 0:
            pair_form_excess(S, consts, n, x, rho, p, xs, rs, irs, ps, near, near_n, nbr_f, books[PF_BOOK])
        if GATE_BOOK:
            gate_removal_energy(S, consts, n, x, rho, xs, near, near_n, walls, int(params[st.P_GATE_INDEX]),
                                params[st.P_GATE_SPEED], t, dt, rho0, c2, gamma, H2, inv_hd, acc, GATE_E, GATE_T)  # fmt: skip

    def d_kick2(n, v, a, books, dt, m, t, params, acc):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        relax_on = False
        fac = 1.0
        if RELAX:
            relax_on, fac = relaxation_factor(t, dt, params[st.P_RELAX_UNTIL], params[st.P_RELAX_RATE])
        w0, w1, w2, w3, w4, w5, removed, vmax2 = kick_relax(KS, n, v, a, books, dt, m, relax_on, fac)
        book(acc, NB, S0, S1, S2, S3, S4, S5, w0, w1, w2, w3, w4, w5)
        if RELAX:
            if relax_on:
                acc[ACC_RELAXATION] += removed
        return vmax2

    def d_consts(params):
        ENGINE  # noqa: B018 (the engine's digest, into the closure)
        # the stepper's constants, in its own expressions (numba's h**DIM for literal
        # DIM is not Python's pow: bit for bit needs the same code)
        h = params[st.P_H]
        H = params[st.P_SUPPORT]
        H2 = H * H * (1.0 + 2.0 * SUPPORT_TOL)
        c = params[st.P_C]
        inv_h = 1.0 / h
        inv_h2 = 1.0 / (h * h)
        d_over_h = params[st.P_D] / h
        inv_hd = 1.0 / h**DIM
        inv_hd1 = 1.0 / h ** (DIM + 1)
        consts = (params[st.P_MASS], params[st.P_EPS] * h * h, params[st.P_MU] * h * c, inv_h, inv_hd1, d_over_h,
                  (1e-12 * h) ** 2)  # fmt: skip
        pconsts = (H2, inv_h, inv_h2, d_over_h, inv_hd1 * inv_h, h, H * H * (1.0 + 4.0 * SUPPORT_TOL))
        return consts, pconsts, inv_hd, H2

    drivers = (d_consts, d_kick_drift, d_bin, d_permute, d_cell_copy, d_ghosts_made, d_list, d_update_ghosts, d_density,
               d_cont_start, d_cscale, d_after_density, d_forces, d_after_forces, d_kick2)  # fmt: skip
    if parallel:  # (the drivers without a loop of their own only call parallel passes)
        loops = (d_kick_drift, d_bin, d_permute, d_cell_copy, d_list, d_forces, d_kick2)
        return {f.__name__[2:]: njit(cache=True, parallel=f in loops, nogil=True)(f) for f in drivers}
    # the serial drivers call the passes' serial twins under the same names, as the
    # serial stepper does (stepper.make_stepper; through the globals, so that numba's
    # cache, which hashes the closure, keeps them across processes)
    return {f.__name__[2:]: njit(cache=True, nogil=True)(renamed_serial(f, SERIAL_TWINS)) for f in drivers}


#: the parallel passes the drivers call, and the serial twins the serial drivers call instead
SERIAL_TWINS = {"pair_sums": pair_sums_serial, "continuity_start": continuity_start_serial,
                "pair_form_excess": pair_form_excess_serial,
                "permute_rows": permute_rows_serial}  # fmt: skip
