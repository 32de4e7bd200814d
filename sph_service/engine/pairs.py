"""The pair loops of the stepper's neighbour list and density pass (stepper.py): per grain
the list of the pairs within the list radius (a cell walk, at rebuilds), and the density
pass over that list: the density sum (10), the step's compact list of the pairs within
H and each of its pairs' kernel values that later passes reuse ((dW/dr)/r of the wide
kernels, W_c of density by continuity). Their plain references are in
sph_service.testing.reference.
"""

from __future__ import annotations

import math

import numpy as np
from .jit import PAIR_FASTMATH, njit, prange

from .continuity import kernel_wc
from .eos import pressure
from .kernels import kernel_df_over_q, kernel_f, kernel_f_q2
from .effects.mirror_walls import BOTTOM, W_AXIS, W_POS
from .neighbours import dist2
from .twins import compile_twins

@njit(cache=True, error_model="numpy")  # not inline="always": forces.py's docstring
def row3(dim, arr, j):
    """Row j of an (n, dim) array as a 3-vector, zero beyond ``dim``: a neighbour's
    position or velocity in the pair loops (forces.grain_forces, contact.contact_grain)."""
    return arr[j, 0], arr[j, 1] if dim > 1 else 0.0, arr[j, 2] if dim > 2 else 0.0


@njit(cache=True, inline="always")
def list_range(dim, xi0, xi1, xi2, xs, lo, hi, R2, nbr, i, cnt):
    """Append the cell-ordered grains lo..hi-1 within r^2 <= R2 to row i of ``nbr``
    (branch-free: every candidate is written, the count grows only for those inside;
    the row has room for all). Returns the new count."""
    for s in range(lo, hi):
        r2 = dist2(dim, xi0, xi1, xi2, xs, s)
        nbr[i, cnt] = s
        cnt += r2 <= R2
    return cnt


@njit(cache=True, inline="always")
def list_boundary_range(dim, xi0, xi1, xi2, bx, border, lo, hi, R2, nbr, i, cnt):
    """:func:`list_range` over boundary particles border[lo:hi], appended as -1 - j."""
    for sb in range(lo, hi):
        j = border[sb]
        r2 = dist2(dim, xi0, xi1, xi2, bx, j)
        nbr[i, cnt] = -1 - j
        cnt += r2 <= R2
    return cnt


@njit(cache=True, error_model="numpy")  # not inline="always": forces.py's docstring
def list_neighbours(S, si, ci, xs, bx, offsets, cell_start, bcell_start, border, R2, nbr, i):
    """Row i of the neighbour list: the grains (cell-ordered index s) and boundary
    particles (-1 - j) within r^2 <= R2 of grain i (cell position si, cell ci), itself
    excluded, walking the stencil a row of ROW cells at a time (one contiguous range of
    the cell-ordered grains, then of the boundary particles; the middle row holds the
    grain itself). R2 = (H + skin)^2 (1 + 2 SUPPORT_TOL) (stepper.py).

    Capacity (jax-md style): the row must hold all the grain's *candidates* (the
    particles of its stencil's cells), so that the append needs no bound check. Returns
    (candidates, count); with more candidates than the row holds nothing is written and
    the caller runs the pass again with a bigger list. S = (DIM, BOUNDARY, ROW, O_MID).
    """
    DIM, BOUNDARY, ROW, O_MID = S
    n_off = offsets.shape[0]
    n_cand = -1
    for o in range(0, n_off, ROW):
        cc = ci + offsets[o]
        n_cand += cell_start[cc + ROW] - cell_start[cc]
        if BOUNDARY:
            n_cand += bcell_start[cc + ROW] - bcell_start[cc]
    if n_cand > nbr.shape[1]:
        return n_cand, 0
    xi0 = xs[si, 0]
    xi1 = xs[si, 1] if DIM > 1 else 0.0
    xi2 = xs[si, 2] if DIM > 2 else 0.0
    s_self = np.int64(si)  # (a prange index is unsigned)
    cnt = 0
    for o in range(0, n_off, ROW):
        cc = ci + offsets[o]
        lo = cell_start[cc]
        hi = cell_start[cc + ROW]
        if o == O_MID:
            cnt = list_range(DIM, xi0, xi1, xi2, xs, lo, s_self, R2, nbr, i, cnt)
            lo = s_self + 1
        cnt = list_range(DIM, xi0, xi1, xi2, xs, lo, hi, R2, nbr, i, cnt)
    if BOUNDARY:
        for o in range(0, n_off, ROW):
            cc = ci + offsets[o]
            cnt = list_boundary_range(DIM, xi0, xi1, xi2, bx, border, bcell_start[cc], bcell_start[cc + ROW], R2, nbr,
                                      i, cnt)  # fmt: skip
    return n_cand, cnt


