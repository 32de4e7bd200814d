"""Slow, plain references of the compiled passes, for tests on small inputs.

Everything here is O(N^2) numpy/Python written for clarity, straight from docs/model.md:
density summation (10), EOS (5), bottom-pressure extrapolation, mirror ghosts, the
pressure and dissipation accelerations (11), friction, density by continuity with exact
pair increments (finding 5), and one kick-drift-kick step. The compiled stepper must
agree with it to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine import stepper as st
from ..engine.bottom import BOTTOM_FIT_SPREAD
from ..engine.continuity import CONTINUITY
from ..engine.effects.mirror_walls import WALL_ROUND_OFF
from ..engine.eos import density_from_pressure, pressure_reference
from ..engine.kernels import SUPPORT, SUPPORT_TOL, kernel_df, kernel_f


def _kf(kind, dim, q):
    return kernel_f.py_func(kind, dim, q)


def _kdf(kind, deriv, dim, q, doh):
    return kernel_df.py_func(kind, deriv, dim, q, doh)


def continuity_kernel_reference(kind, deriv, dim, q, d_over_h):
    """sigma_D f_c(q) = -integral_q^R sigma_D f'(q') dq' (0 beyond R): the kernel whose
    derivative is the chosen dW/dr, by Gauss-Legendre quadrature between the kernels'
    breakpoints (q = 1, 2), exact for their polynomial pieces."""
    R = SUPPORT[kind]
    if q >= R:
        return 0.0
    nodes, weights = np.polynomial.legendre.leggauss(8)
    edges = [q] + [b for b in (1.0, 2.0) if q < b < R] + [R]
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        for t, w in zip(nodes, weights):
            total += 0.5 * (b - a) * w * _kdf(kind, deriv, dim, 0.5 * (a + b) + 0.5 * (b - a) * t, d_over_h)
    return -total


def continuity_density_reference(sim, x_old, x_new, rho_old, brho_bottom_old, walls_old, walls_new):
    """rho^{n+1} of docs/model.md finding 5, pair by pair over the union of the old and new
    neighbours: rho_i (1 + sum_j (m / rho_j) [W_c(r_new) - W_c(r_old)]), a pair booking
    W_c only at the ends where it exists and is inside the support. Bottom particles
    are fixed, with ``brho_bottom_old``; a ghost is the pair (source grain, wall), with
    its source's old density, existing at a time when its source is within H of that
    wall (``walls_old`` / ``walls_new``)."""
    spec = sim.spec
    prm = sim.params
    n, dim = x_new.shape
    h, H, m = prm[st.P_H], prm[st.P_SUPPORT], prm[st.P_MASS]
    doh = prm[st.P_D] / h
    H2 = H * H * (1 + 2 * SUPPORT_TOL)

    def wc(xa, xb):
        r2 = ((xa - xb) ** 2).sum()
        if r2 > H2:
            return 0.0
        return continuity_kernel_reference(spec.kernel, spec.derivative, dim, math.sqrt(r2) / h, doh) / h**dim

    def images(x, walls):
        return {(g[2], g[3]): g[0] for g in ghosts_reference(x, np.zeros_like(x), walls, H)}

    old_g = images(x_old, walls_old) if spec.walls else {}
    new_g = images(x_new, walls_new) if spec.walls else {}
    bottom = sim.bottom if spec.bottom else np.zeros((0, dim))
    rho = np.zeros(n)
    for i in range(n):
        tot = 0.0
        for j in range(n):
            if j != i:
                tot += m / rho_old[j] * (wc(x_new[i], x_new[j]) - wc(x_old[i], x_old[j]))
        for k in range(bottom.shape[0]):
            tot += m / brho_bottom_old[k] * (wc(x_new[i], bottom[k]) - wc(x_old[i], bottom[k]))
        for key in set(old_g) | set(new_g):
            w_new = wc(x_new[i], new_g[key]) if key in new_g else 0.0
            w_old = wc(x_old[i], old_g[key]) if key in old_g else 0.0
            tot += m / rho_old[key[0]] * (w_new - w_old)
        rho[i] = rho_old[i] * (1.0 + tot)
    return rho


def ghosts_reference(x, v, walls, H):
    """Mirror images (position, velocity, source index, wall index) of grains within H."""
    dim = x.shape[1]
    out = []
    for i in range(x.shape[0]):
        for w in range(walls.shape[0]):
            if walls[w, st.W_ACTIVE] == 0.0:
                continue
            ax = int(walls[w, st.W_AXIS])
            pos = walls[w, st.W_POS]
            if abs(x[i, ax] - pos) <= H and x[i, dim - 1] >= walls[w, st.W_YLOW]:
                gx = x[i].copy()
                gv = v[i].copy()
                gx[ax] = 2 * pos - x[i, ax]
                gv[ax] = 2 * walls[w, st.W_VEL] - v[i, ax]
                out.append((gx, gv, i, w))
    return out


def bottom_pressure_reference(x, p, bottom, d, window):
    """Least-squares line p(y) through the grains within 0.75 d horizontally and
    0 < y - y_b <= window above each bottom particle, evaluated at y_b (cut at 0); its
    slope scaled down when the heights spread less than BOTTOM_FIT_SPREAD d."""
    dim = x.shape[1]
    out = np.zeros(bottom.shape[0])
    for b in range(bottom.shape[0]):
        sel = []
        for i in range(x.shape[0]):
            dy = x[i, dim - 1] - bottom[b, dim - 1]
            if not (0 < dy <= window):
                continue
            if all(abs(x[i, a] - bottom[b, a]) <= 0.75 * d + 1e-12 * d for a in range(dim - 1)):
                sel.append(i)
        if not sel:
            continue
        ys = x[sel, dim - 1] - bottom[b, dim - 1]
        ps = p[sel]
        n = len(sel)
        if n >= 2 and ys.var() > 1e-12 * d * d:
            slope = np.cov(ys, ps, bias=True)[0, 1] / ys.var()
            slope *= min(1.0, ys.var() / (BOTTOM_FIT_SPREAD * d) ** 2)  # well-conditioned (bottom.py)
            val = ps.mean() - slope * ys.mean()
        else:
            val = ps.mean()
        out[b] = max(val, 0.0)
    return out


def forces_reference(sim, x=None, v=None, rho=None, p=None):
    """Densities, pressures and accelerations of ``sim``'s grains, the slow way.

    Uses sim's spec, params, walls and bottom particles. ``rho``/``p`` given means the
    density is frozen (as with params[P_FROZEN_DENSITY] = 1). Returns (rho, p, a).
    """
    spec = sim.spec
    prm = sim.params
    x = np.array(sim.x if x is None else x, dtype=np.float64)
    v = np.array(sim.v if v is None else v, dtype=np.float64)
    n, dim = x.shape
    h, H, m = prm[st.P_H], prm[st.P_SUPPORT], prm[st.P_MASS]
    rho0, c, gamma = prm[st.P_RHO0], prm[st.P_C], prm[st.P_GAMMA]
    mu, eps = prm[st.P_MU], prm[st.P_EPS]
    d = prm[st.P_D]
    H2 = H * H * (1 + 2 * SUPPORT_TOL)
    kind, deriv = spec.kernel, spec.derivative
    ghosts = ghosts_reference(x, v, sim.walls, H) if spec.walls else []
    bottom = sim.bottom if spec.bottom else np.zeros((0, dim))
    # boundary set: bottom particles then ghosts
    bpos = [bottom[k] for k in range(bottom.shape[0])] + [g[0] for g in ghosts]
    bvel = [np.zeros(dim) for _ in range(bottom.shape[0])] + [g[1] for g in ghosts]
    bpos = np.array(bpos).reshape(-1, dim)
    bvel = np.array(bvel).reshape(-1, dim)
    nb = bottom.shape[0]
    if rho is None:
        rho = np.zeros(n)
        for i in range(n):
            s = 0.0
            for j in range(n):
                r2 = ((x[i] - x[j]) ** 2).sum()
                if r2 <= H2:
                    s += _kf(kind, dim, math.sqrt(r2) / h)
            for j in range(bpos.shape[0]):
                r2 = ((x[i] - bpos[j]) ** 2).sum()
                if r2 <= H2:
                    s += _kf(kind, dim, math.sqrt(r2) / h)
            rho[i] = m * s / h**dim
        p = pressure_reference(rho, rho0, c, gamma)
    else:
        rho = np.array(rho, dtype=np.float64)
        p = np.array(p, dtype=np.float64)
    brho = np.zeros(bpos.shape[0])
    bp = np.zeros(bpos.shape[0])
    if spec.bottom:
        bp[:nb] = bottom_pressure_reference(x, p, bottom, d, prm[st.P_BOTTOM_WINDOW])
        brho[:nb] = [density_from_pressure.py_func(q, rho0, c * c, gamma) for q in bp[:nb]]
    for k, g in enumerate(ghosts):
        brho[nb + k] = rho[g[2]]
        bp[nb + k] = p[g[2]]
    a = np.zeros((n, dim))
    tiny2 = (1e-12 * h) ** 2
    dom_mid = 0.5 * (sim.dom_lo + sim.dom_hi)

    mu_f, mu_w = prm[st.P_FRICTION], prm[st.P_WALL_FRICTION]
    guard_dt = st.FRICTION_STIFF_GUARD * prm[st.P_CU] * d / c

    def pair(i, xj, vj, rhoj, pj, direction_if_coincident, mu_p=0.0, v_rigid=None):
        e = x[i] - xj
        r2 = (e * e).sum()
        if r2 > H2:
            return np.zeros(dim)
        if r2 <= tiny2:
            r = 0.0
            e = direction_if_coincident
        else:
            r = math.sqrt(r2)
            e = e / r
        dwdr = _kdf(kind, deriv, dim, r / h, d / h) / h ** (dim + 1)
        f = (p[i] + pj) / (rho[i] * rhoj)  # docs/model.md (11), consistent reading
        fd = 0.0
        if spec.dissipation:
            vdx = ((v[i] - vj) * e).sum() * r
            if vdx < 0:
                fd = -mu * h * c * vdx / (0.5 * (rho[i] + rhoj) * (r2 + eps * h * h))
        out = -m * dwdr * (f + fd) * e
        if spec.friction:
            # regularised Coulomb friction (stepper.py docstring), bounded by mu_p |a_n|
            a_n = abs(m * dwdr * f)
            u = v[i] - (vj if v_rigid is None else v_rigid)
            ut = u - (u @ e) * e
            reg = max(np.linalg.norm(ut), prm[st.P_SLIP_SPEED], mu_p * a_n * guard_dt)
            out = out - mu_p * a_n * ut / reg
        return out

    if spec.pressure:
        for i in range(n):
            for j in range(n):
                if j == i:
                    continue
                e0 = np.zeros(dim)
                e0[0] = 1.0 if sim.ids[i] > sim.ids[j] else -1.0
                a[i] += pair(i, x[j], v[j], rho[j], p[j], e0, mu_f)
            for k in range(bpos.shape[0]):
                e0 = np.zeros(dim)
                v_rigid = np.zeros(dim)  # the wall's velocity (friction): 0 for the bottom row
                if k < nb:
                    e0[dim - 1] = 1.0
                else:
                    w = ghosts[k - nb][3]
                    ax = int(sim.walls[w, st.W_AXIS])
                    e0[ax] = 1.0 if dom_mid[ax] > sim.walls[w, st.W_POS] else -1.0
                    v_rigid[ax] = sim.walls[w, st.W_VEL]
                a[i] += pair(i, bpos[k], bvel[k], brho[k], bp[k], e0, mu_w, v_rigid)
    if spec.gravity:
        a += prm[st.P_G0 : st.P_G0 + dim]
    return rho, p, a


def _reflect_round_off_crossings(sim, x_old, x, v):
    """A grain that crossed a wall at rest by at most WALL_ROUND_OFF d in the drift (or lay
    on it and is now just outside the domain) is put at its mirror image with its normal
    velocity reversed (effects/mirror_walls.crossed_a_wall); in place."""
    tol = WALL_ROUND_OFF * sim.params[st.P_D]
    for w in sim.walls:
        if w[st.W_ACTIVE] == 0.0 or w[st.W_VEL] != 0.0:
            continue
        ax, pos = int(w[st.W_AXIS]), w[st.W_POS]
        for i in range(x.shape[0]):
            if x[i, -1] < w[st.W_YLOW] or abs(x[i, ax] - pos) > tol:
                continue
            off = x[i, ax] < sim.dom_lo[ax] or x[i, ax] > sim.dom_hi[ax]
            if (x_old[i, ax] - pos) * (x[i, ax] - pos) < 0.0 or off:
                x[i, ax] = 2.0 * pos - x[i, ax]
                v[i, ax] = -v[i, ax]


def kdk_step_reference(sim):
    """One kick-drift-kick step of ``sim``'s current state (forces already evaluated;
    walls at rest, the gate not opening within the step).

    Returns (x, v, rho, p, a, dt) after the step; does not modify ``sim``.
    """
    prm = sim.params
    x = sim.x.astype(np.float64).copy()
    v = sim.v.astype(np.float64).copy()
    a = sim.a.astype(np.float64).copy()
    vmax = np.sqrt((v * v).sum(axis=1)).max()
    dt = prm[st.P_CU] * prm[st.P_D] / (prm[st.P_C] + vmax)
    v = v + 0.5 * dt * a
    x_old = x
    x = x + dt * v
    _reflect_round_off_crossings(sim, x_old, x, v)
    t_new = sim.time + dt
    if sim.spec.density == CONTINUITY:
        rho = continuity_density_reference(sim, x_old, x, sim.rho.astype(np.float64), sim.brho[: sim.n_fixed],
                                           sim.walls, sim.walls)  # fmt: skip
        p = pressure_reference(rho, prm[st.P_RHO0], prm[st.P_C], prm[st.P_GAMMA])
        rho, p, a = forces_reference(sim, x, v, rho, p)
    else:
        rho, p, a = forces_reference(sim, x, v)
    v = v + 0.5 * dt * a
    if sim.spec.relaxation and t_new <= prm[st.P_RELAX_UNTIL]:
        v = v * math.exp(-prm[st.P_RELAX_RATE] * dt)
    return x, v, rho, p, a, dt
from .contact_pass_reference import engine_contact_reference as contact_pass_reference  # noqa: E402,F401


def wall_correction_reference(x, rho, p, bx, brho, bp, m, h, kind, deriv, d_over_h, min_det=0.1, adami=None,
                              adami_bottom=True, adami_walls=False):  # fmt: skip
    """Plain reference of effects/wall_correction.corrected_pressure, every grain of a 2D
    set: (applied [n] bool, a [n, 2], q [n, 2]) in m/s^2. Neighbours: the other grains and
    the boundary particles (bx, brho, bp) within the support; grad_i W_ij = W'(r) x_ij / r;
    M_i = sum_j V_j grad W (x) (x_j - x_i), solved with numpy (not the closed form),
    a_i = -(M_i^-1 sum_j V_j (P_j - P_i) grad W + 2 P_i sum_j V_j grad W) / rho_i;
    q_i = -sum_j m (P_i + P_j)/(rho_i rho_j) grad W (11). ``adami``: (n_fixed, g [2],
    rho0, c^2) -- the first n_fixed boundary particles take P_i + rho_i g.(x_b - x_i)
    (>= 0) and rho0 + P/c^2 per pair (EOS 5 with gamma = 1); ``adami_bottom`` False leaves
    them as given, ``adami_walls`` True does the same for the other boundary particles
    (the mirror ghosts)."""
    x = np.asarray(x, dtype=np.float64)
    pts = np.concatenate([x, np.asarray(bx, dtype=np.float64).reshape(-1, 2)])
    rho_all = np.concatenate([rho, brho]).astype(np.float64)
    p_all = np.concatenate([p, bp]).astype(np.float64)
    n = len(x)
    H = SUPPORT[kind] * h
    applied = np.zeros(n, dtype=bool)
    a = np.zeros((n, 2))
    q = np.zeros((n, 2))
    for i in range(n):
        M = np.zeros((2, 2))
        S = np.zeros(2)
        R = np.zeros(2)
        cnt = 0
        for j in range(len(pts)):
            if j == i:
                continue
            dx = x[i] - pts[j]
            r = math.hypot(*dx)
            if r > H * (1.0 + SUPPORT_TOL) or r == 0.0:
                continue
            gw = _kdf(kind, deriv, 2, r / h, d_over_h) / h**3 * dx / r
            if not gw.any():
                continue
            cnt += 1
            pj, rj = p_all[j], rho_all[j]
            if adami is not None and ((adami_bottom and n <= j < n + adami[0]) or (adami_walls and j >= n + adami[0])):
                pj = max(0.0, p[i] + rho[i] * float(np.dot(adami[1], pts[j] - x[i])))
                rj = adami[2] + pj / adami[3]
            vj = m / rj
            M += vj * np.outer(gw, -dx)
            S += vj * (pj - p[i]) * gw
            R += vj * gw
            q[i] -= m * (p[i] + pj) / (rho[i] * rj) * gw
        if cnt < 3 or abs(np.linalg.det(M)) < min_det:
            continue
        applied[i] = True
        a[i] = -(np.linalg.solve(M, S) + 2.0 * p[i] * R) / rho[i]
    return applied, a, q


def bottom_excess_reference(x, rho, p, bottom, brho, bp, m, h, kind, deriv, d_over_h, continuity=False):
    """The bottom row's share of each grain's pressure acceleration beyond the gradient of
    the internal energy (effects/bottom_particles.py), every grain-bottom pair inside the
    support: -m [(P_i + P_b)/(rho_i rho_b) - P_i/rho_i^2] dW/dr e_ib (summation), or
    -m P_b/(rho_i rho_b) dW/dr e_ib (continuity). Returns shape (n, dim)."""
    n, dim = x.shape
    H = SUPPORT[kind] * h
    out = np.zeros((n, dim))
    for i in range(n):
        for b in range(bottom.shape[0]):
            e = x[i] - bottom[b]
            r = float(np.sqrt(e @ e))
            if r * r > H * H * (1.0 + 2.0 * SUPPORT_TOL) or r <= 1e-12 * h:
                continue
            dwdr = _kdf(kind, deriv, dim, r / h, d_over_h) / h ** (dim + 1)
            if continuity:
                f = bp[b] / (rho[i] * brho[b])
            else:
                f = (p[i] + bp[b]) / (rho[i] * brho[b]) - p[i] / rho[i] ** 2
            out[i] -= m * f * dwdr * e / r
    return out


# issue 13's energy-budget passes (effects/pressure.py, effects/gate.py): their own module
from .budget_reference import gate_removal_energy_reference, pair_form_excess_reference  # noqa: E402,F401
from .budget_reference import wall_sites_work_reference  # noqa: E402,F401
