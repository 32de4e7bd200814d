"""Effect ``mirror_walls``: vertical walls represented by moving mirror ghost particles
(docs/model.md, boundaries). Each step the walls move, a grain that crossed one stops the
run (one that crossed a wall at rest by round-off is reflected back: WALL_ROUND_OFF), and
every grain within the support H of an active wall gets a ghost: its mirror
image, with the mirrored normal velocity. With the stepper's neighbour list kept over
several steps (a skin, engine/neighbours.py), the ghosts are made at its rebuilds for
every grain within H + skin of a wall, and each step :func:`update_ghosts` puts them at
their grains' current mirror images, or out of reach where the per-step rule gives none. Ghosts carry their grain's density and
pressure; the work of the boundary particles' pressure forces (``a_bnd``) is booked
as a diagnostic (it is mostly paid back by the internal energy of the same contacts).

A moving wall does work on the grains (``work_walls`` [J], part of the budget): per
wall w, its normal velocity u_w [m/s] times the normal force its ghosts' pressure
exerts on the grains, F_w = sum_i m a_i<-ghosts(w) . n_w [N] (2D: N/m). From the
continuity form with mirror ghosts (ghost velocity 2 u_w - u_n): dE/dt = sum_w u_w F_w
(tests/test_energy_budget.py). The stepper books it after each force pass as the kicks
use the forces, dt (P_old + P_new) / 2 with the power P = sum_w u_w F_w [W] (a
trapezoid over the step); the latest P is kept in ``power_walls`` (acc[], a
diagnostic, W not J).

Option ``wall_sites`` (issue 13, docs/hydrostatic.md "Wall sites"): the hexagonal column
stands between walls that pass through a column of lattice sites in every other layer
(the right wall at x = 10.5 d through the odd layers' sites, the left wall at x = 0
through the even layers'). The mirror maps the lattice onto itself except there: a
site on the mirror line is its own image, so neither the grains nor their ghosts fill
it, and the grains next to it see a hole (a corner grain carries it into its pressure:
grain 9 of the paper's column, 4-6 % low with density by continuity). With the option,
a grain at a distance s from a wall with 3/4 d < s <= 5/4 d (one spacing d from the wall,
to within a quarter spacing: the midpoints towards a grain touching the wall, s = d/2,
and towards the next site, 3/2 d) gets, instead of its ghost (at 2 s > 3/2 d, beyond the
support H <= 3/2 d the option requires), a **wall site**: a boundary particle at its
projection on the wall line, with its tangential velocity and the wall's normal one
(the mirror symmetric continuation of the flow has u_n = u_w on the mirror line), and
its density and pressure (the grain is at the site's own height: the hydrostatic term
of Adami, Hu & Adams 2012, J. Comput. Phys. 231, eq. 27, vanishes). Each (grain, wall)
entry of the boundary list is the grain's ghost or its site by its distance at that
step, so the list's capacity is unchanged. Meant for the column at rest: a grain that
crosses s = 3/4 d in a flow swaps its ghost (then at 3/2 d) for a site at 3/4 d; refused
with effect ``gate`` (whose removal books only its ghosts' share of the density).

The sites' energy (``work_wall_sites``, docs/hydrostatic.md "Wall sites"): a site s of
grain j pushes grain i with a_is = -m (P_i + P_s)/(rho_i rho_s) grad_i W_is and nothing
pushes back, while the internal energy of i changes through its density by
m^2 (P_i / rho_i^2) grad_i W_is . (u_i - u_s) (summation; continuity: P_i / (rho_i rho_s)),
u_s = (the wall's normal velocity, grain j's tangential one). What they create is the
work of the share a_sexcess = -m [(P_i + P_s)/(rho_i rho_s) - P_i/rho_i^2] grad_i W_is
(continuity: -m P_s/(rho_i rho_s) grad_i W_is) on i, plus the power of the site's motion
on i's internal energy, -m^2 (P_i/rho_i^2) grad_i W_is . u_s. :func:`wall_sites_work`
puts both into the share ``a_sites`` the kicks book (the tangential part of the second
as a share of grain j, whose tangential velocity the site carries), and books the part
a moving wall's normal velocity makes as a trapezoid, like ``work_walls``, less what
``work_walls`` books for the sites (u_w times their normal pair force). A site is
recognised in the boundary list by its normal coordinate: the wall's position exactly
(a ghost's is 2 x_w - x_i). ``a_sites`` is allocated for scenes without effect ``gate``
(with it the option is refused) while the kicks have a booked share free
(:func:`books_wall_sites`).
"""

