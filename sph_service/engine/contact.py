"""The contact pass of one grain (effects rotation, tangential_spring,
rolling_resistance, restitution; docs/contact.md sec. 9).

Run by the stepper after the force pass, over the same compact list of the pairs within
H (pairs.pair_sums), only when a contact effect is named (compile-time switches; nothing
of it is compiled otherwise).
For every listed pair inside the support H (r_ij < H) it evaluates the normal force
of the contact laws, the SPH pressure pair force of (11),

    F_n,ij = m^2 (P_i + P_j)/(rho_i rho_j) |dW/dr(r_ij)|   (> 0: repulsive),

and then, as the scene names them, the tangential spring with its Coulomb cap, the
rolling spring-dashpot and the normal dashpot (effects/contact_laws.py): the springs
and rolling torques in a first pass over the grains, the dashpots in a second, which
reads every grain's acceleration of the step without them (a copy) so that the dashpot
takes the pair's normal rate at the end of the kick-drift-kick step, implicit in its own
force, not the half-step rate (docs/contact.md sec. 3). Grain i
writes only its own accelerations, angular accelerations and its own row of the
contact table (keyed by grain ids, effects/contact_history.py): gather-only, so the
``prange`` over grains needs no atomics. Each law's work over the step is returned
for the energy budget (each grain-grain pair is evaluated twice, by i and by j, with
bit-for-bit opposite results: it is counted with weight 1/2; a pair with a boundary
particle once). The plain reference is
:func:`sph_service.testing.contact_pass_reference.engine_contact_reference`.
"""

from __future__ import annotations

import math

import numpy as np
from .jit import njit, prange

from .effects.contact_history import MAX_WALLS, is_bottom_key, mirror_key, prune, touch
from .effects.contact_laws import contact_torque, contact_velocity, normal_dashpot_implicit, rolling_resistance
from .effects.contact_laws import tangential_spring
from .effects.friction import boundary_rigid_velocity
from .effects.mirror_walls import BOTTOM, W_AXIS, W_POS
from .effects.rotation import spin_kick
from .kernels import kernel_df
from .pairs import row3
from .layout import ACC_DASHPOT, ACC_ROLLING, ACC_TANGENTIAL, P_ETA_R, P_KAPPA_T, P_MU_R, P_MU_T, P_MU_T_WALL
from .layout import P_C, P_D, P_H, P_MASS, P_P_N, P_SUPPORT, P_ZETA_N, P_ZETA_T
from .twins import compile_twins

#: lattice factor of the equivalent normal stiffness k_eq = BETA m c_s^2 / d^2
#: (effects/dashpot_calibration.BETA: 2D hexagonal 2/sqrt 3, 3D face-centred 3/(2 sqrt 2))
BETA_2D = 2.0 / math.sqrt(3.0)
BETA_3D = 3.0 / (2.0 * math.sqrt(2.0))


@njit(cache=True)
def inertia_of(m, d, dim):
    """Moment of inertia [kg m^2] (2D: per metre): solid disc m d^2/8, solid sphere m d^2/10."""
    return m * d * d / 8.0 if dim <= 2 else m * d * d / 10.0


