"""Compiled contact laws for one pair of grains (docs/contact.md).

Conventions, shared with the stepper's pair loops:

* Every vector is a 3-tuple; in 2D the third component of positions, velocities and
  forces is 0 and an angular velocity is (0, 0, omega_z). Then the 3D formulas reduce
  to the 2D ones exactly (omega x n stays in the plane; a 2D rolling rotation has no
  twisting part because omega is normal to n).
* ``n`` is the unit pair direction n_ij = (x_i - x_j) / r_ij (from j to i); ``r`` is
  r_ij [m]. The contact point lies at the half distance: a_i = a_j = r / 2 (equal
  grains; a mirror ghost's contact is on the wall, a bottom particle's halfway).
* Each function returns what acts on grain i. The pair is evaluated twice, by i and
  by j (gather-only loops): every law is antisymmetric *bit for bit* under the swap
  (i, j, n, stored state) -> (j, i, -n, -stored state), because IEEE negation is exact
  and the formulas are written symmetrically (tested).
* ``F_n`` is the magnitude of the pair's normal force [N] (2D: N per metre of
  thickness) -- in the SPH engine the pressure pair force of (11), m |a_n,ij|.

Sources: Cundall & Strack 1979 (Geotechnique 29:47) for the spring-slider; Luding
2008 (Granular Matter 10:235, sec. 2.2-2.3) for the tangential spring's projection
into the current tangent plane and the 3D relative velocity; Ai, Chen, Rotter & Ooi
2011 (Powder Technol. 206:269, sec. 2.4, "model type C") for the rolling
spring-dashpot with its plastic limit mu_r R_r F_n.
"""

from __future__ import annotations

import math

from ..jit import njit


@njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _tangent_rotated(s, n):
    """The stored vector s projected into the plane normal to n, its length kept
    (Luding 2008, the spring's rotation with the contact). A vector along n has no
    tangent direction and becomes 0."""
    sn = _dot(s, n)
    p0 = s[0] - sn * n[0]
    p1 = s[1] - sn * n[1]
    p2 = s[2] - sn * n[2]
    lp2 = p0 * p0 + p1 * p1 + p2 * p2
    if lp2 <= 0.0:
        return (0.0, 0.0, 0.0)
    scale = math.sqrt(_dot(s, s) / lp2)
    return (p0 * scale, p1 * scale, p2 * scale)


@njit(cache=True)
def moment_of_inertia(m, d, dim):
    """Moment of inertia [kg m^2] of a grain of mass m [kg] and diameter d [m]:
    a solid disc, I = m d^2 / 8, in 2D (m is then kg per metre of thickness, as the
    engine's m = rho0 h^D, so I is kg m^2 per metre); a solid sphere, I = m d^2 / 10, in 3D."""
    if dim == 2:
        return m * d * d / 8.0
    return m * d * d / 10.0


@njit(cache=True)
def contact_velocity(u_i, u_j, w_i, w_j, n, r):
    """Relative velocity of the contact point of i with respect to j [m/s].

    v = u_i - u_j - (r/2) (w_i + w_j) x n   (contact point x_i - (r/2) n on i and
    x_j + (r/2) n on j; Luding 2008 eq. 4 with a_i = a_j = r/2). Returns (v_t, v_n):
    the tangential vector v - (v.n) n and the normal component v.n (> 0: separating).
    """
    a = 0.5 * r
    ws = (w_i[0] + w_j[0], w_i[1] + w_j[1], w_i[2] + w_j[2])
    wxn = _cross(ws, n)
    v0 = u_i[0] - u_j[0] - a * wxn[0]
    v1 = u_i[1] - u_j[1] - a * wxn[1]
    v2 = u_i[2] - u_j[2] - a * wxn[2]
    vn = v0 * n[0] + v1 * n[1] + v2 * n[2]
    return (v0 - vn * n[0], v1 - vn * n[1], v2 - vn * n[2]), vn