from __future__ import annotations

import math

from ..jit import njit

from ..kernels import kernel_df, pair_gradient
from .base import Booking, Call, Effect, Field, Param

# --- walls[] columns -----------------------------------------------------------------
W_AXIS, W_POS, W_VEL, W_YLOW, W_ACTIVE = 0, 1, 2, 3, 4
N_WALL_COLS = 5

#: the boundary set's bsrc value for a fixed bottom particle (not a ghost)
BOTTOM = -1


@njit(cache=True, inline="always")
def move_walls(walls, dt):
    """Each wall moves by its normal velocity [m/s] times dt [s]."""
    for w in range(walls.shape[0]):
        walls[w, W_POS] += walls[w, W_VEL] * dt


#: a crossing of a wall at rest by at most this many d is round-off, not motion: the
#: grain is reflected back (crossed_a_wall). A grain that lies on a mirror wall stays
#: on it only while its neighbours' and their ghosts' forces cancel exactly (its own
#: coincident ghost gives no force with the analytic derivative); rounded differently
#: (a fused multiply-add), it leaves by a few ulp of the wall's coordinate.
WALL_ROUND_OFF = 1e-9


@njit(cache=True, inline="always")
def crossed_a_wall(x, v, i, dt, walls, vert, tol, dom_lo, dom_hi):
    """Whether grain i crossed an active wall in the drift just done (both moved), by
    more than round-off. A crossing of a wall at rest by at most ``tol`` [m] is
    reflected instead: x_n -> 2 x_w - x_n, u_n -> -u_n (the mirror image, which the
    wall's ghosts already make of it; kinetic energy unchanged). So is a grain that lay
    exactly on a wall at rest (no sign change marks its crossing) and is now within
    ``tol`` beyond it, outside the domain (``dom_lo``, ``dom_hi`` [m])."""
    for w in range(walls.shape[0]):
        if walls[w, W_ACTIVE] == 0.0:
            continue
        ax = int(walls[w, W_AXIS])
        xo = x[i, ax] - dt * v[i, ax]
        # the wall moved by W_VEL*dt during this step
        po = walls[w, W_POS] - walls[w, W_VEL] * dt
        pn = walls[w, W_POS]
        if x[i, vert] < walls[w, W_YLOW]:
            continue
        side = (xo - po) * (x[i, ax] - pn)
        if side <= 0.0:  # (rare: a crossing, or a grain exactly on the wall before or after)
            off = x[i, ax] < dom_lo[ax] or x[i, ax] > dom_hi[ax]
            if walls[w, W_VEL] == 0.0 and abs(x[i, ax] - pn) <= tol and (side < 0.0 or off):
                x[i, ax] = 2.0 * pn - x[i, ax]
                v[i, ax] = -v[i, ax]
            elif side < 0.0:
                return True
    return False


@njit(cache=True, inline="always")
def wall_bits(x, j, walls, reach, vert, slack):
    """A bit per active wall that grain j is within ``reach`` [m] of (above its lower
    edge less ``slack`` [m]). The stepper's list with a skin asks for reach = H + skin,
    slack = skin: the ghosts that may come within H before its next rebuild."""
    bits = 0
    for w in range(walls.shape[0]):
        if walls[w, W_ACTIVE] != 0.0:
            ax = int(walls[w, W_AXIS])
            if abs(x[j, ax] - walls[w, W_POS]) <= reach and x[j, vert] >= walls[w, W_YLOW] - slack:
                bits |= 1 << w
    return bits


#: the wall sites' band: grains with SITE_LO d < s <= SITE_HI d from a wall (option wall_sites)
SITE_LO, SITE_HI = 0.75, 1.25