@njit(cache=True)
def contact_constants(m, c, d, H, dim, rot, kappa_t, zeta_t, mu_r, eta_r):
    """The dimensional constants of the laws from the dimensionless parameters:
    (I, k_t, gamma_t grain-grain, gamma_t wall, k_r grain-grain, k_r wall, c_r
    grain-grain, c_r wall, R_r grain-grain, R_r wall) (docs/contact.md 5-6).

    k_eq = BETA m c_s^2/d^2; k_t = kappa_t k_eq; gamma_t = 2 zeta_t sqrt(m_t k_t) with
    m_t = (1/m_i + 1/m_j + a^2/I_i + a^2/I_j)^-1, a = d/2 (rotation terms only with
    rotation; a wall has infinite mass); R_r = d/4 between grains (and against a
    bottom particle, a fixed disc: contact_grain), d/2 against a wall;
    k_r = 2.25 mu_r^2 R_r^2 k_eq (Ai et al. 2011); c_r = eta_r 2 sqrt(I_r k_r),
    I_r = [1/(I_i + m r_i^2) + 1/(I_j + m r_j^2)]^-1, r = d/2."""
    beta = BETA_2D if dim <= 2 else BETA_3D
    k_eq = beta * m * c * c / (d * d)
    inertia = inertia_of(m, d, dim)
    a2 = 0.25 * d * d
    rot_term = a2 / inertia if rot else 0.0
    m_t_gg = 1.0 / (2.0 / m + 2.0 * rot_term)
    m_t_gw = 1.0 / (1.0 / m + rot_term)
    k_t = kappa_t * k_eq
    g_gg = 2.0 * zeta_t * math.sqrt(m_t_gg * k_t)
    g_gw = 2.0 * zeta_t * math.sqrt(m_t_gw * k_t)
    rr_gg = 0.25 * d
    rr_gw = 0.5 * d
    kr_gg = 2.25 * mu_r * mu_r * rr_gg * rr_gg * k_eq
    kr_gw = 2.25 * mu_r * mu_r * rr_gw * rr_gw * k_eq
    i_one = inertia + m * a2
    cr_gg = eta_r * 2.0 * math.sqrt(0.5 * i_one * kr_gg)
    cr_gw = eta_r * 2.0 * math.sqrt(i_one * kr_gw)
    return inertia, k_t, g_gg, g_gw, kr_gg, kr_gw, cr_gg, cr_gw, rr_gg, rr_gw


@njit(cache=True, error_model="numpy")  # LLVM inlines it (not numba's inline: forces.py's docstring)
def spin3(dim, omega, i):
    """Grain i's angular velocity as a 3-vector [rad/s]: omega[i] in 3D, (0, 0, omega_z)
    in 2D (a disc spins about the normal to the plane)."""
    if dim == 3:
        return omega[i, 0], omega[i, 1], omega[i, 2]
    return 0.0, 0.0, omega[i, 0]


