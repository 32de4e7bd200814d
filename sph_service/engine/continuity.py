"""Density by continuity, each pair's increment integrated exactly over the step.

docs/model.md, finding 5 (second variant). The continuity form paired with the momentum
equation (11),

    d rho_i / dt = rho_i sum_j (m_j / rho_j) u_ij . grad_i W_ij,

makes the semi-discrete system conservative for *any* radial derivative dW/dr: the
power the pressure forces put into the grains is exactly the rate at which the
internal energy sum_i m e(rho_i) grows. The gradient it uses must be that of the
momentum equation, and dW/dr is the derivative of another kernel W_c,

    W_c(q) = - integral_q^R (dW/dq') dq'   inside the support,  0 outside,

so that u_ij . grad_i W_ij = d W_c(r_ij) / dt. For the paper's composite derivative
(eq. 15) with a = d/h this is

    W_c = (9 B_D / (4 h^D)) [a^2 (1 - q) + (2/3 - a) (1 - q^2)]

-- at h = d, W_c = (3 B_2 / (4 h^2)) (1 - q)(2 - q) in 2D, about 3.6 W near contact.
For the analytic derivative W_c = W; for Mueller's kernel (poly6 density, spiky
gradient) W_c is the spiky kernel.

**Exact pair increments.** Over a drift the positions move on straight lines, so the
integral of u_ij . grad W_ij dt over the step is W_c(r_new) - W_c(r_old) exactly, and

    rho_i^{n+1} = rho_i^n [1 + sum_j (m_j / rho_j^n) (W_c(r_ij^{n+1}) - W_c(r_ij^n))],

the sum running over the union of the old and the new neighbours (a pair entering or
leaving the support mid-step books only the part inside it, which W_c = 0 outside
does by itself). Since W_c vanishes outside the support, the sum splits into two
ordinary neighbour sums, each over one time's neighbours only:

    S_i^new = sum_j (m_j / rho_j^n) W_c(r_ij^{n+1}),   T_i^n = sum_j (m_j / rho_j^n) W_c(r_ij^n),

and rho_i^{n+1} = rho_i^n (1 + S_i^new - T_i^n). T^n is computed in the previous
force evaluation, over that time's neighbour list; S^new over the new one (the
stepper's neighbour list). The stepper sums both inside its pair loops, pair after
pair: S^new in the density pass as it walks the list (pairs.pair_sums with
``advance``; the entries beyond the support add exact zeros), T in the force pass
(forces.grain_forces) -- so a pair that did not move books W_c - W_c = 0 (to round-off:
under the density pass's reassociation, jit.PAIR_FASTMATH, the two sums may add their
pairs in different orders), and
two passes over the pairs are saved (vs_pysph's tank, 1 thread, CPU time, one process:
density pass + :func:`continuity_density` 142 -> 134 ns per grain, force pass +
:func:`continuity_memory` 127 -> 118; load 3.7). Those two passes (four partial sums:
round-off against the stepper's) are what the tests compare the stepper with. Both
read each pair's W_c from the density pass
(pairs.pair_sums, ``nbr_w``): one square root and one W_c per pair and step, as the
force pass reuses the wide kernels' (dW/dr)/r.
Neither misses a pair, whatever the grains moved. T is part of the state
(``Simulation.cont_t``), permuted with the grains.

Boundary particles count as neighbours j: a bottom particle with the density of its
extrapolated pressure, a mirror ghost with its source grain's density; a ghost that
disappears (gate removed, grain away from the wall) books -W_c(r_old) like any pair
that leaves the support.

**Initial density** is the summation (10) at step 0; from the first step on the density
is a memory. A grain with no neighbour keeps its density (docs/model.md 5: above rho0 it
carries pressure into its next contact). A non-positive density (a step far too large)
is set to NaN so that the stepper's divergence check stops the run.
"""

from __future__ import annotations

import math

from .jit import njit, prange

from .eos import pressure
from .kernels import COMPOSITE, DERIV_COMPOSITE, MULLER, kernel_f, spline_sigma
from .twins import compile_twins

SUMMATION, CONTINUITY = 0, 1
DENSITY_MODES = {"summation": SUMMATION, "continuity": CONTINUITY}


@njit(cache=True)
def kernel_wc(kind, deriv, dim, q, d_over_h):
    """sigma_D f_c(q) with W_c(r) = kernel_wc / h^D: the kernel whose radial derivative
    is :func:`~sph_service.engine.kernels.kernel_df` (zero outside the support)."""
    if kind == COMPOSITE and deriv == DERIV_COMPOSITE:
        if q >= 1.0:
            return 0.0
        a = d_over_h
        return (9.0 * spline_sigma(dim) / 4.0) * (a * a * (1.0 - q) + (2.0 / 3.0 - a) * (1.0 - q * q))
    if kind == MULLER:
        # the spiky kernel, whose gradient Mueller et al. use for the forces
        if q >= 1.0:
            return 0.0
        sg = 2.0 if dim == 1 else (10.0 / math.pi if dim == 2 else 15.0 / math.pi)
        t = 1.0 - q
        return sg * t * t * t
    return kernel_f(kind, dim, q)


