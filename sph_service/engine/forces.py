"""The force pass of one grain: the pressure force (11) of every pair within H (the
step's compact list, pairs.pair_sums), with the pair terms of the effects (hook "pair":
dissipation, friction, ...) composed in.

:func:`grain_forces` is a template: engine/hooks.py (``pair_forces``) writes it for one
scene, as it writes the time loop, each marker below replaced by the calls of the scene's
pair terms (registry.PAIR_HOOK; none is named here): per term, three sums set to zero
before the pair loop, ``q0, q1, q2 = term(<its arguments>)`` added to them for every
pair, and after the loop the sums added to a_i in registry order and returned (the
time loop stores them in the share each effect books, ``books[B]``: its
``pair_store_terms()`` marker). A term's arguments are expressions over the pair's
shared quantities (registry.PAIR_QUANTITIES: g_, gf, e, vdx, inv_den, the velocities,
grain/boundary, ...) and this function's arrays; their constant parts (``params[P[0]] *
params[P[2]]``) are evaluated once per call of the time loop, before any loop, and
arrive in the tuple ``pair_c``.

Called from the stepper's force loop, once per grain, and inlined there by LLVM: the
structural switches (DIM, KERNEL, DERIV, BOUNDARY, VEL, VDX, PAIR_F) arrive as literal
constants, and a term that is off has no call at all. Not numba's inline="always": that
copies every array argument into a variable of the loop body, and each copy is an
atomic reference-count increment and decrement per grain (19 of each with walls and
bottom; benchmarks/perf_probe.py, 10^4 grains, 1 thread: 1.33x the CPU time per
particle-step of 3ce8d8c's hand-written loop, 0.99x with this call).
error_model="numpy" (as in every parallel loop body): no ZeroDivisionError exits, so
numba's reference-count pruning removes this function's own increments of its
arguments, and LLVM inlines it; the divisions are the same IEEE operations (a zero
divisor gives inf instead of an exception, caught as non-finite). Grain-grain and
grain-boundary pairs share one loop body; they differ in where the neighbour's fields
are read and in which sum (a_i vs a_bnd) the pressure force goes to. The plain
reference is sph_service.testing.reference.forces_reference.
"""

from __future__ import annotations

import math

from . import effects  # noqa: F401 (first: pairs imports effects.mirror_walls, whose package imports pairs)
from .kernels import kernel_df
from .pairs import coincident_direction, row3


def pair_begin_terms(**site):
    """Marker of the pair hook in :func:`grain_forces`, replaced there by engine/hooks.py
    (module docstring); so are :func:`pair_terms` and :func:`pair_end_terms`."""
    raise RuntimeError("a hook marker runs only as replaced by engine/hooks.pair_forces")


pair_terms = pair_end_terms = pair_begin_terms