@njit(cache=True)
def contact_grain(i, CS, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, bp, brho, bsrc, bwall, walls, order, nbr, nbr_n,
                  grains_rot, table, pass_id, dt, CC, a_all):  # fmt: skip
    """Grain i's contact forces: adds them to a[i] and its angular acceleration to
    alpha[i] (grains_rot = (a, omega, alpha)), updates row i of the table (keys,
    count, spring, roll, stamp, cstate; cstate[0] the overflow report). Returns the
    work [J] over the step of the tangential law (with the change of its stored
    energy), of the rolling law (likewise) and of the normal dashpot, each <= 0.
    The dashpot (RESTIT) reads a_all, every grain's acceleration of the step without
    the dashpots [m/s^2], for the pair's normal rate at the end of the step."""
    DIM, KERNEL, DERIV, BOUNDARY, ROT, TSPRING, ROLL, RESTIT = CS
    (m, inv_h, inv_hd1, d_over_h, H, mu_t, mu_tw, mu_r, zeta_n, p_n, inertia, k_t, g_gg, g_gw, kr_gg, kr_gw,
     cr_gg, cr_gw, rr_gg, rr_gw) = CC  # fmt: skip
    a, omega, alpha = grains_rot
    keys, count, spring, roll, stamp, cstate = table
    TABLE = TSPRING or ROLL
    xi0, xi1, xi2 = row3(DIM, x, i)
    ui = row3(DIM, v, i)
    wi = (0.0, 0.0, 0.0)
    if ROT:
        wi = spin3(DIM, omega, i)
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    work_t = 0.0
    work_r = 0.0
    work_d = 0.0
    inv_rhoi = 1.0 / rho[i]
    pi_ = p[i]
    seen = 0
    zero3 = (0.0, 0.0, 0.0)
    for k in range(nbr_n[i]):
        s = nbr[i, k]
        grain = True
        if BOUNDARY:
            grain = s >= 0
        wj = zero3
        aj = zero3
        if grain:
            xj0, xj1, xj2 = row3(DIM, xs, s)
            inv_rhoj = irs[s]
            pj = ps[s]
            uj = row3(DIM, vs, s)
            ub = uj
            jj = order[s]
            key = ids[jj]
            if ROT:
                wj = spin3(DIM, omega, jj)
            if RESTIT:
                aj = row3(DIM, a_all, jj)
            share = 1.0
            weight = 0.5
            mu_p = mu_t
            g_t = g_gg
            k_r = kr_gg
            c_r = cr_gg
            r_r = rr_gg
            m_eff = 0.5 * m
        else:
            b = -1 - s
            xj0, xj1, xj2 = row3(DIM, bx, b)
            inv_rhoj = 1.0 / brho[b]
            pj = bp[b]
            uj = boundary_rigid_velocity(bsrc[b], bwall[b], walls)
            # the dashpot's normal rate is the pair's: a mirror ghost's r = 2 y closes at
            # twice the grain's speed (its own, mirrored velocity; m_eff = m/2 below)
            ub = row3(DIM, bv, b)
            share = 1.0
            if bsrc[b] == BOTTOM:
                key = -1 - MAX_WALLS - b
                m_eff = m  # a fixed particle
            else:
                share = 0.5  # the contact's normal rate is half the ghost pair's
                if RESTIT:  # the ghost's acceleration: its grain's, mirrored (a wall site: the wall's normal one, 0)
                    ax = int(walls[bwall[b], W_AXIS])
                    sa = row3(DIM, a_all, bsrc[b])
                    sgn = 0.0 if bx[b, ax] == walls[bwall[b], W_POS] else -1.0
                    aj = (sa[0] * sgn if ax == 0 else sa[0], sa[1] * sgn if ax == 1 else sa[1],
                          sa[2] * sgn if ax == 2 else sa[2])  # fmt: skip
                key = mirror_key(bwall[b], bsrc[b], i, ids)  # its own ghost's or another grain's
                m_eff = 0.5 * m  # a mirror ghost: r = 2 y closes at twice the grain's speed
            weight = 1.0
            mu_p = mu_tw
            g_t = g_gw
            k_r = kr_gw
            c_r = cr_gw
            r_r = rr_gw
            if bsrc[b] == BOTTOM:  # a fixed disc of diameter d, not a wall: R_r = d/4 (Ai et al. 2011)
                k_r = kr_gg
                c_r = 0.5 * cr_gw  # eta_r 2 sqrt(I_i k_r) with k_r = kr_gw / 4
                r_r = rr_gg
        e0 = xi0 - xj0
        e1 = xi1 - xj1
        e2 = xi2 - xj2
        r = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if r >= H or r <= 0.0:
            continue
        inv_r = 1.0 / r
        nv = (e0 * inv_r, e1 * inv_r, e2 * inv_r)
        dwdr = kernel_df(KERNEL, DERIV, DIM, r * inv_h, d_over_h) * inv_hd1
        f_n = -m * m * dwdr * (pi_ + pj) * inv_rhoi * inv_rhoj  # [N], > 0 repulsive
        v_t, v_n = contact_velocity(ui, uj, wi, wj, nv, r)
        slot = -1
        if TABLE:
            seen += 1
            slot = touch(keys, count, spring, roll, stamp, cstate, i, key, pass_id)
        ft = zero3
        if TSPRING:
            xi_old = zero3
            if slot >= 0:
                xi_old = (spring[i, slot, 0], spring[i, slot, 1], spring[i, slot, 2])
            ft, xi_new, _sl = tangential_spring(xi_old, nv, v_t, f_n, k_t, g_t, mu_p, dt)
            if slot >= 0:
                spring[i, slot, 0] = xi_new[0]
                spring[i, slot, 1] = xi_new[1]
                spring[i, slot, 2] = xi_new[2]
            e_old = xi_old[0] ** 2 + xi_old[1] ** 2 + xi_old[2] ** 2
            e_new = xi_new[0] ** 2 + xi_new[1] ** 2 + xi_new[2] ** 2
            work_t += weight * ((ft[0] * v_t[0] + ft[1] * v_t[1] + ft[2] * v_t[2]) * dt + 0.5 * k_t * (e_new - e_old))
            f0 += ft[0]
            f1 += ft[1]
            f2 += ft[2]
            if ROT:
                tq = contact_torque(ft, nv, r)
                t0 += tq[0]
                t1 += tq[1]
                t2 += tq[2]
        if ROLL:
            m_old = zero3
            if slot >= 0:
                m_old = (roll[i, slot, 0], roll[i, slot, 1], roll[i, slot, 2])
            mt, m_new, _lim = rolling_resistance(m_old, nv, wi, wj, f_n, k_r, mu_r, r_r, c_r, 0.0, dt)
            if slot >= 0:
                roll[i, slot, 0] = m_new[0]
                roll[i, slot, 1] = m_new[1]
                roll[i, slot, 2] = m_new[2]
            dw = (wi[0] - wj[0], wi[1] - wj[1], wi[2] - wj[2])
            e_old = m_old[0] ** 2 + m_old[1] ** 2 + m_old[2] ** 2
            e_new = m_new[0] ** 2 + m_new[1] ** 2 + m_new[2] ** 2
            if k_r > 0.0:
                work_r += weight * ((mt[0] * dw[0] + mt[1] * dw[1] + mt[2] * dw[2]) * dt + (e_new - e_old) / (2.0 * k_r))
            t0 += mt[0]
            t1 += mt[1]
            t2 += mt[2]
        if RESTIT:
            # the pair's normal rate at the end of the step: the half-step rate, dt/2 times
            # the normal relative acceleration of the step's other forces, and the
            # dashpot's own share, implicit (contact_laws.normal_dashpot_implicit)
            ai = row3(DIM, a_all, i)
            vn_pair = (ui[0] - ub[0]) * nv[0] + (ui[1] - ub[1]) * nv[1] + (ui[2] - ub[2]) * nv[2]
            an_pair = (ai[0] - aj[0]) * nv[0] + (ai[1] - aj[1]) * nv[1] + (ai[2] - aj[2]) * nv[2]
            u_end = vn_pair + 0.5 * dt * an_pair
            fd = normal_dashpot_implicit(u_end, f_n, H - r, p_n, m_eff, zeta_n, dt)
            # booked with the same end rate (the midpoint of the kicks that apply it):
            # fd w <= 0, w = u_end + fd dt / (2 m_eff) has the sign of u_end
            work_d += weight * fd * share * (u_end + 0.5 * dt * fd / m_eff) * dt
            f0 += fd * nv[0]
            f1 += fd * nv[1]
            f2 += fd * nv[2]
    if TABLE:
        prune(keys, count, spring, roll, stamp, cstate, i, pass_id, seen)
    inv_m = 1.0 / m
    a[i, 0] += f0 * inv_m
    if DIM > 1:
        a[i, 1] += f1 * inv_m
    if DIM > 2:
        a[i, 2] += f2 * inv_m
    if ROT:
        inv_i = 1.0 / inertia
        if DIM == 3:
            alpha[i, 0] = t0 * inv_i
            alpha[i, 1] = t1 * inv_i
            alpha[i, 2] = t2 * inv_i
        else:
            alpha[i, 0] = t2 * inv_i
    return work_t, work_r, work_d