@njit(cache=True)
def contact_torque(f, n, r):
    """Torque on i [N m] of a force f [N] on i applied at its contact point
    x_i - (r/2) n: tau_i = -(r/2) n x f. The same torque acts on j (its force -f at
    x_j + (r/2) n), so sum x x F + tau is conserved by every pair."""
    c = _cross(n, f)
    a = 0.5 * r
    return (-a * c[0], -a * c[1], -a * c[2])


@njit(cache=True)
def tangential_spring(xi, n, v_t, f_n, k_t, gamma_t, mu_f, dt):
    """Tangential spring-slider with Coulomb cap (Cundall & Strack 1979; Luding 2008
    sec. 2.2.2 for the spring's projection and the slip reset; static = dynamic
    coefficient).

    xi: stored spring [m] from the last step; n: current unit normal; v_t: tangential
    contact velocity [m/s] (:func:`contact_velocity`); f_n: normal force magnitude [N];
    k_t: tangential stiffness [N/m]; gamma_t: tangential viscosity [N s/m]; mu_f:
    friction coefficient [-]; dt: step [s].

    1. xi is rotated into the current tangent plane, its length kept;
    2. trial spring xi* = xi + v_t dt;
    3. stick, k_t |xi*| <= mu_f |f_n|: xi' = xi*, f = -k_t xi* - s gamma_t v_t with the
       largest s in [0, 1] that keeps |f| <= mu_f |f_n| (the dashpot never pushes the
       force past the Coulomb limit);
       slip, k_t |xi*| > mu_f |f_n|: f = -mu_f |f_n| xi*/|xi*|, xi' = -f / k_t (the spring
       is reset to what the sliding force stretches; no dashpot while sliding).

    Deciding stick or slip on the spring alone (Luding decides on the spring plus
    dashpot) makes the law dissipative for every input: the work f.v_t dt plus the
    change of the spring energy k_t |xi|^2 / 2 is <= 0 (docs/contact.md, tested).
    Returns (f, xi', slipped): the tangential force on i [N], the new spring [m], and
    1.0 if the contact slid.
    """
    xr = _tangent_rotated(xi, n)
    x0 = xr[0] + v_t[0] * dt
    x1 = xr[1] + v_t[1] * dt
    x2 = xr[2] + v_t[2] * dt
    cap = mu_f * abs(f_n)
    ax = -k_t * x0
    ay = -k_t * x1
    az = -k_t * x2
    aa = ax * ax + ay * ay + az * az
    if aa > cap * cap:
        s = cap / math.sqrt(aa)
        f0 = ax * s
        f1 = ay * s
        f2 = az * s
        ik = 1.0 / k_t
        return (f0, f1, f2), (-f0 * ik, -f1 * ik, -f2 * ik), 1.0
    bx = -gamma_t * v_t[0]
    by = -gamma_t * v_t[1]
    bz = -gamma_t * v_t[2]
    f0 = ax + bx
    f1 = ay + by
    f2 = az + bz
    if f0 * f0 + f1 * f1 + f2 * f2 > cap * cap:
        # |a + s b| = cap, the root in [0, 1] (|a| <= cap here)
        bb = bx * bx + by * by + bz * bz
        ab = ax * bx + ay * by + az * bz
        disc = ab * ab - bb * (aa - cap * cap)
        s = (-ab + math.sqrt(max(disc, 0.0))) / bb
        s = min(max(s, 0.0), 1.0)
        f0 = ax + s * bx
        f1 = ay + s * by
        f2 = az + s * bz
    return (f0, f1, f2), (x0, x1, x2), 0.0


