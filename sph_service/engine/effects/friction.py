"""Effect ``friction``: regularised Coulomb friction between grains, and with walls and
the bottom row (docs/friction.md).

Regularised Coulomb friction as in DEM contact laws (Cundall & Strack 1979, without
the tangential spring; the regularisation as in e.g. Luding 2008, "Cohesive,
frictional powders", Granular Matter 10): for every pair inside the support, with e_ij
the pair direction, F_n = m |a_n,ij| the magnitude of the pair's pressure force (11)
and u_t = (u_i - u_j) - ((u_i - u_j).e_ij) e_ij the relative tangential velocity,

    a_f,ij = -mu_f |a_n,ij| u_t / max(|u_t|, u_reg),
    u_reg  = max(u_slip, FRICTION_STIFF_GUARD mu_f |a_n,ij| C_u d / c_s)

(a_f,ji = -a_f,ij: momentum is conserved; the pair power m a_f,ij.(u_i - u_j) =
-mu_f m |a_n| |u_t|^2 / max(...) <= 0). Below u_reg the law is a linear drag; the
second term of u_reg keeps that drag rate below what the explicit kick can
integrate stably. Pairs with boundary particles (mirror ghosts, bottom row) use
the wall coefficient and the wall's own (rigid) velocity instead of the ghost's
mirrored one, whose tangential part equals the grain's.
"""

from __future__ import annotations

import math

from ..jit import njit

from .base import Booking, Call, Effect, Field, Param
from .mirror_walls import BOTTOM, W_AXIS, W_VEL

#: friction's drag rate below the slip speed is kept under 1/(this x C_u d / c_s)
#: per pair: with ~6 contacts a grain's relative velocities then relax at <= ~2/dt
#: (the kick's stability limit is 2/dt)
FRICTION_STIFF_GUARD = 6.0


@njit(cache=True, inline="always")
def friction_pair(mu_p, a_n, u0, u1, u2, e0, e1, e2, u_slip, guard_dt):
    """Regularised Coulomb friction on grain i of a pair (module docstring) [m/s^2].

    ``a_n`` = |pressure acceleration of the pair| [m/s^2], (u0, u1, u2) = u_i - u_j
    [m/s], (e0, e1, e2) the unit pair direction, ``u_slip`` [m/s], ``guard_dt`` [s].
    """
    un = u0 * e0 + u1 * e1 + u2 * e2
    t0 = u0 - un * e0
    t1 = u1 - un * e1
    t2 = u2 - un * e2
    ut = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    lim = mu_p * a_n
    reg = max(ut, u_slip, lim * guard_dt)
    if reg <= 0.0:
        return 0.0, 0.0, 0.0
    cf = -lim / reg
    return cf * t0, cf * t1, cf * t2


@njit(cache=True, inline="always")
def boundary_rigid_velocity(src, w, walls):
    """Velocity [m/s] of the wall a boundary particle stands for: 0 for the bottom row,
    the wall's normal velocity for a mirror ghost of wall ``w``."""
    if src == BOTTOM:
        return 0.0, 0.0, 0.0
    ax = int(walls[w, W_AXIS])
    vw = walls[w, W_VEL]
    return (vw if ax == 0 else 0.0), (vw if ax == 1 else 0.0), (vw if ax == 2 else 0.0)


@njit(cache=True, error_model="numpy")  # not inline="always": array arguments (forces.py docstring)
def friction_pair_term(grain, s, mu_f, mu_w, a_n, vi0, vi1, vi2, vj0, vj1, vj2, e0, e1, e2, u_slip, guard_dt, bsrc,
                       bwall, walls):  # fmt: skip
    """Hook "pair": :func:`friction_pair` of grain i with its neighbour s [m/s^2], the
    grain-grain coefficient ``mu_f`` and the neighbour's velocity (vj) for a grain, the
    wall coefficient ``mu_w`` and the wall's own velocity for a boundary particle."""
    if grain:
        mu_p = mu_f
        uj0, uj1, uj2 = vj0, vj1, vj2
    else:
        mu_p = mu_w
        uj0, uj1, uj2 = boundary_rigid_velocity(bsrc[-1 - s], bwall[-1 - s], walls)
    return friction_pair(mu_p, a_n, vi0 - uj0, vi1 - uj1, vi2 - uj2, e0, e1, e2, u_slip, guard_dt)


def configure(scene, put, ctx):
    fr = scene.friction
    put("FRICTION", fr.mu)
    put("WALL_FRICTION", fr.mu_wall)
    put("SLIP_SPEED", fr.slip_speed)


def describe(scene, ctx) -> str:
    fr = scene.friction
    return f"regularised Coulomb: mu_f = {fr.mu:.4g}, wall {fr.mu_wall:.4g}, u_slip = {fr.slip_speed} m/s"


EFFECT = Effect(
    name="friction",
    description="regularised Coulomb friction between grains, and with walls and the bottom row",
    needs=("pressure",),
    fields=(
        Field("a_fric", ("n", "dim"), "friction's share of a_i [m/s^2]", state=True),
        Field("_vs", ("n", "dim"), "workspace: u in cell order [m/s]"),
    ),
    params=(
        Param("FRICTION", "-", "grain-grain friction coefficient mu_f", source="Cundall & Strack 1979"),
        Param("WALL_FRICTION", "-", "grain-wall friction coefficient"),
        Param("SLIP_SPEED", "m/s", "friction regularisation speed u_slip", source="Luding 2008"),
    ),
    # hook "pair" (forces.grain_forces): the coefficients, u_slip and the stiffness guard's
    # step (FRICTION_STIFF_GUARD C_u d / c_s) from params[] (P: its own, then CU, D, C),
    # evaluated once per call of the time loop
    terms={"pair": Call(friction_pair_term, "grain, s, params[P[0]], params[P[1]], abs(gf), vi0, vi1, vi2, vj0, vj1, "
                        f"vj2, e0, e1, e2, params[P[2]], {FRICTION_STIFF_GUARD!r} * params[P[3]] * params[P[4]] / "
                        "params[P[5]], bsrc, bwall, walls"),
           "boundary_velocity": boundary_rigid_velocity},
    reads=("CU", "D", "C"),
    booking=(Booking("work_friction", "work done by the friction forces (<= 0)", share="a_fric"),),
    reference="sph_service.testing.reference.forces_reference (the friction term); docs/friction.md",
    spec_flag="friction",
    configure=configure,
    describe=describe,
    source="Cundall & Strack 1979 (Coulomb limit mu_f F_n), regularised below a slip speed (Luding 2008)",
)