@njit(cache=True, inline="always")
def boundary_image(x, v, i, w, walls, H, sites, vert, bx, bv, k):
    """Put boundary entry k of grain i in wall w where the per-step rule says: its mirror
    ghost (mirrored normal velocity) when within H [m] of the active wall, above its
    lower edge, and -- with wall sites on (``sites`` = d [m], 0: off) -- at most
    SITE_LO d from it; its wall site (projection on the wall line, normal velocity the
    wall's) when SITE_LO d < s <= SITE_HI d; returns False (nothing placed) otherwise."""
    dim = x.shape[1]
    ax = int(walls[w, W_AXIS])
    pos = walls[w, W_POS]
    if walls[w, W_ACTIVE] == 0.0 or x[i, vert] < walls[w, W_YLOW]:
        return False
    s = abs(x[i, ax] - pos)
    if s <= H and (sites == 0.0 or s <= SITE_LO * sites):
        for kk in range(dim):
            bx[k, kk] = x[i, kk]
            bv[k, kk] = v[i, kk]
        bx[k, ax] = 2.0 * pos - x[i, ax]
        bv[k, ax] = 2.0 * walls[w, W_VEL] - v[i, ax]
        return True
    if sites > 0.0 and SITE_LO * sites < s <= SITE_HI * sites:
        for kk in range(dim):
            bx[k, kk] = x[i, kk]
            bv[k, kk] = v[i, kk]
        bx[k, ax] = pos
        bv[k, ax] = walls[w, W_VEL]
        return True
    return False


@njit(cache=True)
def append_ghosts(x, v, walls, bits, n, n_b, bx, bv, bsrc, bwall, sites=0.0, skin=0.0):
    """Append the mirror ghosts of the grains whose ``bits`` (wall_bits) are set, in
    (grain, wall) order, after the first n_b boundary particles; returns the new count.
    With wall sites (``sites`` = d [m], 0: off; module docstring) also an entry for each
    grain within SITE_HI d + ``skin`` [m] of an active wall (above its lower edge less
    the skin), placed as :func:`boundary_image` says (the ghost or the site)."""
    dim = x.shape[1]
    for i in range(n):
        for w in range(walls.shape[0]):
            on = bits[i] & (1 << w)
            if not on and sites > 0.0 and walls[w, W_ACTIVE] != 0.0:
                ax_ = int(walls[w, W_AXIS])
                on = (abs(x[i, ax_] - walls[w, W_POS]) <= SITE_HI * sites + skin
                      and x[i, dim - 1] >= walls[w, W_YLOW] - skin)  # fmt: skip
            if on:
                ax = int(walls[w, W_AXIS])
                pos = walls[w, W_POS]
                for k in range(dim):
                    bx[n_b, k] = x[i, k]
                    bv[n_b, k] = v[i, k]
                bx[n_b, ax] = 2.0 * pos - x[i, ax]
                bv[n_b, ax] = 2.0 * walls[w, W_VEL] - v[i, ax]
                if sites > 0.0 and abs(x[i, ax] - pos) > SITE_LO * sites:
                    bx[n_b, ax] = pos  # its wall site (update_ghosts places every entry each step)
                    bv[n_b, ax] = walls[w, W_VEL]
                bsrc[n_b] = i
                bwall[n_b] = w
                n_b += 1
    return n_b


@njit(cache=True)
def update_ghosts(x, v, walls, H, vert, n_fixed, n_b, bx, bv, bsrc, bwall, far, sites=0.0):
    """Every listed ghost (n_fixed .. n_b, made at the list's last rebuild) at the
    current mirror image of its grain in its wall, with the mirrored normal velocity --
    where the per-step rule gives the grain a ghost (wall active, grain within H [m] of
    it and above its lower edge); with wall sites (``sites`` = d [m], 0: off) at its
    wall site where the rule gives that instead (:func:`boundary_image`); elsewhere at
    ``far`` (every coordinate; a point out of every grain's reach), so that all its
    pairs are beyond the support."""
    dim = x.shape[1]
    for k in range(n_fixed, n_b):
        if not boundary_image(x, v, bsrc[k], bwall[k], walls, H, sites, vert, bx, bv, k):
            for kk in range(dim):
                bx[k, kk] = far
                bv[k, kk] = 0.0


