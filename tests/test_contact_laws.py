"""Compiled contact laws against their plain references, antisymmetry under the pair
swap, dissipation by construction, and the restitution calibration (docs/contact.md)."""

import math

import numpy as np
import pytest

from sph_service.engine.effects import contact_laws as laws
from sph_service.testing import contact_laws_reference as ref
from sph_service.engine.effects.dashpot_calibration import (
    contact_exponent,
    equivalent_normal_stiffness,
    linear_zeta,
    scaled_restitution,
    zeta_from_restitution,
)

RNG = np.random.default_rng(12)
#: the implicit dashpot's steps (apart, so that RNG's stream and its cases stay as they were)
RNG_DT = np.random.default_rng(13)


def _unit(v):
    return v / np.linalg.norm(v)


def _case(dim):
    """One random pair: normal, velocities, spins, stored springs."""
    n = np.zeros(3)
    n[:dim] = _unit(RNG.normal(size=dim))
    u_i, u_j = np.zeros(3), np.zeros(3)
    u_i[:dim], u_j[:dim] = RNG.normal(size=dim), RNG.normal(size=dim)
    if dim == 2:
        w_i, w_j = np.array([0, 0, RNG.normal() * 50]), np.array([0, 0, RNG.normal() * 50])
    else:
        w_i, w_j = RNG.normal(size=3) * 50, RNG.normal(size=3) * 50
    xi = np.zeros(3)
    xi[:dim] = RNG.normal(size=dim) * 1e-4
    mr = np.zeros(3)
    if dim == 2:
        mr[2] = RNG.normal() * 1e-3
    else:
        mr[:] = RNG.normal(size=3) * 1e-3
    return n, u_i, u_j, w_i, w_j, xi, mr


T = tuple