def _contact_pass(n, CS, grains, bnd, cells, xs, vs, rs, irs, ps, nbr, nbr_n, ctl, cont, dt):
    """The contact pass over all grains (prange; gather-only): a new pass number for
    the table's stamps, each grain's :func:`contact_grain`, the laws' works booked.
    The stepper's named structures (layout.py), the cell-ordered fields as the time loop
    has them (xs, vs, rs, irs, ps: not layout.Work's, which with a skin are the grains'
    own arrays, stepper.py), its current neighbour list, and cont: layout.Contacts."""
    x, v, a, ids, rho, p = grains.x, grains.v, grains.a, grains.ids, grains.rho, grains.p
    bx, bv, bp, brho, bsrc, bwall = bnd.bx, bnd.bv, bnd.bp, bnd.brho, bnd.bsrc, bnd.bwall
    order = cells.order
    walls, params, acc = ctl.walls, ctl.params, ctl.acc
    CC = contact_consts(params, CS[0], CS[4])
    omega, alpha, keys, count, spring, roll, stamp, cstate = cont
    grains_rot = (a, omega, alpha)
    table = (keys, count, spring, roll, stamp, cstate)
    pass_id = cstate[1] + 1
    cstate[1] = pass_id
    wk_t = 0.0
    wk_r = 0.0
    wk_d = 0.0
    DIM, KERNEL, DERIV, BOUNDARY, ROT, TSPRING, ROLL, RESTIT = CS
    # two passes: the springs, rolling torques and spins first; then the dashpots, which
    # need every grain's acceleration of the step without them (a copy: gather-only)
    if ROT or TSPRING or ROLL:
        CS1 = (DIM, KERNEL, DERIV, BOUNDARY, ROT, TSPRING, ROLL, False)
        for i in prange(n):
            c_t, c_r, c_d = contact_grain(i, CS1, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, bp, brho, bsrc, bwall,
                                          walls, order, nbr, nbr_n, grains_rot, table, pass_id, dt, CC, a)  # fmt: skip
            wk_t += c_t
            wk_r += c_r
    if RESTIT:
        a_all = a.copy()
        CS2 = (DIM, KERNEL, DERIV, BOUNDARY, False, False, False, True)
        for i in prange(n):
            c_t, c_r, c_d = contact_grain(i, CS2, x, v, rho, p, ids, xs, vs, rs, irs, ps, bx, bv, bp, brho, bsrc, bwall,
                                          walls, order, nbr, nbr_n, grains_rot, table, pass_id, dt, CC, a_all)  # fmt: skip
            wk_d += c_d
    acc[ACC_TANGENTIAL] += wk_t
    acc[ACC_ROLLING] += wk_r
    acc[ACC_DASHPOT] += wk_d