@njit(cache=True)
def walls_moved(walls, wall_ref):
    """Since the list's last rebuild (``wall_ref``: the walls then): the largest move of
    a wall along its normal [m], and whether the ghosts made then may miss one (a wall
    switched on or off, or a lower edge moved down)."""
    most = 0.0
    changed = False
    for w in range(walls.shape[0]):
        most = max(most, abs(walls[w, W_POS] - wall_ref[w, W_POS]))
        changed = changed or walls[w, W_ACTIVE] != wall_ref[w, W_ACTIVE] or walls[w, W_YLOW] < wall_ref[w, W_YLOW]
    return most, changed


@njit(cache=True)
def any_wall_moving(walls):
    """Whether an active wall has a normal velocity (its ghosts' force then does work)."""
    for w in range(walls.shape[0]):
        if walls[w, W_ACTIVE] != 0.0 and walls[w, W_VEL] != 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def ghost_power(i, DIM, KERNEL, DERIV, PAIR_F, x, rho, p, bx, brho, bp, bwall, walls, nbr, nbr_n, nbr_f, n_fixed, m,
                inv_h, inv_hd1, d_over_h, tiny2):  # fmt: skip
    """sum_w u_w a_i<-ghosts(w) . n_w [W/kg]: the power per unit mass that the pressure
    force (11) of the moving walls' ghosts delivers to grain i (its pairs of the
    neighbour list; a coincident pair has no direction and is skipped)."""
    out = 0.0
    for k in range(nbr_n[i]):
        s = nbr[i, k]
        if s >= 0:
            continue
        j = -1 - s
        if j < n_fixed:
            continue  # a bottom particle: fixed, no work
        w = bwall[j]
        uw = walls[w, W_VEL]
        if uw == 0.0:
            continue
        ax = int(walls[w, W_AXIS])
        e = x[i, ax] - bx[j, ax]
        r2 = 0.0
        for kk in range(DIM):
            dk = x[i, kk] - bx[j, kk]
            r2 += dk * dk
        if PAIR_F:
            g_ = -m * nbr_f[i, k]  # (dW/dr)/r: e stays unnormalised
        else:
            if r2 <= tiny2:
                continue
            r = math.sqrt(r2)
            e /= r
            g_ = -m * kernel_df(KERNEL, DERIV, DIM, r * inv_h, d_over_h) * inv_hd1
        out += uw * g_ * (p[i] + bp[j]) / (rho[i] * brho[j]) * e
    return out


@njit(cache=True)
def walls_power(S, C, acc, slot_w, slot_p, dt, n, x, rho, p, bx, brho, bp, bwall, walls, nbr, nbr_n, nbr_f, n_fixed,
                H):  # fmt: skip
    """After a force pass: book the moving walls' work of the step just made, the
    trapezoid dt (P_old + P_new) / 2 [J] (dt = 0 at initialisation), and keep the new
    power P_new [W] (= m sum_i ghost_power) in acc[slot_p]. S, C: the stepper's structural
    and numeric tuples (read by position: DIM, KERNEL, DERIV, PAIR_F; m, 1/h, 1/h^(D+1),
    d/h, tiny^2). Only grains within H of a moving wall can see its ghosts."""
    pw = 0.0
    if any_wall_moving(walls):
        for i in range(n):
            near = False
            for w in range(walls.shape[0]):
                if walls[w, W_ACTIVE] != 0.0 and walls[w, W_VEL] != 0.0:
                    near = near or abs(x[i, int(walls[w, W_AXIS])] - walls[w, W_POS]) <= H
            if near:
                pw += ghost_power(i, S[0], S[2], S[3], S[8], x, rho, p, bx, brho, bp, bwall, walls, nbr, nbr_n, nbr_f,
                                  n_fixed, C[0], C[3], C[4], C[5], C[6])  # fmt: skip
    pw *= C[0]
    acc[slot_w] += 0.5 * dt * (acc[slot_p] + pw)
    acc[slot_p] = pw