@pytest.mark.parametrize("dim", [2, 3])
def test_laws_match_reference(dim):
    """200 random pairs per dimension: compiled = reference to rtol 1e-12 (round-off of
    a few operations); both stick and slip branches and both rolling branches occur."""
    seen = set()
    for _ in range(200):
        n, u_i, u_j, w_i, w_j, xi, mr = _case(dim)
        r = 0.016 * (1 - 0.05 * RNG.random())
        vt, vn = laws.contact_velocity(T(u_i), T(u_j), T(w_i), T(w_j), T(n), r)
        vt_r, vn_r = ref.contact_velocity(u_i, u_j, w_i, w_j, n, r)
        np.testing.assert_allclose(vt, vt_r, rtol=1e-12, atol=1e-14)
        assert vn == pytest.approx(vn_r, rel=1e-12, abs=1e-14)
        f_n = RNG.random() * 10
        dt = 1e-5
        k_t, g_t, mu = 1e5 * RNG.random(), 50 * RNG.random(), RNG.random()
        f, xn, sl = laws.tangential_spring(T(xi), T(n), vt, f_n, k_t, g_t, mu, dt)
        f_r, xn_r, sl_r = ref.tangential_spring(xi, n, np.array(vt), f_n, k_t, g_t, mu, dt)
        np.testing.assert_allclose(f, f_r, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(xn, xn_r, rtol=1e-12, atol=1e-18)
        assert sl == sl_r
        seen.add(("slip", sl))
        assert np.dot(np.array(xn), n) == pytest.approx(0.0, abs=1e-18)  # in the tangent plane
        k_r, mu_r, r_r, c_r = 10 * RNG.random(), 0.2 * RNG.random(), 0.004, 1e-4 * RNG.random()
        fvl = float(RNG.integers(0, 2))
        m, mn, lim = laws.rolling_resistance(T(mr), T(n), T(w_i), T(w_j), f_n, k_r, mu_r, r_r, c_r, fvl, dt)
        m_r, mn_r, lim_r = ref.rolling_resistance(mr, n, w_i, w_j, f_n, k_r, mu_r, r_r, c_r, fvl, dt)
        np.testing.assert_allclose(m, m_r, rtol=1e-12, atol=1e-16)
        np.testing.assert_allclose(mn, mn_r, rtol=1e-12, atol=1e-16)
        assert lim == lim_r
        seen.add(("roll", lim))
        tq = laws.contact_torque(f, T(n), r)
        np.testing.assert_allclose(tq, ref.contact_torque(np.array(f), n, r), rtol=1e-12, atol=1e-16)
        delta, p, m_eff, zeta = 1e-4 * RNG.random(), float(RNG.integers(1, 4)), RNG.random(), RNG.random()
        assert laws.normal_dashpot(vn, f_n, delta, p, m_eff, zeta) == pytest.approx(
            ref.normal_dashpot(vn, f_n, delta, p, m_eff, zeta), rel=1e-12, abs=1e-300
        )
        dt_d = 1e-4 * RNG_DT.random()
        fd = laws.normal_dashpot_implicit(vn, f_n, delta, p, m_eff, zeta, dt_d)
        assert fd == pytest.approx(ref.normal_dashpot_implicit(vn, f_n, delta, p, m_eff, zeta, dt_d), rel=1e-12,
                                   abs=1e-300)  # fmt: skip
        if fd > -f_n:  # not capped: f_d = -c (u + f_d dt / (2 m_eff)), the dashpot at the end rate
            c = 2.0 * zeta * math.sqrt(m_eff * p * f_n / delta)
            assert fd == pytest.approx(-c * (vn + 0.5 * dt_d * fd / m_eff), rel=1e-12, abs=1e-300)
        assert laws.normal_dashpot_implicit(vn, f_n, delta, p, m_eff, zeta, 0.0) == laws.normal_dashpot(
            vn, f_n, delta, p, m_eff, zeta)
    assert seen == {("slip", 0.0), ("slip", 1.0), ("roll", 0.0), ("roll", 1.0)}


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_swap_is_antisymmetric_bit_for_bit(dim):
    """Gather-only loops evaluate each pair twice: (i, j, n, xi, M) and (j, i, -n, -xi, -M)
    must give exactly opposite forces and springs, and the same torque."""
    for _ in range(100):
        n, u_i, u_j, w_i, w_j, xi, mr = _case(dim)
        r, f_n, dt = 0.0159, 3.0, 1e-5
        vt, vn = laws.contact_velocity(T(u_i), T(u_j), T(w_i), T(w_j), T(n), r)
        vt2, vn2 = laws.contact_velocity(T(u_j), T(u_i), T(w_j), T(w_i), T(-n), r)
        assert vt2 == tuple(-c for c in vt) and vn2 == vn
        f, x1, _ = laws.tangential_spring(T(xi), T(n), vt, f_n, 1e4, 0.1, 0.5, dt)
        f2, x2, _ = laws.tangential_spring(T(-xi), T(-n), vt2, f_n, 1e4, 0.1, 0.5, dt)
        assert f2 == tuple(-c for c in f) and x2 == tuple(-c for c in x1)
        assert laws.contact_torque(f, T(n), r) == laws.contact_torque(f2, T(-n), r)
        m1, s1, _ = laws.rolling_resistance(T(mr), T(n), T(w_i), T(w_j), f_n, 1.0, 0.1, 0.004, 1e-5, 0.0, dt)
        m2, s2, _ = laws.rolling_resistance(T(-mr), T(-n), T(w_j), T(w_i), f_n, 1.0, 0.1, 0.004, 1e-5, 0.0, dt)
        assert m2 == tuple(-c for c in m1) and s2 == tuple(-c for c in s1)


def test_pair_conserves_angular_momentum():
    """Force f on i and -f on j at the half-distance contact point plus the two torques:
    sum x x F + tau = 0 (to round-off), for random pairs in 3D."""
    for _ in range(100):
        x_j = RNG.normal(size=3)
        n = _unit(RNG.normal(size=3))
        r = 0.016
        x_i = x_j + r * n
        f = RNG.normal(size=3)
        tq = np.array(laws.contact_torque(T(f), T(n), r))
        total = np.cross(x_i, f) + np.cross(x_j, -f) + 2 * tq
        assert np.abs(total).max() < 1e-12 * (1 + np.abs(np.cross(x_i, f)).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_friction_and_rolling_are_dissipative(dim):
    """For random inputs, over one step: work of the tangential force on the contact
    velocity + change of the spring energy k_t |xi|^2 / 2 <= 0, and the same for the
    rolling torque with |M|^2 / (2 k_r). Exact algebra (docs/contact.md); round-off
    tolerance 1e-12 of the energies involved."""
    for _ in range(2000):
        n, u_i, u_j, w_i, w_j, xi, mr = _case(dim)
        xi *= 10 ** RNG.uniform(-2, 2)
        r, dt = 0.016, 10 ** RNG.uniform(-6, -3)
        f_n = 10 ** RNG.uniform(-3, 1)
        k_t, g_t, mu = 10 ** RNG.uniform(2, 6), RNG.random() * RNG.integers(0, 2), RNG.random()
        vt, _ = laws.contact_velocity(T(u_i), T(u_j), T(w_i), T(w_j), T(n), r)
        f, xn, _ = laws.tangential_spring(T(xi), T(n), vt, f_n, k_t, g_t, mu, dt)
        work = np.dot(f, vt) * dt
        d_e = 0.5 * k_t * (np.dot(xn, xn) - np.dot(xi, xi))
        scale = 0.5 * k_t * (np.dot(xn, xn) + np.dot(xi, xi)) + abs(work)
        assert work + d_e <= 1e-12 * scale
        k_r, mu_r, r_r, c_r = 10 ** RNG.uniform(-3, 1), RNG.random() * 0.3, 0.004, RNG.random() * 1e-4
        m, mn, _ = laws.rolling_resistance(T(mr), T(n), T(w_i), T(w_j), f_n, k_r, mu_r, r_r, c_r, 1.0, dt)
        work_r = np.dot(m, w_i - w_j) * dt
        d_er = (np.dot(mn, mn) - np.dot(mr, mr)) / (2 * k_r)
        scale_r = (np.dot(mn, mn) + np.dot(mr, mr)) / (2 * k_r) + abs(work_r)
        assert work_r + d_er <= 1e-12 * scale_r


def test_moment_of_inertia():
    assert laws.moment_of_inertia(2.0, 0.1, 2) == pytest.approx(2.0 * 0.01 / 8)
    assert laws.moment_of_inertia(2.0, 0.1, 3) == pytest.approx(2.0 * 0.01 / 10)


def test_dashpot_restitution_linear_analytic():
    """p = 1 without the no-pull clip: the linear spring-dashpot's exact
    e = exp(-pi zeta / sqrt(1 - zeta^2)); RK4 at ds = 2e-4 -> 1e-6."""
    for e in (0.3, 0.6, 0.9, 0.95):
        z = linear_zeta(e)
        assert scaled_restitution(z, 1.0, False) == pytest.approx(e, abs=1e-6)
        assert zeta_from_restitution(e, 1.0, no_pull=False) == pytest.approx(z, abs=1e-5)


@pytest.mark.parametrize("p", [2.0, 3.0])
def test_dashpot_restitution_independent_of_impact_speed(p):
    """The compiled dashpot on a power-law contact F = K delta^p, integrated in
    dimensional units (velocity Verlet, 4000 steps per contact) for impact speeds over
    two decades and two stiffnesses: e equals the calibration's target within 0.5 %
    (time-stepping error; the calibration itself is exact to 1e-6)."""
    for e in (0.3, 0.7, 0.95):
        zeta = zeta_from_restitution(e, p)
        for v0, K, m in ((0.01, 1e9, 0.6), (0.3, 1e9, 0.6), (1.0, 1e7, 0.3)):
            t_c = (m * v0**2 / K) ** (1 / (p + 1)) / v0  # time scale of the contact
            dt = 3.0 * t_c / 4000
            delta, v = 0.0, v0  # v = d(delta)/dt > 0 while approaching
            for _ in range(20000):
                f = K * delta**p if delta > 0 else 0.0
                fd = laws.normal_dashpot(-v, f, delta, p, m, zeta)  # v_n = -v (approaching)
                acc = -(f + fd) / m
                v_half = v + 0.5 * dt * acc
                delta += v_half * dt
                if delta <= 0.0:
                    break
                f = K * delta**p
                fd = laws.normal_dashpot(-v_half, f, delta, p, m, zeta)
                v = v_half + 0.5 * dt * (-(f + fd) / m)
            assert -v_half / v0 == pytest.approx(e, rel=5e-3), (e, v0, K)


def test_sph_contact_exponent():
    """Isolated SPH pair with the composite kernel: F ~ delta^3 with the analytic
    derivative, ~ delta^2 with the paper's (W ~ delta^2 near q = 1; eq. 15 is
    nonzero there); tolerance 0.05 (the density's 1 + m W / rho0 correction)."""
    assert contact_exponent("analytic") == pytest.approx(3.0, abs=0.05)
    assert contact_exponent("composite") == pytest.approx(2.0, abs=0.05)


def test_equivalent_stiffness():
    assert equivalent_normal_stiffness(1.0, 1.0, 1.0, 2) == pytest.approx(2 / math.sqrt(3))
    with pytest.raises(ValueError, match="dimension"):
        equivalent_normal_stiffness(1.0, 1.0, 1.0, 1)
    with pytest.raises(ValueError, match="restitution"):
        zeta_from_restitution(1.5, 2.0)


def test_sph_floor_contact_rebounds_with_the_calibrated_restitution():
    """The SPH pair force of a grain and its mirror ghost (paper's bead, c_s = 60 m/s,
    analytic derivative: not an exact power law) with the calibrated dashpot: e within
    2 % (issue 12's tolerance) for e = 0.3 and 0.95 at impact speeds 0.1 and 1 m/s.
    (Measured over 0.05-2 m/s: within 1.2 %, docs/contact.md.)"""
    from sph_service.engine.effects.dashpot_calibration import floor_drop_restitution

    for e in (0.3, 0.95):
        for v in (0.1, 1.0):
            assert floor_drop_restitution(e, v, steps=2000) == pytest.approx(e, rel=0.02)


def test_drop_restitution_is_step_converged_and_gravity_only_lowers_it():
    """drop_restitution is the contact law's answer, used as the prediction of stepper
    runs: its step error is negligible (2000 vs 8000 steps per contact time agree within
    1e-3, measured 3.5e-4, against the 2 % tolerances it checks), the bottom particle
    (m_eff = m) and the mirror ghost (m/2, closing at 2 v) give the same e without gravity
    at the same m_eff v_rel^2, i.e. the same overlap (bottom at sqrt(2) x the mirror's
    speed; round-off: measured 5e-15 relative, bound 1e-9 for two different step sequences
    on another platform), and gravity during the contact lowers e, less at a faster impact."""
    from sph_service.engine.effects.dashpot_calibration import drop_restitution

    e = 0.3
    coarse = drop_restitution(e, 0.8, 9.81, "bottom", steps=2000)
    fine = drop_restitution(e, 0.8, 9.81, "bottom", steps=8000)
    assert coarse == pytest.approx(fine, rel=1e-3)
    same = drop_restitution(e, math.sqrt(0.5), 0.0, "bottom"), drop_restitution(e, 0.5, 0.0, "mirror")
    assert same[0] == pytest.approx(same[1], rel=1e-9)
    slow, fast = drop_restitution(e, 0.8, 9.81, "bottom"), drop_restitution(e, 1.6, 9.81, "bottom")
    assert slow < fast < drop_restitution(e, 1.6, 0.0, "bottom")
    with pytest.raises(ValueError, match="partner"):
        drop_restitution(e, 1.0, 0.0, "wall")