@njit(cache=True)
def rolling_resistance(mr, n, w_i, w_j, f_n, k_r, mu_r, r_r, c_r, f_visc_limit, dt):
    """Elastic-plastic spring-dashpot rolling resistance (Ai et al. 2011, model type C,
    their eqs. 14-20).

    mr: stored spring torque [N m]; n: unit normal; w_i, w_j: angular velocities
    [1/s]; f_n: normal force magnitude [N]; k_r: rolling stiffness [N m / rad]; mu_r:
    rolling resistance coefficient [-]; r_r: rolling radius R_r = r_i r_j / (r_i + r_j)
    [m]; c_r: rolling viscosity [N m s]; f_visc_limit: factor on the viscous torque
    while the spring is at its limit (Ai et al.'s f; 0 in their model C); dt [s].

    The relative rolling rate is w_r = (w_i - w_j) minus its twisting part along n.
    1. the stored torque is rotated into the tangent plane, its length kept;
    2. spring: M* = M - k_r w_r dt; if |M*| > M_m = mu_r R_r |f_n| it is capped at M_m;
    3. dashpot: -c_r w_r while below the limit, -f c_r w_r at it.

    Returns (torque on i [N m], new spring torque [N m], 1.0 if at the limit). j gets
    the opposite torque; the pair's power (M_i.(w_i - w_j)) plus the change of the
    spring energy |M|^2 / (2 k_r) is <= 0 (tested).
    """
    wn = (w_i[0] - w_j[0]) * n[0] + (w_i[1] - w_j[1]) * n[1] + (w_i[2] - w_j[2]) * n[2]
    r0 = (w_i[0] - w_j[0]) - wn * n[0]
    r1 = (w_i[1] - w_j[1]) - wn * n[1]
    r2 = (w_i[2] - w_j[2]) - wn * n[2]
    mp = _tangent_rotated(mr, n)
    m0 = mp[0] - k_r * r0 * dt
    m1 = mp[1] - k_r * r1 * dt
    m2 = mp[2] - k_r * r2 * dt
    cap = mu_r * r_r * abs(f_n)
    mm2 = m0 * m0 + m1 * m1 + m2 * m2
    visc = c_r
    limit = 0.0
    if mm2 > cap * cap:
        s = cap / math.sqrt(mm2)
        m0 *= s
        m1 *= s
        m2 *= s
        visc = f_visc_limit * c_r
        limit = 1.0
    return (m0 - visc * r0, m1 - visc * r1, m2 - visc * r2), (m0, m1, m2), limit


@njit(cache=True)
def normal_dashpot(v_n, f_n, delta, p, m_eff, zeta):
    """Normal dashpot force on i along n [N], calibrated from a restitution
    coefficient through zeta (:func:`sph_service.engine.effects.dashpot_calibration.zeta_from_restitution`).

    f_d = -2 zeta sqrt(m_eff k_loc) v_n with the local stiffness k_loc = p f_n / delta
    of a normal law f_n ~ delta^p (delta = H - r_ij [m], the overlap of the supports;
    p = 3 for the composite kernel with its analytic derivative, 2 with the paper's
    derivative: docs/contact.md). m_eff = m_i m_j / (m_i + m_j) [kg]. With this
    dashpot the restitution of a power-law contact does not depend on the impact
    speed. The total normal force never pulls: f_d >= -f_n.
    """
    if delta <= 0.0 or f_n <= 0.0:
        return 0.0
    fd = -2.0 * zeta * math.sqrt(m_eff * p * f_n / delta) * v_n
    if fd < -f_n:
        fd = -f_n
    return fd


@njit(cache=True)
def normal_dashpot_implicit(u, f_n, delta, p, m_eff, zeta, dt):
    """The normal dashpot of :func:`normal_dashpot` [N] at the pair's normal rate at the
    end of the step, implicit in its own force (docs/contact.md sec. 3).

    u: the pair's normal rate [m/s] predicted at the end of the kick-drift-kick step
    from every force of the step but this dashpot (the caller: the half-step rate plus
    dt/2 times the pair's normal relative acceleration); dt: the step [s]. With
    c = 2 zeta sqrt(m_eff k_loc) and the end rate w = u + f_d dt / (2 m_eff),
    f_d = -c w gives f_d = -c u / (1 + c dt / (2 m_eff)), never pulling (f_d >= -f_n).
    dt = 0 is :func:`normal_dashpot`. Evaluated at the half-step rate instead, the
    dashpot lags by dt/2, a first-order error in dt / t_c of the restitution.
    """
    if delta <= 0.0 or f_n <= 0.0:
        return 0.0
    c = 2.0 * zeta * math.sqrt(m_eff * p * f_n / delta)
    fd = -c * u / (1.0 + 0.5 * dt * c / m_eff)
    if fd < -f_n:
        fd = -f_n
    return fd
