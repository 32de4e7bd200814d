"""Calibration of the normal dashpot from a coefficient of restitution, and the
effective normal stiffness of an SPH pair (docs/contact.md, "Normal force").

The SPH pair force is the normal force of the contact laws. For an isolated pair
(a grain and its mirror ghost on a flat floor) inside the compact support H = d it
behaves as F_n ~ K delta^p with delta = H - r: p = 3 with the composite kernel's
analytic derivative (W and dW/dr both vanish at q = 1: F ~ W |W'| ~ delta^2 delta),
p = 2 with the paper's derivative (eq. 15 does not vanish at q = 1). Its stiffness
is therefore not a constant. The dashpot of :func:`.laws.normal_dashpot` uses the
local stiffness p F_n / delta; for a power law the scaled equation of the impact,

    s'' = -max(0, s^p + 2 zeta sqrt(p) s^((p-1)/2) s'),  s(0) = 0, s'(0) = 1,

(s = delta / delta_0, delta_0 = (m_eff v^2 / K)^(1/(p+1)), time in delta_0 / v) no
longer contains the impact speed v, so e depends on zeta and p only: one bisection
per (e, p) gives zeta.
"""

from __future__ import annotations

import math

import numpy as np
from ..jit import njit

#: dimensionless step of the calibration's integration (RK4); the contact lasts ~3
_DS = 2e-4


@njit(cache=True)
def _rhs(s, v, zeta, p, no_pull):
    sp = s**p if s > 0.0 else 0.0
    damp = 2.0 * zeta * math.sqrt(p) * (s ** (0.5 * (p - 1.0)) if s > 0.0 else (1.0 if p == 1.0 else 0.0)) * v
    f = sp + damp
    if no_pull and f < 0.0:
        f = 0.0
    return -f


@njit(cache=True)
def scaled_restitution(zeta, p, no_pull):
    """Restitution e of the scaled impact (module docstring), integrated with RK4
    until the overlap returns to 0 (or the total force vanishes for good while
    separating, when ``no_pull``)."""
    s = 0.0
    v = 1.0
    h = _DS
    for _ in range(2_000_000):
        k1s, k1v = v, _rhs(s, v, zeta, p, no_pull)
        k2s, k2v = v + 0.5 * h * k1v, _rhs(s + 0.5 * h * k1s, v + 0.5 * h * k1v, zeta, p, no_pull)
        k3s, k3v = v + 0.5 * h * k2v, _rhs(s + 0.5 * h * k2s, v + 0.5 * h * k2v, zeta, p, no_pull)
        k4s, k4v = v + h * k3v, _rhs(s + h * k3s, v + h * k3v, zeta, p, no_pull)
        s_new = s + h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
        v_new = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        if s_new <= 0.0 and v_new < 0.0:
            # linear interpolation to s = 0 inside the last step
            frac = s / (s - s_new)
            return -(v + frac * (v_new - v))
        s, v = s_new, v_new
    return -v


def zeta_from_restitution(e: float, p: float, no_pull: bool = True) -> float:
    """Damping ratio zeta [-] of :func:`.laws.normal_dashpot` that gives restitution
    e (0 < e <= 1) for a normal law F_n ~ delta^p (bisection, |e(zeta) - e| < 1e-6).

    For p = 1 without the no-pull clip this is the linear spring-dashpot's
    zeta = -ln e / sqrt(pi^2 + ln^2 e) (e.g. Schwager & Poeschel 2007, Phys. Rev. E 75).
    """
    if not (0.0 < e <= 1.0):
        raise ValueError(f"restitution: e = {e!r} must lie in (0, 1]")
    if not (1.0 <= p <= 5.0):
        raise ValueError(f"restitution: exponent p = {p!r} must lie in [1, 5]")
    if e == 1.0:
        return 0.0
    lo, hi = 0.0, 0.05
    while scaled_restitution(hi, float(p), no_pull) > e:
        hi *= 2.0
        if hi > 1e3:
            raise ValueError(f"restitution: e = {e} not reachable with this dashpot")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if scaled_restitution(mid, float(p), no_pull) > e:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-9:
            break
    return 0.5 * (lo + hi)