@njit(cache=True)
def wall_sites_work(S, C, CONT, n, x, rho, p, bx, brho, bp, bsrc, bwall, walls, nbr, nbr_n, nbr_f, n_fixed, sites,
                    dt, acc, slot_w, slot_p, out):  # fmt: skip
    """After a force pass, with wall sites on (``sites`` = d [m]; 0: nothing to do):
    out = a_sites [m/s^2] of every grain (module docstring: the sites' excess share on
    the grains that see them, and the tangential part of the sites' motion term on the
    grains that carry them), over the sites in the pairs within H of the neighbour list
    ``nbr``; and the moving walls' part, the trapezoid dt (P_old + P_new) / 2 [J] of
    P = sum u_w m [(P_i/rho_i^2) g_is - (P_i + P_s)/(rho_i rho_s) g_is] . n_w [W]
    (g_is = -m grad_i W_is; continuity: P_i/(rho_i rho_s) for P_i/rho_i^2) into
    acc[slot_w], the new P kept in acc[slot_p]. S, C: the stepper's structural and
    numeric tuples (read by position: DIM, KERNEL, DERIV, PAIR_F; m, 1/h, 1/h^(D+1), d/h,
    tiny^2); CONT: density by continuity. A coincident pair is left out."""
    if sites == 0.0:
        return
    DIM = S[0]
    KERNEL = S[2]
    DERIV = S[3]
    PAIR_F = S[8]
    m = C[0]
    for i in range(n):
        for kk in range(DIM):
            out[i, kk] = 0.0
    pw = 0.0
    for i in range(n):
        rhoi = rho[i]
        pi_ = p[i]
        for k in range(nbr_n[i]):
            s = nbr[i, k]
            if s >= 0 or -1 - s < n_fixed:
                continue
            j = -1 - s
            w = bwall[j]
            ax = int(walls[w, W_AXIS])
            if bx[j, ax] != walls[w, W_POS]:
                continue  # a mirror ghost, not a site
            e0 = x[i, 0] - bx[j, 0]
            e1 = x[i, 1] - bx[j, 1] if DIM > 1 else 0.0
            e2 = x[i, 2] - bx[j, 2] if DIM > 2 else 0.0
            ok, g_ = pair_gradient(KERNEL, DERIV, DIM, PAIR_F, nbr_f[i, k] if PAIR_F else 0.0, e0, e1, e2, m,
                                   C[3], C[4], C[5], C[6])  # -m (dW/dr)/r: e stays x_is
            if not ok:
                continue
            pair = (pi_ + bp[j]) / (rhoi * brho[j])  # the pair force (11)'s factor
            own = pi_ / (rhoi * brho[j]) if CONT else pi_ / (rhoi * rhoi)  # what i's internal energy pays
            f = pair - own  # the excess share on i
            out[i, 0] += g_ * f * e0
            if DIM > 1:
                out[i, 1] += g_ * f * e1
            if DIM > 2:
                out[i, 2] += g_ * f * e2
            # the site's motion on i's internal energy, m (own g_is) . u_s: tangential
            # part as a share of the site's grain, normal part (u_w) in the trapezoid
            src = bsrc[j]
            ek = (e0, e1, e2)
            for kk in range(DIM):
                if kk != ax:
                    out[src, kk] += g_ * own * ek[kk]
            uw = walls[w, W_VEL]
            if uw != 0.0:
                pw += uw * g_ * (own - pair) * ek[ax]  # less work_walls' u_w a_is . n_w
    pw *= m
    acc[slot_w] += 0.5 * dt * (acc[slot_p] + pw)
    acc[slot_p] = pw


def books_wall_sites(spec) -> bool:
    """Whether ``a_sites`` is allocated (and booked): the scene asks for the option
    (``spec.wall_sites``: compiled in only then), pressure on, no effect ``gate`` (with it
    the option is refused), and a free slot among the kicks' booked shares
    (layout.MAX_BOOKS; else the option is refused, :func:`configure`)."""
    if not spec.wall_sites or not spec.pressure or spec.gate:
        return False
    from ..layout import MAX_BOOKS
    from .registry import EFFECTS

    others = set()
    for e in EFFECTS.values():
        if getattr(spec, e.spec_flag):
            when = {f.name: f.when for f in e.fields}
            for b in e.booking:
                if b.share and b.share != "a_sites" and (when.get(b.share) is None or when[b.share](spec)):
                    others.add(b.key)
    return len(others) < MAX_BOOKS


