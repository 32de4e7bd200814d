"""The integrator, written once: the two kick loops of a step (first half kick with the
drift and its checks; second half kick with relaxation and max |u|^2 for the next CFL
step), the half kick of one grain with the energy bookings of the effects' force shares,
and max |u|^2 (stepper.py; benchmarks/_passes.py times the same loops).

The loops are numba ``inline="always"``: their IR is inlined into the caller (the time
loop, or a pass driver) before numba turns ``prange`` into a parallel loop, so they are
parallel loops of the parallel stepper and plain loops of its serial twin, and the
structural tuple ``KS`` (:func:`kick_structure`: literal constants of the caller's
closure) reaches the loop bodies as constants (disabled terms leave no code). Per step,
not per grain, so the argument copies of numba's inlining cost nothing measurable
(unlike forces.grain_forces: its docstring).
"""

from __future__ import annotations

from .effects.mirror_walls import crossed_a_wall
from .jit import njit, prange
from .layout import NONFINITE, OK, OUT_OF_DOMAIN, THROUGH_WALL, booked_shares


def kick_structure(spec):
    """KS, the kick loops' structural constants: (DIM, VERT, NB booked force shares,
    walls on, relaxation on)."""
    return (spec.dim, spec.dim - 1, len(booked_shares(spec)), spec.walls, spec.relaxation)


@njit(cache=True, inline="always")
def kick_component(v, a, books, nb, i, k, dt, m):
    """Half kick u_ik += a_ik dt/2, and the work [J] of each of the ``nb`` booked force
    shares over it, m share_ik u_avg dt/2 with u_avg the mean velocity of the half step
    (six values, zero beyond nb: the booked tuple is padded to layout.MAX_BOOKS)."""
    vavg = v[i, k] + 0.25 * a[i, k] * dt
    w0 = m * books[0][i, k] * vavg * 0.5 * dt if nb > 0 else 0.0
    w1 = m * books[1][i, k] * vavg * 0.5 * dt if nb > 1 else 0.0
    w2 = m * books[2][i, k] * vavg * 0.5 * dt if nb > 2 else 0.0
    w3 = m * books[3][i, k] * vavg * 0.5 * dt if nb > 3 else 0.0
    w4 = m * books[4][i, k] * vavg * 0.5 * dt if nb > 4 else 0.0
    w5 = m * books[5][i, k] * vavg * 0.5 * dt if nb > 5 else 0.0
    v[i, k] += 0.5 * dt * a[i, k]
    return w0, w1, w2, w3, w4, w5


@njit(cache=True, inline="always")
def kick_drift(KS, n, x, v, a, books, dt, m, walls, wall_tol, dom_lo, dom_hi, x_ref, flag):
    """The first half kick of every grain (u += a dt/2, booking the work of each force
    share, :func:`kick_component`), then its drift x += u dt [m] with the checks (a
    status code per grain in ``flag``: a wall crossed, a non-finite value, the domain
    left; a crossing of a wall at rest by at most ``wall_tol`` [m] is reflected,
    effects/mirror_walls.crossed_a_wall) and its displacement since the neighbour
    list's last rebuild (``x_ref``). Returns (w0 .. w5 [J], the number of grains
    flagged, the largest displacement^2 [m^2])."""
    DIM, VERT, NB, WALLS, _RELAX = KS
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    w3 = 0.0
    w4 = 0.0
    w5 = 0.0
    n_bad = 0
    disp2 = 0.0
    for i in prange(n):
        for k in range(DIM):
            c0, c1, c2_, c3, c4, c5 = kick_component(v, a, books, NB, i, k, dt, m)
            w0 += c0
            w1 += c1
            w2 += c2_
            w3 += c3
            w4 += c4
            w5 += c5
        code = OK
        for k in range(DIM):
            xo = x[i, k]
            x[i, k] = xo + dt * v[i, k]
        if WALLS:
            if crossed_a_wall(x, v, i, dt, walls, VERT, wall_tol, dom_lo, dom_hi):
                code = THROUGH_WALL
        for k in range(DIM):
            xk = x[i, k]
            if not (xk == xk) or not (v[i, k] == v[i, k]) or abs(xk) > 1e300:
                code = NONFINITE
            elif xk < dom_lo[k] or xk > dom_hi[k]:
                if code == OK:
                    code = OUT_OF_DOMAIN
        flag[i] = code
        if code != OK:
            n_bad += 1
        # the grain's displacement since the neighbour list's last rebuild
        d2 = 0.0
        for k in range(DIM):
            d2 += (x[i, k] - x_ref[i, k]) ** 2
        disp2 = max(disp2, d2)
    return w0, w1, w2, w3, w4, w5, n_bad, disp2