def grain_forces(i, S, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, brho, bp, bsrc, bwall, walls, order, dom_lo,
                 dom_hi, nbr, nbr_n, nbr_f, nbr_w, pair_c, C):  # fmt: skip
    """Grain i's pair sums [m/s^2]: (pressure from grains, from boundary particles, a_i
    = their sum plus every pair term's), three components each, then the tuple of the
    pair terms' own sums (three per term that is on, in registry order: the stepper
    stores them in their booked shares), then, with density by continuity (S's CONT),
    T_i / scale = sum_j sigma f_c(q_ij) / rho_j over the pairs (``nbr_w``, from the
    density pass; continuity.py: the next step's old sum, the pass
    continuity.continuity_memory's sum added pair after pair in this loop), else 0.
    S: the stepper's structural constants, C: its
    numeric ones, ``pair_c`` the pair terms' (tuples: a call with over 30 arguments
    compiles to a star-args call, which numba cannot inline). A template:
    engine/hooks.pair_forces compiles it for a scene (module docstring)."""
    DIM, VERT, KERNEL, DERIV, BOUNDARY, VEL, VDX, _FRICTION, PAIR_F, CONT = S
    m, eps_h2, _mu_hc, inv_h, inv_hd1, d_over_h, tiny2 = C
    ai0 = 0.0
    ai1 = 0.0
    ai2 = 0.0
    bi0 = 0.0
    bi1 = 0.0
    bi2 = 0.0
    pair_begin_terms()  # hook "pair": each term's sums, zero
    xi0, xi1, xi2 = row3(DIM, x, i)
    vi0 = 0.0
    vi1 = 0.0
    vi2 = 0.0
    if VEL:
        vi0, vi1, vi2 = row3(DIM, v, i)
    rhoi = rho[i]
    pi_ = p[i]
    inv_rhoi = 1.0 / rhoi
    wt = 0.0  # continuity: T_i / scale
    for k in range(nbr_n[i]):
        s = nbr[i, k]
        grain = True
        if BOUNDARY:
            grain = s >= 0
        vj0 = 0.0
        vj1 = 0.0
        vj2 = 0.0
        if grain:
            xj0, xj1, xj2 = row3(DIM, xs, s)
            rhoj = rs[s]
            inv_rhoj = irs[s]
            pj = ps[s]
            if VEL:
                vj0, vj1, vj2 = row3(DIM, vs, s)
        else:
            j = -1 - s
            xj0, xj1, xj2 = row3(DIM, bx, j)
            rhoj = brho[j]
            inv_rhoj = 1.0 / rhoj
            pj = bp[j]
            if VDX:
                vj0, vj1, vj2 = row3(DIM, bv, j)
        e0 = xi0 - xj0
        e1 = xi1 - xj1
        e2 = xi2 - xj2
        r2 = e0 * e0 + e1 * e1 + e2 * e2
        vdx = 0.0  # u_ij . x_ij
        inv_den = 0.0  # 1 / (rho_bar_ij (r^2 + eps h^2)), for Pi_ij
        den = 1.0  # (defined on every path: numba's parallel lowering needs it typed)
        if VDX:
            vdx = (vi0 - vj0) * e0 + (vi1 - vj1) * e1 + (vi2 - vj2) * e2
            den = 0.5 * (rhoi + rhoj) * (r2 + eps_h2)
        if PAIR_F:
            # (dW/dr)/r from the density pass: grad_i W_ij = that x x_ij,
            # so e stays x_ij (not normalised) and g_ carries the 1/r; a
            # coincident pair has grad W = 0 (pair_kernels)
            if VDX:
                inv_den = 1.0 / den
            g_ = -m * nbr_f[i, k]
        else:
            if r2 <= tiny2:
                # coincident pair: a fixed direction (by id; into the domain)
                r = 0.0
                e0, e1, e2 = coincident_direction(
                    VERT, s, ids[i], ids, order, bsrc, bwall, walls, dom_lo, dom_hi
                )
                vdx = 0.0
            else:
                r = math.sqrt(r2)
                if VDX:
                    # one division gives both 1/r and 1/den (the divider is
                    # the bottleneck of this loop)
                    inv = 1.0 / (r * den)
                    inv_r = inv * den
                    inv_den = inv * r
                else:
                    inv_r = 1.0 / r
                e0 *= inv_r
                e1 *= inv_r
                e2 *= inv_r
            dwdr = kernel_df(KERNEL, DERIV, DIM, r * inv_h, d_over_h) * inv_hd1
            g_ = -m * dwdr
        if CONT:  # (continuity._wc_term's operations, one sum: round-off against its four)
            wt += nbr_w[i, k] * inv_rhoj if grain else nbr_w[i, k] / rhoj
        f = (pi_ + pj) * inv_rhoi * inv_rhoj  # (P_i + P_j) / (rho_i rho_j)
        gf = g_ * f
        if grain:
            ai0 += gf * e0
            ai1 += gf * e1
            ai2 += gf * e2
        else:
            bi0 += gf * e0
            bi1 += gf * e1
            bi2 += gf * e2
        pair_terms()  # hook "pair": each term's share of the pair, added to its sums
    t0, t1, t2, pq = pair_end_terms(a0=ai0 + bi0, a1=ai1 + bi1, a2=ai2 + bi2)  # a_i, and the terms' sums
    return ai0, ai1, ai2, bi0, bi1, bi2, t0, t1, t2, pq, wt