def _spin_kicks(cont, n, dt, fac, params):
    """The half kick of every grain's angular velocity (effects/rotation.spin_kick), then
    the factor fac (relaxation; 1 otherwise); returns the rotational kinetic energy the
    factor removed [J]."""
    omega = cont.omega
    alpha = cont.alpha
    removed = 0.0
    for i in prange(n):
        removed += spin_kick(omega, alpha, i, dt, fac)
    return removed * inertia_of(params[P_MASS], params[P_D], omega.shape[1] + 1)


contact_pass, contact_pass_serial = compile_twins(_contact_pass)
spin_kicks, spin_kicks_serial = compile_twins(_spin_kicks)
#: the serial twins, for the stepper's serial compilation (twins.renamed_serial)
SERIAL_TWINS = {"contact_pass": contact_pass_serial, "spin_kicks": spin_kicks_serial}


def contact_structure(spec):
    """(CS, CONTACT, TABLE): the contact pass's structural constants, whether it runs,
    whether it keeps a contact table."""
    table = spec.tangential_spring or spec.rolling_resistance
    cs = (spec.dim, spec.kernel, spec.derivative, spec.walls or spec.bottom, spec.rotation, spec.tangential_spring,
          spec.rolling_resistance, spec.restitution)  # fmt: skip
    return cs, table or spec.restitution, table, spec.rotation


@njit(cache=True)
def contact_consts(params, dim, rot):
    """The contact pass's numeric constants (CC of :func:`contact_grain`; [10] is I)."""
    m, c, d, h, H = params[P_MASS], params[P_C], params[P_D], params[P_H], params[P_SUPPORT]
    inv_h = 1.0 / h
    inv_hd1 = 1.0 / h ** (dim + 1)
    d_over_h = d / h
    return (m, inv_h, inv_hd1, d_over_h, H, params[P_MU_T], params[P_MU_T_WALL], params[P_MU_R], params[P_ZETA_N],
            params[P_P_N]) + contact_constants(m, c, d, H, dim, rot, params[P_KAPPA_T], params[P_ZETA_T],
                                               params[P_MU_R], params[P_ETA_R])  # fmt: skip


def contact_spring_energy(sim) -> float:
    """Elastic energy stored in the contact springs [J] (2D: J/m), a potential term of
    Simulation.energy(): sum k_t |xi|^2/2 + |M|^2/(2 k_r) over the contacts, a
    grain-grain contact (stored in both rows) counted once, a boundary one once."""
    cc = contact_consts(sim.params, sim.dim, sim.spec.rotation)
    k_t, kr_gg, kr_gw = cc[11], cc[14], cc[15]
    used = np.arange(sim.c_keys.shape[1])[None, :] < sim.c_count[:, None]
    grain = sim.c_keys >= 0
    w = np.where(grain, 0.5, 1.0) * used
    e = 0.0
    if sim.spec.tangential_spring:
        e += 0.5 * k_t * float((w * (sim.c_spring.astype(np.float64) ** 2).sum(-1)).sum())
    if sim.spec.rolling_resistance:
        disc = grain | is_bottom_key(sim.c_keys)  # grains and bottom particles: R_r = d/4
        kr = np.where(disc, kr_gg, kr_gw)
        m2 = (sim.c_roll.astype(np.float64) ** 2).sum(-1)
        e += float((w * np.divide(m2, 2.0 * kr, out=np.zeros_like(m2), where=kr > 0)).sum())
    return e