@njit(cache=True, inline="always")
def kick_relax(KS, n, v, a, books, dt, m, relax_on, fac):
    """The second half kick of every grain (:func:`kick_component`), then, with
    relaxation compiled in and ``relax_on``, u *= fac (effects/relaxation.py), and
    |u|^2. Returns (w0 .. w5 [J], the kinetic energy the factor removed [J], max |u|^2
    [m^2/s^2]); each sum is its own reduction."""
    DIM, VERT, NB, WALLS, RELAX = KS
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    w3 = 0.0
    w4 = 0.0
    w5 = 0.0
    removed = 0.0
    vmax2 = 0.0
    for i in prange(n):
        s2 = 0.0
        for k in range(DIM):
            c0, c1, c2_, c3, c4, c5 = kick_component(v, a, books, NB, i, k, dt, m)
            w0 += c0
            w1 += c1
            w2 += c2_
            w3 += c3
            w4 += c4
            w5 += c5
            if RELAX:
                if relax_on:
                    removed += 0.5 * m * v[i, k] * v[i, k] * (1.0 - fac * fac)
                    v[i, k] *= fac
            s2 += v[i, k] * v[i, k]
        vmax2 = max(vmax2, s2)
    return w0, w1, w2, w3, w4, w5, removed, vmax2


@njit(cache=True, inline="always")
def store(out, i, dim, c0, c1, c2):
    """out[i] = (c0, c1, c2)[:dim]."""
    out[i, 0] = c0
    if dim > 1:
        out[i, 1] = c1
    if dim > 2:
        out[i, 2] = c2


@njit(cache=True, inline="always")
def book(acc, nb, s0, s1, s2, s3, s4, s5, w0, w1, w2, w3, w4, w5):
    """acc[s_b] += w_b for the nb booked force shares (kick_component)."""
    if nb > 0:
        acc[s0] += w0
    if nb > 1:
        acc[s1] += w1
    if nb > 2:
        acc[s2] += w2
    if nb > 3:
        acc[s3] += w3
    if nb > 4:
        acc[s4] += w4
    if nb > 5:
        acc[s5] += w5


@njit(cache=True)
def max_speed2(v, n):
    """max_i |u_i|^2 over the first ``n`` rows of ``v`` (exact: a max has no round-off)."""
    vmax2 = 0.0
    for i in prange(n):
        s2 = 0.0
        for k in range(v.shape[1]):
            s2 += v[i, k] * v[i, k]
        vmax2 = max(vmax2, s2)
    return vmax2


@njit(cache=True)
def first_bad(flag, n, prefer):
    """The first grain whose code is ``prefer`` (a code other than OK = 0), else the
    first with any code other than OK; -1 if none."""
    if prefer != 0:
        for i in range(n):
            if flag[i] == prefer:
                return i
    for i in range(n):
        if flag[i] != 0:
            return i
    return -1


@njit(cache=True)
def stop(bad, flag, ids, status, clock, t, step):
    """Record why the run stops (status: code, step, grain id) and where (clock); the code."""
    code = flag[bad]
    status[0] = code
    status[1] = step
    status[2] = ids[bad]
    clock[0] = t
    clock[1] = step
    return code