@njit(cache=True, inline="always")
def _wc_term(i, k, inv_s, brho, nbr, nbr_w):
    """Entry k of grain i's row: sigma f_c(q_ij) / rho_j (a grain s >= 0: times its
    1 / rho from ``inv_s``; a boundary particle -1 - j: divided by ``brho[j]``)."""
    s = nbr[i, k]
    if s >= 0:
        return nbr_w[i, k] * inv_s[s]
    return nbr_w[i, k] / brho[-1 - s]


@njit(cache=True, inline="always")
def _wc_sum(i, inv_s, brho, nbr, nbr_n, nbr_w):
    """sum_j sigma f_c(q_ij) / rho_j over grain i's neighbour list (the stepper's: the
    cell-ordered index s >= 0 of a grain, with ``inv_s`` = 1 / rho in cell order, or
    -1 - j for boundary particle j, with ``brho``), with each pair's sigma f_c(q_ij) =
    ``nbr_w[i, k]`` from the density pass (pairs.pair_sums; zero beyond the support).

    Written for the wide kernels' ~18 pairs a grain (vs_pysph's tank), where one sum
    added pair after pair, a division each, waited on the divider and on the chain of
    additions: a grain neighbour's 1 / rho_j is taken once per grain, not once per pair,
    and the entries are summed into four partial sums (entries k = 0, 1, 2, 3 mod 4),
    added at the end. Both change the sum by round-off only (tests/test_continuity.py
    against the pair-by-pair reference, 1e-12). The boundary particles (a few per grain
    near a wall) keep the division."""
    nn = nbr_n[i]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    k = 0
    while k + 3 < nn:
        a0 += _wc_term(i, k, inv_s, brho, nbr, nbr_w)
        a1 += _wc_term(i, k + 1, inv_s, brho, nbr, nbr_w)
        a2 += _wc_term(i, k + 2, inv_s, brho, nbr, nbr_w)
        a3 += _wc_term(i, k + 3, inv_s, brho, nbr, nbr_w)
        k += 4
    while k < nn:
        a0 += _wc_term(i, k, inv_s, brho, nbr, nbr_w)
        k += 1
    return (a0 + a1) + (a2 + a3)


def _continuity_start(n, rho, inv_old_s, order, brho, bsrc, n_fixed, n_b):
    """Before the density pass that advances the density by continuity (pairs.pair_sums
    with ``advance``): 1 / the start-of-step densities in cell order (``inv_old_s``), and
    the ghosts' ``brho`` set to their sources' density at the start of the step
    (:func:`continuity_density`'s first two loops)."""
    for s in prange(n):
        inv_old_s[s] = 1.0 / rho[order[s]]
    for k in range(n_fixed, n_b):
        brho[k] = rho[bsrc[k]]


def _continuity_density(n, m, dim, rho0, c2, gamma, h, rho, p, cont_t, rs, irs, ps, inv_old_s, order, nbr, nbr_n, nbr_w,
                        brho, bsrc, n_fixed, n_b):  # fmt: skip
    """rho^{n+1} = rho^n (1 + S^new - T^n) at the new positions, then P (5).

    ``order[s]``: the grain at cell position s; ``nbr``, ``nbr_n``, ``nbr_w``: the
    neighbour list and each pair's sigma f_c(q) at the new positions. Reads ``rho``
    (start of the step), ``cont_t`` (T^n) and the bottom particles' ``brho`` (start of
    the step); sets the ghosts' ``brho`` to their sources' density at the start of the
    step; writes ``rho``, ``p`` and their cell-ordered copies ``rs``, ``irs`` (1/rho),
    ``ps``. ``inv_old_s`` is scratch (1 / the start-of-step densities, in cell order).
    (The stepper sums S^new in its density pass: module docstring.)
    """
    for s in prange(n):
        inv_old_s[s] = 1.0 / rho[order[s]]
    for k in range(n_fixed, n_b):
        brho[k] = rho[bsrc[k]]
    scale = m / h**dim
    for si in prange(n):
        i = order[si]
        s_new = scale * _wc_sum(i, inv_old_s, brho, nbr, nbr_n, nbr_w)
        r = rho[i] * (1.0 + s_new - cont_t[i])
        if not (r > 0.0):
            r = math.nan
        rho[i] = r
        p[i] = pressure(r, rho0, c2, gamma)
        rs[si] = r
        irs[si] = 1.0 / r
        ps[si] = p[i]


def _continuity_memory(n, m, dim, h, cont_t, irs, order, nbr, nbr_n, nbr_w, brho):
    """T_i = sum_j (m / rho_j) W_c(r_ij) at the current positions and densities (``irs``
    = 1 / rho in cell order, as the density pass or the continuity density leaves it;
    boundary densities ``brho`` already set; W_c of each pair in ``nbr_w``): the next
    step's old sum. (The stepper sums it in its force pass: module docstring.)"""
    scale = m / h**dim
    for si in prange(n):
        i = order[si]
        cont_t[i] = scale * _wc_sum(i, irs, brho, nbr, nbr_n, nbr_w)


# each pass compiled for numba's threads and as a serial twin (twins.py, with the
# parallel bodies' error model); the stepper calls the one that matches its own
# compilation
continuity_density, continuity_density_serial = compile_twins(_continuity_density)
continuity_memory, continuity_memory_serial = compile_twins(_continuity_memory)
continuity_start, continuity_start_serial = compile_twins(_continuity_start)