def configure(scene, put, ctx):
    # the walls themselves are rows of walls[] (assembly.builder, from the layout)
    on = scene.mirror_walls is not None and scene.mirror_walls.wall_sites
    if on:
        from ..kernels import KERNELS, SUPPORT

        ratio = SUPPORT[KERNELS[scene.kernel.kind]] * scene.kernel.smoothing_scale  # H / d
        if ratio > 2.0 * SITE_LO:
            raise ValueError(
                f"mirror_walls.wall_sites: needs a support H <= {2.0 * SITE_LO:g} d (a grain with a wall site has its "
                f"ghost beyond it); this kernel's is {ratio:g} d"
            )
        if "gate" in scene.pipeline:
            raise ValueError(
                "mirror_walls.wall_sites: for a column at rest, not with effect 'gate' (a grain crossing 3/4 d from "
                "a wall swaps its ghost for a site, and the gate's removal books only its ghosts' share)"
            )
        if not books_wall_sites(ctx["spec"]):
            raise ValueError(
                "mirror_walls.wall_sites: its energy booking (share a_sites) needs a free slot among the kicks' "
                "booked force shares, and this pipeline's effects take them all"
            )
    put("WALL_SITES", ctx["spacing"] if on else 0.0)


def describe(scene, ctx) -> str:
    if scene.mirror_walls is not None and scene.mirror_walls.wall_sites:
        return "mirror ghost particles, and wall sites for the grains one spacing from a wall"
    return "mirror ghost particles"


EFFECT = Effect(
    name="mirror_walls",
    description="vertical walls represented by moving mirror ghost particles",
    needs=("pressure",),
    fields=(Field("a_bnd", ("n", "dim"), "boundary particles' pressure share of a_i [m/s^2]", state=True),
            Field("a_sites", ("n", "dim"), "option wall_sites: the sites' share of a_i beyond the gradient of the "
                  "internal energy, and their motion's (booked, not applied) [m/s^2]", state=True,
                  when=books_wall_sites)),  # fmt: skip
    params=(Param("WALL_SITES", "m", "option wall_sites: the grain spacing d (a wall site for each grain "
                  "3/4 d < s <= 5/4 d from a wall); 0: none",
                  source="docs/hydrostatic.md, wall sites; Adami, Hu & Adams 2012, J. Comput. Phys. 231, eq. 27"),),
    terms={"step": move_walls, "drift_check": crossed_a_wall, "near": wall_bits, "ghosts": append_ghosts,
           "ghosts_update": update_ghosts, "rebuild_check": walls_moved,
           "after_forces": (
               # the moving walls' work of the step (A: work_boundary, work_walls, power_walls)
               Call(walls_power, "STRUCT, consts, acc, A[1], A[2], dt, n, x, rho, p, bx, brho, bp, bwall, "
                    "walls, near, near_n, nbr_f, n_fixed, H"),
               # option wall_sites: their work beyond the internal energy's gradient
               # (A: work_wall_sites, power_wall_sites; B[3]: the place of a_sites in books)
               Call(wall_sites_work, "STRUCT, consts, CONT, n, x, rho, p, bx, brho, bp, bsrc, bwall, walls, near, "
                    "near_n, nbr_f, n_fixed, params[P[0]], dt, acc, A[3], A[4], books[B[3]]",
                    when=books_wall_sites),
           )},  # fmt: skip
    booking=(Booking("work_boundary", "work of the ghost and bottom-particle pressure forces (diagnostic)",
                     share="a_bnd", sign=0),
             Booking("work_walls", "work of the moving walls: u_w times their ghosts' normal pressure force"),
             Booking("power_walls", "latest power of the moving walls [W] (diagnostic, kept for the next kick)",
                     sign=0),
             Booking("work_wall_sites", "work of the wall sites' pair force beyond the gradient of the internal "
                     "energy, and of their motion on it (option wall_sites)", share="a_sites"),
             Booking("power_wall_sites", "latest power of the moving walls' part of work_wall_sites [W] "
                     "(diagnostic, kept for the next step)", sign=0)),  # fmt: skip
    reference="sph_service.testing.reference.ghosts_reference, wall_sites_work_reference",
    spec_flag="walls",
    configure=configure,
    describe=describe,
    source="docs/model.md, boundaries",
)