def linear_zeta(e: float) -> float:
    """zeta of a linear spring-dashpot for restitution e (no clip): -ln e / sqrt(pi^2 + ln^2 e)."""
    le = math.log(e)
    return -le / math.sqrt(math.pi**2 + le * le)


def sph_pair_force(r, d, rho0, c_s, gamma=1.0, dim=2, derivative="analytic"):
    """Normal force [N] (2D: N/m) between two grains at distance r [m] (array) that
    have no other neighbour -- a grain and its mirror ghost: rho = rho0 + m W(r),
    P from EOS (5), F = m^2 (P_i + P_j) / (rho_i rho_j) |dW/dr| (11), composite kernel,
    h = d, m = rho0 d^D. The dissipation Pi_ij is not part of it."""
    from ..kernels import dwdr_reference, w_reference

    r = np.atleast_1d(np.asarray(r, float))
    m = rho0 * d**dim
    rho = rho0 + m * w_reference("composite", dim, r, d)
    P = np.maximum(0.0, rho0 * c_s**2 / gamma * ((rho / rho0) ** gamma - 1.0))
    dw = dwdr_reference("composite", dim, r, d, derivative=derivative, d=d)
    return m * m * 2.0 * P / (rho * rho) * np.abs(dw)


def contact_exponent(derivative="analytic", dim=2, lo=1e-3, hi=1e-2):
    """Exponent p of F_n ~ delta^p of :func:`sph_pair_force` (least-squares slope of
    log F against log delta for delta / d in [lo, hi])."""
    d = 1.0
    delta = np.geomspace(lo, hi, 20)
    f = sph_pair_force(d - delta, d, 1.0, 1.0, 1.0, dim, derivative)
    return float(np.polyfit(np.log(delta), np.log(f), 1)[0])


#: contact stiffness equivalent to the SPH bulk stiffness rho0 c_s^2 of a dense
#: lattice, k_eq = BETA[D] m c_s^2 / d^2 (docs/contact.md: the 2D hexagonal lattice,
#: 6 contacts, 2/sqrt(3); the 3D face-centred lattice, 12 contacts, 3/(2 sqrt(2)))
BETA = {2: 2.0 / math.sqrt(3.0), 3: 3.0 / (2.0 * math.sqrt(2.0))}


def equivalent_normal_stiffness(m, d, c_s, dim=2):
    """k_eq [N/m] (2D: N/m per metre): the linear contact stiffness whose lattice has
    the SPH packing's bulk stiffness rho0 c_s^2 (m [kg], d [m], c_s [m/s]). Sets the
    tangential and rolling springs' stiffness, k_t = kappa_t k_eq, k_r = 2.25 mu_r^2 R_r^2 k_eq."""
    if dim not in BETA:
        raise ValueError(f"dimension: {dim} has no lattice equivalence (2 or 3)")
    return BETA[dim] * m * c_s**2 / d**2


def _pair_force_scalar(r, d, rho0, c_s, gamma, derivative, a_2d=4.0 - 12.0 / math.pi, b_2d=10.0 / (7.0 * math.pi)):
    """Scalar 2D twin of :func:`sph_pair_force` (h = d, composite kernel) [N/m]."""
    q = r / d
    if q >= 1.0:
        return 0.0
    m = rho0 * d * d
    one = 1.0 - q * q
    w = one * one * (1.0 - a_2d * q * q) / (d * d)
    if derivative == "analytic":
        dw = (-4.0 * q * one * (1.0 - a_2d * q * q) - 2.0 * a_2d * q * one * one) / d**3
    else:
        dw = -(9.0 * b_2d / 4.0) * (1.0 + (4.0 / 3.0 - 2.0) * q) / d**3
    rho = rho0 + m * w
    p = max(0.0, rho0 * c_s**2 / gamma * ((rho / rho0) ** gamma - 1.0))
    return m * m * 2.0 * p / (rho * rho) * abs(dw)