@njit(cache=True)
def most_listed(nbr_n):
    """The longest row of the neighbour list (entries within H + skin; 0 when empty)."""
    most = 0
    for i in range(nbr_n.shape[0]):
        most = max(most, nbr_n[i])
    return most


@njit(cache=True)
def compact_arrays(near, nbr_f, nbr_w, rows, listed, cap, pair_f, cont):
    """The step's compact arrays (``near``; ``nbr_f`` with ``pair_f``, ``nbr_w`` with
    ``cont``: :func:`pair_sums`) with ``rows`` rows and room for ``listed`` entries a row
    (the longest row of the neighbour list: :func:`pair_sums` writes entry c <= k of a
    row while it walks the list's entry k), made anew (1.5 x that, at most the list's
    row capacity ``cap`` >= listed: assembly/cost.py counts them that wide) where they
    have less. They are only as wide as the list's rows are long, not as its capacity (which
    holds a grain's candidates: 28 in the 2D tank at skin 0.2 d, against 6 listed), so
    the passes over them read one cache line per grain where they read two."""
    w = near.shape[1]
    if near.shape[0] != rows or w < listed:
        w = max(listed, min(listed + listed // 2, cap))
        near = np.empty((rows, w), dtype=np.int32)
    if pair_f and (nbr_f.shape[0] != rows or nbr_f.shape[1] < w):
        nbr_f = np.empty((rows, w), dtype=np.float64)
    if cont and (nbr_w.shape[0] != rows or nbr_w.shape[1] < w):
        nbr_w = np.empty((rows, w), dtype=np.float64)
    return near, nbr_f, nbr_w


def pair_sums(S, n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, s_w0, C, m, inv_hd, rho0, c2, gamma,
              advance, scale, cont_t, inv_old, brho, rho, p, rs, irs, ps):  # fmt: skip
    """The density pass: per grain (cell position si, grain i = order[si], at xs[si]),
    over row i of the neighbour list at the current positions, the density sum (10)
    rho_i = m/h^D (s_w0 + sum_j sigma_D f(q_ij)) (s_w0 = sigma_D f(0), the self term) and
    P_i (5) when ``summed``; then rs, irs (1/rho), ps in cell order from rho, p. The
    same walk writes row i of the step's compact pair list:

    - ``near[i, :near_n[i]]``: the listed entries (cell-ordered grain s >= 0, boundary
      particle -1 - j) within r^2 <= HC2 = H^2 (1 + 4 SUPPORT_TOL), in list order. That
      radius is a little wider than every kernel's own support test (kernel_df's
      q <= 1 + SUPPORT_TOL, the density's r^2 <= H2, the contact pass's r < H), so
      every pair that adds anything to a later pass is in it and the later passes
      (forces, continuity, contacts, the walls' and the bottom row's terms) give the
      same sums over this list as over the whole one: the entries they skip add
      exactly zero there (bit for bit but for the order of addition that the pair
      passes' reassociation may choose, jit.PAIR_FASTMATH). A list with a skin
      (neighbours.py) holds about twice as many entries as lie within H (2D tank, skin 0.2 d: 5.8 against 3.1).
    - PAIR_F (wide kernels): nbr_f[i, c] = (dW/dr)/r = sigma_D f'(q)/q / h^(D+2)
      [1/m^(D+2)] of the compact entry c, for the force pass;
    - CONT (density by continuity): nbr_w[i, c] = sigma_D f_c(q) (continuity.kernel_wc,
      W_c = that / h^D) of the compact entry c; with ``advance`` the same walk sums
      S^new = sum_j sigma f_c(q_ij) / rho_j^n, pair after pair (``inv_old``: 1 / rho^n
      in cell order, boundary particles divided by ``brho``: continuity.continuity_start;
      the entries beyond the support add exact zeros), and sets rho_i^{n+1} = rho_i^n
      (1 + scale S^new - T_i^n) (``cont_t``, scale = m / h^D) and P_i (docs/model.md 5,
      engine/continuity.py; continuity.continuity_density's values to round-off, one
      pass fewer); the force pass sums the next step's T over nbr_w the same way.

    Every entry is written and the count grows only for those inside (branch-free:
    ``near`` is as wide as the list's longest row, :func:`compact_arrays`, so it has
    room). Pairs beyond the support add zero
    to the density: the compact kernels' W is selected by r^2 <= H2 (branch-free), the
    wide kernels vanish there.

    A whole pass, called once per step (compiled for numba's threads and as the serial
    stepper's twin), not a per-grain function: numba did not inline a per-grain call
    with these eight arrays, and the call cost more than the pair work (10^4 grains,
    skin 0.2 d, 1 thread: 77-146 ns per grain against 18-64 ns with the same body
    written in the loop, load 4-5). The structure S = (KERNEL, DERIV, DIM, PAIR_F, CONT)
    arrives as run-time values: the same for every grain, so its branches are always
    predicted. C = (H2, 1/h, 1/h^2, d/h, 1/h^(D+2), h, HC2); m [kg], inv_hd = 1/h^D,
    rho0 [kg/m^3], c2 = c_s^2 [m^2/s^2], gamma [-] (eos.pressure).
    """
    KERNEL, DERIV, DIM, PAIR_F, CONT = S
    H2, inv_h, inv_h2, d_over_h, inv_hd2, h, HC2 = C
    for si in prange(n):
        i = order[si]
        xi0 = xs[si, 0]
        xi1 = xs[si, 1] if DIM > 1 else 0.0
        xi2 = xs[si, 2] if DIM > 2 else 0.0
        s_w = s_w0
        s_c = 0.0  # S^new (continuity with advance)
        c = 0
        for k in range(nbr_n[i]):
            s = nbr[i, k]
            if s >= 0:
                r2 = dist2(DIM, xi0, xi1, xi2, xs, s)
            else:
                r2 = dist2(DIM, xi0, xi1, xi2, bx, -1 - s)
            near[i, c] = s
            if PAIR_F or CONT:
                q = math.sqrt(r2) * inv_h
            if PAIR_F:
                if summed:
                    s_w += kernel_f(KERNEL, DIM, q)
                nbr_f[i, c] = kernel_df_over_q(KERNEL, DERIV, DIM, q, d_over_h) * inv_hd2
            elif summed:
                w = kernel_f_q2(KERNEL, DIM, r2 * inv_h2)
                s_w += w if r2 <= H2 else 0.0
            if CONT:  # (the force pass's q: one root and no division per pair)
                wc = kernel_wc(KERNEL, DERIV, DIM, q, d_over_h)
                nbr_w[i, c] = wc
                if advance:  # (continuity._wc_term's operations)
                    s_c += wc * inv_old[s] if s >= 0 else wc / brho[-1 - s]
            c += r2 <= HC2
        near_n[i] = c
        if summed:
            rho[i] = m * s_w * inv_hd
            p[i] = pressure(rho[i], rho0, c2, gamma)
        if CONT and advance:
            r = rho[i] * (1.0 + scale * s_c - cont_t[i])
            if not (r > 0.0):
                r = math.nan  # (the stepper's divergence check stops the run)
            rho[i] = r
            p[i] = pressure(r, rho0, c2, gamma)
        rs[si] = rho[i]
        irs[si] = 1.0 / rho[i]
        ps[si] = p[i]


#: the density pass compiled for numba's threads and as the serial stepper's twin (twins.py)
pair_sums, pair_sums_serial = compile_twins(pair_sums, fastmath=PAIR_FASTMATH)


@njit(cache=True)
def coincident_direction(vert, s, id_i, ids, order, bsrc, bwall, walls, dom_lo, dom_hi):
    """The unit pair direction e_ij used when x_i = x_j (r_ij below 1e-12 h).

    ``s`` is a neighbour-list entry. Two grains: +-e_0 by id, so that the pair forces
    stay antisymmetric. A grain on a wall (on its own ghost) or on a bottom particle:
    the wall's normal into the domain, or up.
    """
    if s >= 0:
        return (1.0 if id_i > ids[order[s]] else -1.0), 0.0, 0.0
    j = -1 - s
    if bsrc[j] == BOTTOM:
        ax = vert
        sgn = 1.0
    else:
        ax = int(walls[bwall[j], W_AXIS])
        mid = 0.5 * (dom_lo[ax] + dom_hi[ax])
        sgn = 1.0 if mid > walls[bwall[j], W_POS] else -1.0
    return (sgn if ax == 0 else 0.0), (sgn if ax == 1 else 0.0), (sgn if ax == 2 else 0.0)