def floor_drop_restitution(e, v_impact, d=0.016, rho0=2600.0, c_s=60.0, gamma=1.0, derivative="analytic", steps=4000):
    """Restitution measured for a grain hitting its mirror ghost (a flat floor) at
    v_impact [m/s] with the SPH pair force of :func:`sph_pair_force` plus the
    calibrated dashpot (zeta from e for p = :func:`contact_exponent`), no gravity
    during the contact, no Pi_ij. The pair's relative coordinate r = 2 y closes at
    2 v_impact with m_eff = m / 2. Velocity Verlet with ``steps`` steps over the
    contact's time scale. The prediction of the later stepper test (e within 2 %)."""
    return drop_restitution(e, v_impact, 0.0, "mirror", d, rho0, c_s, gamma, derivative, steps)


def drop_restitution(e, v_impact, g=0.0, partner="mirror", d=0.016, rho0=2600.0, c_s=60.0, gamma=1.0,
                     derivative="analytic", steps=4000, dim=2):
    """Rebound / impact speed of one grain arriving at v_impact [m/s] on the floor, with
    gravity g [m/s^2] acting on the grain during the contact (0: the calibration's
    set-up), the SPH pair force of :func:`sph_pair_force` plus the calibrated dashpot,
    no Pi_ij; both speeds at the height where the supports first touch (r = H = d),
    which is what an apex-based measurement reads. ``partner``: ``"mirror"`` (a mirror
    wall's ghost: r = 2 y, m_eff = m/2, the grain's weight acts on r as 2 g) or
    ``"bottom"`` (a fixed bottom particle: r = y - y_b, m_eff = m). Velocity Verlet with
    ``steps`` steps per contact time scale: the step error is negligible (test), so
    this is the contact law's own answer, the prediction a stepper run is checked
    against. Returns 0 when the grain does not leave the floor (gravity holds it).
    ``dim``: 2 (a disc, the scalar twin of the pair force) or 3 (a sphere,
    :func:`sph_pair_force` in 3D: its m W / rho0 correction makes it depart further
    from delta^p at depth, so e comes out lower than in 2D: docs/contact.md, 3D).

    With gravity the result is below e: the SPH contact is soft, its duration t_c is
    not short against v/g, and the weight acting during the contact takes away
    rebound speed, more the stronger the dashpot (docs/contact.md section 12)."""
    from .contact_laws import normal_dashpot

    if partner not in ("mirror", "bottom"):
        raise ValueError(f"partner: {partner!r} must be 'mirror' or 'bottom'")
    if dim not in (2, 3):
        raise ValueError(f"dim: {dim} must be 2 or 3")
    p = contact_exponent(derivative, dim)
    zeta = zeta_from_restitution(e, p)
    m = rho0 * d * d if dim == 2 else rho0 * d**3
    m_eff = 0.5 * m if partner == "mirror" else m
    if dim == 2:
        force = _pair_force_scalar
    else:
        def force(r, d, rho0, c_s, gamma, derivative):
            return float(sph_pair_force(r, d, rho0, c_s, gamma, 3, derivative)[0]) if r < d else 0.0
    k_p = force(d * (1 - 1e-3), d, rho0, c_s, gamma, derivative) / (1e-3 * d) ** p
    vrel = (2.0 if partner == "mirror" else 1.0) * v_impact
    t_c = (m_eff * vrel**2 / k_p) ** (1.0 / (p + 1.0)) / vrel
    dt = 4.0 * t_c / steps
    r, vr = d, -vrel  # r_ij and dr/dt (v_n = dr/dt)

    def acc(r, vr):
        f = force(r, d, rho0, c_s, gamma, derivative)
        fd = normal_dashpot(vr, f, d - r, p, m_eff, zeta)
        return (f + fd - m * g) / m_eff

    a = acc(r, vr)
    for _ in range(200 * steps):
        v_half = vr + 0.5 * dt * a
        r += dt * v_half
        if r >= d:
            return v_half / vrel
        a = acc(r, v_half)
        vr = v_half + 0.5 * dt * a
    if g > 0.0:
        return 0.0
    raise RuntimeError("drop_restitution: the grain did not leave the floor")
